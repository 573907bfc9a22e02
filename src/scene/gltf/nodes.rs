//! glTF nodes: their transforms, composed down each tree of the scene by quaternion products and
//! sandwiches where those carry the product, and as `f64` affine maps where they do not (a
//! non-uniform scale above a rotation, a sheared matrix), decomposed at the meshes into two
//! rotations around a scale (docs/math.md §5), placing meshes, cameras and lights.

use super::error;
use crate::quat::Quaternion;
use crate::scene::Light;
use crate::scene::{Instance, LoadBudget, Mesh, SceneError, MAX_COORDINATE};
use crate::transform::InstanceTransform;
use glam::{DMat3, DMat4, DQuat, DVec3, Vec3};
use std::mem::size_of;
use std::path::Path;

/// A node's placement: `T + q (S ⊙ p) q*` (the instance convention).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Placement {
    pub(super) translation: DVec3,
    pub(super) rotation: Quaternion,
    pub(super) scale: DVec3,
}

impl Placement {
    pub(super) const IDENTITY: Placement = Placement {
        translation: DVec3::ZERO,
        rotation: Quaternion::IDENTITY,
        scale: DVec3::ONE,
    };

    /// `self ∘ child` as one placement, by quaternion products and sandwiches: with a uniform
    /// scale `s`, `T + q(s·T_c)q*`, `q·q_c`, `s·S_c`; with a non-uniform one only for an unrotated
    /// child (`S ⊙ S_c`). Otherwise the product has a shear, which no placement carries: `None`.
    pub(super) fn then(&self, child: &Placement) -> Option<Placement> {
        let s = self.scale;
        let uniform = s.x == s.y && s.y == s.z;
        let unrotated = child.rotation.vector == DVec3::ZERO;
        if !uniform && !unrotated {
            return None;
        }
        Some(Placement {
            translation: self.translation + self.rotation.rotate(s * child.translation),
            rotation: self.rotation * child.rotation,
            scale: s * child.scale,
        })
    }

    /// The same map as a matrix and a translation: column `k` is `q (S_k e_k) q*`.
    fn affine(&self) -> Affine {
        let column = |k: usize| self.rotation.rotate(self.scale[k] * DVec3::AXES[k]);
        Affine {
            linear: DMat3::from_cols(column(0), column(1), column(2)),
            translation: self.translation,
        }
    }
}

/// An affine map `x ↦ linear x + translation`, in `f64`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Affine {
    pub(super) linear: DMat3,
    pub(super) translation: DVec3,
}

impl Affine {
    /// The map as a 4×4 matrix (column-major, the last row `0 0 0 1`).
    pub(super) fn matrix(&self) -> DMat4 {
        DMat4::from_mat3_translation(self.linear, self.translation)
    }

    /// `self ∘ child`: `(L L_c, L T_c + T)`.
    fn then(&self, child: &Affine) -> Affine {
        Affine {
            linear: self.linear * child.linear,
            translation: self.linear * child.translation + self.translation,
        }
    }
}

/// The smallest singular value a placed node's world transform may have (the TOML instances'
/// smallest scale); below it the node is singular and what it places is left out.
pub(super) const SMALLEST_SCALE: f64 = 1e-12;

/// How far from 1 a camera's singular values may be and count as `f32` rounding (8 ulps: the
/// float32 noise in artists' scales, up to 7e-7, is within it) rather than a scale it drops.
const CAMERA_SCALE_NOISE: f64 = 8.0 * f32::EPSILON as f64;

/// A node's transform, local or world: a [`Placement`] as long as the quaternion composition
/// carries the product, else an [`Affine`] map (exact for any product).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Pose {
    Placed(Placement),
    Affine(Affine),
}

impl Pose {
    pub(super) const IDENTITY: Pose = Pose::Placed(Placement::IDENTITY);

    /// `self ∘ child`: by [`Placement::then`] where it applies (bit for bit the placements of
    /// before), else as affine maps.
    pub(super) fn then(&self, child: &Pose) -> Pose {
        match (self, child) {
            (Pose::Placed(p), Pose::Placed(c)) => p
                .then(c)
                .map_or_else(|| Pose::Affine(p.affine().then(&c.affine())), Pose::Placed),
            _ => Pose::Affine(self.affine().then(&child.affine())),
        }
    }

    fn affine(&self) -> Affine {
        match self {
            Pose::Placed(p) => p.affine(),
            Pose::Affine(a) => *a,
        }
    }

    /// Whether every number of the map is finite (a long chain of large scales overflows `f64`).
    fn is_finite(&self) -> bool {
        match self {
            Pose::Placed(p) => p.translation.is_finite() && p.scale.is_finite(),
            Pose::Affine(a) => a.translation.is_finite() && a.linear.is_finite(),
        }
    }

    /// The translation (the image of the node's origin).
    pub(super) fn translation(&self) -> DVec3 {
        match self {
            Pose::Placed(p) => p.translation,
            Pose::Affine(a) => a.translation,
        }
    }

    /// The instance placed by this world transform: a placement's as it is, an affine map's as two
    /// rotations around a scale ([`InstanceTransform::from_affine`]); `None` when it is singular
    /// (a singular value below [`SMALLEST_SCALE`]) or not finite.
    pub(super) fn instance(&self) -> Option<InstanceTransform> {
        let transform = match self {
            Pose::Placed(p) => InstanceTransform {
                translation: p.translation,
                rotation: p.rotation,
                scale: p.scale,
                mirror: None,
                inner: None,
            },
            Pose::Affine(a) => InstanceTransform::from_affine(a.linear, a.translation)?,
        };
        let regular = transform.scale.abs().min_element() >= SMALLEST_SCALE;
        (regular && transform.translation.is_finite() && transform.scale.is_finite())
            .then_some(transform)
    }

    /// The rigid part of this world transform, for a camera: a placement's translation and
    /// rotation; an affine map's translation and the rotation `U Vᵀ` of its polar decomposition
    /// (`M = U Σ Vᵀ = (U Vᵀ)(V Σ Vᵀ)`, [`crate::transform::svd`]). Also whether a scale, shear or mirror beyond
    /// `f32` rounding was dropped. `None` when singular.
    pub(super) fn rigid(&self) -> Option<(Placement, bool)> {
        let instance = self.instance()?;
        let rotation = match instance.inner {
            Some(inner) => (instance.rotation * inner).normalized()?,
            None => instance.rotation,
        };
        let dropped = (instance.scale - DVec3::ONE).abs().max_element() > CAMERA_SCALE_NOISE;
        let rigid = Placement {
            translation: instance.translation,
            rotation,
            scale: DVec3::ONE,
        };
        Some((rigid, dropped))
    }

    /// Where the node's −Z axis points (a directional light's direction): `q (−Z) q*` for a
    /// placement, `normalize(L (−Z))` for an affine map. `None` when singular.
    fn forward(&self) -> Option<DVec3> {
        match self {
            Pose::Placed(p) => Some(p.rotation.rotate(DVec3::NEG_Z).normalize()),
            Pose::Affine(a) => (a.linear * DVec3::NEG_Z).try_normalize(),
        }
    }
}

/// A camera node met by the walk: its rigid placement, camera index and node index.
pub(super) type CameraNode = (Placement, usize, usize);

/// The depth-first walk of a scene's nodes.
pub(super) struct Walk<'a> {
    pub(super) file: &'a Path,
    /// Each instance and camera met is reserved from it.
    pub(super) budget: &'a mut LoadBudget,
    /// Each mesh's bounding box (of its positions), to check where the instances put it.
    pub(super) mesh_bounds: Vec<(DVec3, DVec3)>,
    /// Whether each node has been visited (a node has one parent at most).
    pub(super) visited: Vec<bool>,
    /// Each node's parent (`None` for a root, and for the nodes not visited).
    pub(super) parents: Vec<Option<usize>>,
    pub(super) instances: Vec<Instance>,
    /// Each instance's node.
    pub(super) instance_nodes: Vec<usize>,
    /// Each camera node met.
    pub(super) cameras: Vec<CameraNode>,
    /// `KHR_lights_punctual` lights placed by their nodes.
    pub(super) lights: Vec<Light>,
    pub(super) warnings: Vec<String>,
}

/// A node waiting in the walk's stack: its index, its parent's world pose, and the highest
/// singular node above it (whose leaving out is warned about once).
struct Pending {
    node: usize,
    pose: Pose,
    singular_ancestor: Option<usize>,
}

impl<'a> Walk<'a> {
    /// A walk of `file`'s nodes placing `meshes`, reserving from `budget`.
    pub(super) fn new(
        file: &'a Path,
        node_count: usize,
        meshes: &[Mesh],
        budget: &'a mut LoadBudget,
    ) -> Self {
        Walk {
            file,
            budget,
            mesh_bounds: meshes.iter().map(mesh_bounds).collect(),
            visited: vec![false; node_count],
            parents: vec![None; node_count],
            instances: Vec::new(),
            instance_nodes: Vec::new(),
            cameras: Vec::new(),
            lights: Vec::new(),
            warnings: Vec::new(),
        }
    }

    /// Walks the trees under `roots`, depth first and in the order of the children (an explicit
    /// stack: any depth), placing what their nodes hold. Each node is marked when it is pushed, so
    /// a node listed twice (a cycle, a shared child, a root that is also a child) is an error at
    /// once and the stack never holds more than the document's nodes.
    pub(super) fn walk<'d>(
        &mut self,
        document: &'d gltf::Document,
        roots: impl IntoIterator<Item = gltf::Node<'d>>,
    ) -> Result<(), SceneError> {
        let nodes: Vec<gltf::Node> = document.nodes().collect();
        let roots: Vec<gltf::Node> = roots.into_iter().collect();
        let mut stack = Vec::new();
        for root in roots.iter().rev() {
            self.push(&mut stack, root, None, Pose::IDENTITY, None)?;
        }
        let mut warned_singular = None;
        while let Some(pending) = stack.pop() {
            let node = &nodes[pending.node];
            let at = node_path(node);
            let pose = pending.pose.then(&local_pose(self.file, node)?);
            let instance = pose.instance();
            let singular_ancestor =
                (pending.singular_ancestor).or_else(|| instance.is_none().then_some(node.index()));
            let places = node.mesh().is_some() || node.camera().is_some() || node.light().is_some();
            if places && !pose.is_finite() {
                self.within_range(&at, "places what it holds", f64::INFINITY)?;
            }
            match instance {
                Some(instance) => self.place(node, &pose, instance, &at)?,
                None if places && warned_singular != singular_ancestor => {
                    warned_singular = singular_ancestor;
                    let singular = &nodes[singular_ancestor.unwrap_or(node.index())];
                    self.warnings.push(format!(
                        "{}: {}: its world transform is singular (a zero scale) or not finite; \
                         what it and the nodes below it place is left out",
                        self.file.display(),
                        node_path(singular)
                    ));
                }
                None => {}
            }
            let children: Vec<gltf::Node> = node.children().collect();
            for child in children.iter().rev() {
                self.push(
                    &mut stack,
                    child,
                    Some(node.index()),
                    pose,
                    singular_ancestor,
                )?;
            }
        }
        let pushed = self.visited.iter().filter(|&&v| v).count();
        self.budget
            .release((pushed * (size_of::<Pending>() + size_of::<usize>())) as u64);
        Ok(())
    }

    /// Pushes `node` (a child of `parent`, whose world pose is `pose`) onto the walk's stack,
    /// marking it visited: an error if it already is.
    fn push(
        &mut self,
        stack: &mut Vec<Pending>,
        node: &gltf::Node,
        parent: Option<usize>,
        pose: Pose,
        singular_ancestor: Option<usize>,
    ) -> Result<(), SceneError> {
        if std::mem::replace(&mut self.visited[node.index()], true) {
            return Err(self.revisited(node, parent));
        }
        self.parents[node.index()] = parent;
        self.reserve::<Pending>(&node_path(node), "walking the node tree")?;
        stack.push(Pending {
            node: node.index(),
            pose,
            singular_ancestor,
        });
        Ok(())
    }

    /// The error for a node reached a second time: a cycle if it is an ancestor of the node
    /// listing it, else a node with two parents.
    fn revisited(&self, node: &gltf::Node, parent: Option<usize>) -> SceneError {
        let at = node_path(node);
        let mut ancestors = std::iter::successors(parent, |&n| self.parents[n]);
        if ancestors.any(|n| n == node.index()) {
            return error(
                self.file,
                at,
                "is its own ancestor (the node graph has a cycle)",
            );
        }
        error(
            self.file,
            at,
            "is reached a second time: glTF nodes form trees, in which a node has one parent \
             at most and a scene lists only roots",
        )
    }

    /// Places the mesh, camera and light of `node`, whose world pose `pose` is regular
    /// (`instance`), each checked to lie within [`MAX_COORDINATE`].
    fn place(
        &mut self,
        node: &gltf::Node,
        pose: &Pose,
        instance: InstanceTransform,
        at: &str,
    ) -> Result<(), SceneError> {
        if let Some(mesh) = node.mesh() {
            // A skinned mesh is placed by its joints, its node's transform ignored (glTF 2.0
            // §3.7.3.3): the identity here, its posed range checked as it is posed (skins.rs).
            let transform = if node.skin().is_some() {
                InstanceTransform::default()
            } else {
                let (lo, hi) = self.mesh_bounds[mesh.index()];
                let (lo, hi) = if lo.cmple(hi).all() {
                    instance.world_from_local_box(lo, hi)
                } else {
                    (instance.translation, instance.translation)
                };
                self.within_range(at, "places its mesh", lo.abs().max(hi.abs()).max_element())?;
                instance
            };
            self.reserve::<Instance>(at, "placing its mesh")?;
            self.instances.push(Instance {
                mesh: mesh.index(),
                transform,
                color: None,
                reflectance: 0.0,
            });
            self.instance_nodes.push(node.index());
        }
        if let Some(camera) = node.camera() {
            self.within_range(
                at,
                "places its camera",
                pose.translation().abs().max_element(),
            )?;
            let (rigid, dropped) = pose.rigid().expect("a regular pose");
            if dropped {
                self.warnings.push(format!(
                    "{}: {at}: a camera's world transform has a scale, shear or mirror; the camera \
                     takes only its rotation and translation",
                    self.file.display()
                ));
            }
            self.reserve::<CameraNode>(at, "placing its camera")?;
            self.cameras.push((rigid, camera.index(), node.index()));
        }
        if let Some(light) = node.light() {
            self.within_range(
                at,
                "places its light",
                pose.translation().abs().max_element(),
            )?;
            self.light(&light, pose, at)?;
        }
        Ok(())
    }

    /// An error naming `at` when `magnitude` (a placed coordinate) is beyond [`MAX_COORDINATE`]
    /// or not a number.
    fn within_range(&self, at: &str, what: &str, magnitude: f64) -> Result<(), SceneError> {
        if magnitude <= MAX_COORDINATE {
            return Ok(());
        }
        Err(error(
            self.file,
            at,
            format!(
                "{what} at coordinates of magnitude {magnitude:e}, beyond the supported \
                 {MAX_COORDINATE:e} (its world transform, composed down the tree)"
            ),
        ))
    }
}

/// The bounding box of a mesh's positions (`lo > hi` for none).
fn mesh_bounds(mesh: &Mesh) -> (DVec3, DVec3) {
    mesh.positions.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(p.as_dvec3()), hi.max(p.as_dvec3())),
    )
}

impl Walk<'_> {
    /// Reserves what a `T` met at `at` takes, with its node's index.
    fn reserve<T>(&mut self, at: &str, what: &str) -> Result<(), SceneError> {
        let bytes = size_of::<T>() + size_of::<usize>();
        self.budget.reserve(self.file, at, what, bytes as u64)
    }

    /// A `KHR_lights_punctual` light at `pose`: directional along the node's −Z, or a point at
    /// its origin, of `color · intensity` (glTF's lux and candela taken as quatrace's radiance
    /// and intensity). Spot lights are warned about and left out.
    fn light(
        &mut self,
        light: &gltf::khr_lights_punctual::Light,
        pose: &Pose,
        at: &str,
    ) -> Result<(), SceneError> {
        use gltf::khr_lights_punctual::Kind;
        let power = Vec3::from(light.color()) * light.intensity();
        if !power.is_finite() || power.max_element() > 1e30 || power.min_element() < 0.0 {
            return Err(error(
                self.file,
                format!("{at}.extensions.KHR_lights_punctual"),
                format!("a light of colour × intensity {power}: must be finite, ≥ 0 and ≤ 1e30"),
            ));
        }
        match light.kind() {
            Kind::Directional => self.lights.push(Light::Directional {
                direction: pose.forward().expect("a regular pose"),
                radiance: power,
            }),
            Kind::Point => self.lights.push(Light::Point {
                position: pose.translation(),
                intensity: power,
            }),
            Kind::Spot { .. } => self.warnings.push(format!(
                "{}: {at}: spot lights are not read; this one is left out",
                self.file.display()
            )),
        }
        Ok(())
    }
}

/// `nodes[i]` and its name.
pub(super) fn node_path(node: &gltf::Node) -> String {
    match node.name() {
        Some(name) => format!("nodes[{}] ('{name}')", node.index()),
        None => format!("nodes[{}]", node.index()),
    }
}

/// A node's own transform: its TRS as a placement, or its matrix ([`matrix_pose`]).
pub(super) fn local_pose(file: &Path, node: &gltf::Node) -> Result<Pose, SceneError> {
    let at = node_path(node);
    match node.transform() {
        gltf::scene::Transform::Decomposed {
            translation,
            rotation,
            scale,
        } => {
            let rotation = Quaternion::from_xyzw(rotation.map(f64::from))
                .normalized()
                .ok_or_else(|| error(file, format!("{at}.rotation"), "is the zero quaternion"))?;
            let placement = Placement {
                translation: DVec3::from(translation.map(f64::from)),
                rotation,
                scale: DVec3::from(scale.map(f64::from)),
            };
            if !(placement.translation.is_finite() && placement.scale.is_finite()) {
                return Err(error(
                    file,
                    &at,
                    "a translation or scale that is not finite",
                ));
            }
            Ok(Pose::Placed(placement))
        }
        gltf::scene::Transform::Matrix { matrix } => {
            matrix_pose(matrix).map_err(|why| error(file, format!("{at}.matrix"), why))
        }
    }
}

/// How far from orthogonal a matrix's unit axes may be for it to be taken as a placement: the
/// `f32` rounding of a rotation's entries (beyond it, the matrix is kept as it is, an affine map).
const ORTHOGONAL_TO_F32: f64 = 2.0 * f32::EPSILON as f64;

/// A column-major 4×4 matrix as a pose: a placement (translation, rotation, per-axis scale) when
/// its axes are orthogonal to `f32` rounding and none is zero, else the affine map itself (a
/// shear, or singular: the walk leaves out what it places). An error for an entry that is not
/// finite or a projective last row (invalid glTF).
pub(super) fn matrix_pose(m: [[f32; 4]; 4]) -> Result<Pose, String> {
    if !m.iter().flatten().all(|x| x.is_finite()) {
        return Err("has an entry that is not finite (beyond the range of f32)".into());
    }
    if [m[0][3], m[1][3], m[2][3]] != [0.0; 3] || m[3][3] != 1.0 {
        return Err(
            "has a projective part (its last row is not 0 0 0 1), which glTF does not allow".into(),
        );
    }
    let column = |c: usize| DVec3::new(f64::from(m[c][0]), f64::from(m[c][1]), f64::from(m[c][2]));
    let (c0, c1, c2) = (column(0), column(1), column(2));
    let translation = column(3);
    let affine = Pose::Affine(Affine {
        linear: DMat3::from_cols(c0, c1, c2),
        translation,
    });
    let mut scale = DVec3::new(c0.length(), c1.length(), c2.length());
    if !(scale.min_element() > SMALLEST_SCALE) {
        return Ok(affine);
    }
    if c0.cross(c1).dot(c2) < 0.0 {
        scale.x = -scale.x;
    }
    let axes = DMat3::from_cols(c0 / scale.x, c1 / scale.y, c2 / scale.z);
    let off_orthogonal = (axes.transpose() * axes - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0f64, |worst, x| worst.max(x.abs()));
    if off_orthogonal > ORTHOGONAL_TO_F32 {
        return Ok(affine);
    }
    let rotation = Quaternion::from_dquat(DQuat::from_mat3(&axes))
        .normalized()
        .ok_or("has no rotation")?;
    Ok(Pose::Placed(Placement {
        translation,
        rotation,
        scale,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn placement(t: [f64; 3], axis: [f64; 3], angle: f64, s: [f64; 3]) -> Placement {
        Placement {
            translation: DVec3::from(t),
            rotation: Quaternion::from_axis_angle(DVec3::from(axis).normalize(), angle),
            scale: DVec3::from(s),
        }
    }

    /// Where the quaternion composition applies (a uniform scale, or an unrotated child), the
    /// pose is its placement, bit for bit; otherwise the affine product, which is the matrices'.
    #[test]
    fn poses_compose_as_placements_where_they_can_and_as_matrices_otherwise() {
        let uniform = placement([1.0, 2.0, 3.0], [1.0, 1.0, 0.0], 0.4, [2.0; 3]);
        let stretched = placement([1.0, 2.0, 3.0], [1.0, 1.0, 0.0], 0.4, [1.0, 2.0, 1.0]);
        let rotated = placement([0.5, 0.0, -1.0], [0.0, 0.0, 1.0], 1.1, [1.0, 1.0, 3.0]);
        let unrotated = Placement {
            rotation: Quaternion::IDENTITY,
            ..rotated
        };
        for (parent, child) in [(uniform, rotated), (stretched, unrotated)] {
            let composed = Pose::Placed(parent).then(&Pose::Placed(child));
            assert_eq!(composed, Pose::Placed(parent.then(&child).unwrap()));
        }
        let Pose::Affine(product) = Pose::Placed(stretched).then(&Pose::Placed(rotated)) else {
            panic!("a non-uniform scale above a rotation is affine");
        };
        let matrix = |p: &Placement| {
            glam::DMat4::from_scale_rotation_translation(
                p.scale,
                p.rotation.to_dquat(),
                p.translation,
            )
        };
        let expected = matrix(&stretched) * matrix(&rotated);
        let ours = glam::DMat4::from_mat3_translation(product.linear, product.translation);
        assert!(ours.abs_diff_eq(expected, 1e-15), "{ours} {expected}");
        let instance = Pose::Affine(product).instance().unwrap();
        let p = DVec3::new(0.3, -0.7, 1.9);
        let world = instance.world_from_local_point(p);
        assert!((world - expected.transform_point3(p)).length() < 1e-14);
    }

    /// A matrix is a placement when its axes are orthogonal to `f32` rounding, kept as an affine
    /// map when sheared or singular, and refused when projective or not finite.
    #[test]
    fn matrices_become_placements_affine_maps_or_errors() {
        let columns = |c: [f32; 9], t: [f32; 3]| {
            [
                [c[0], c[1], c[2], 0.0],
                [c[3], c[4], c[5], 0.0],
                [c[6], c[7], c[8], 0.0],
                [t[0], t[1], t[2], 1.0],
            ]
        };
        let turned = columns(
            [0.0, 1.0, 0.0, -2.0, 0.0, 0.0, 0.0, 0.0, 3.0],
            [1.0, 2.0, 3.0],
        );
        let Ok(Pose::Placed(p)) = matrix_pose(turned) else {
            panic!("a rotation and scale is a placement");
        };
        assert_eq!(p.scale, DVec3::new(1.0, 2.0, 3.0));
        assert_eq!(p.translation, DVec3::new(1.0, 2.0, 3.0));
        let sheared = columns([1.0, 0.0, 0.0, 6e-4, 1.0, 0.0, 0.0, 0.0, 1.0], [0.0; 3]);
        assert!(matches!(matrix_pose(sheared), Ok(Pose::Affine(_))));
        let singular = columns([0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], [0.0; 3]);
        let pose = matrix_pose(singular).unwrap();
        assert!(matches!(pose, Pose::Affine(_)) && pose.instance().is_none());
        let mut projective = turned;
        projective[2][3] = 0.5;
        assert!(matrix_pose(projective).unwrap_err().contains("projective"));
        let mut infinite = turned;
        infinite[3][0] = f32::INFINITY;
        assert!(matrix_pose(infinite).unwrap_err().contains("not finite"));
    }

    /// A camera under a stretched parent keeps the polar rotation `U Vᵀ`: for a rotation after a
    /// scale along its own axes that is the rotation itself.
    #[test]
    fn a_camera_takes_the_polar_rotation() {
        let stretched = placement([0.0; 3], [0.0, 1.0, 0.0], 0.0, [1.0, 2.0, 1.0]);
        let turned = placement([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], 0.6, [1.0; 3]);
        let scaled_after = turned.then(&stretched).unwrap().affine();
        let (rigid, dropped) = Pose::Affine(scaled_after).rigid().unwrap();
        assert!(dropped);
        assert!((rigid.rotation.dot(turned.rotation).abs() - 1.0).abs() < 1e-15);
        assert_eq!(rigid.translation, turned.translation);
        let (plain, dropped) = Pose::Placed(turned).rigid().unwrap();
        assert!(!dropped);
        assert_eq!(plain, turned);
    }
}
