//! glTF nodes: their transforms, composed down each tree of the scene by quaternion products and
//! sandwiches, placing meshes, cameras and lights.

use super::error;
use crate::quat::Quaternion;
use crate::scene::Light;
use crate::scene::{Instance, LoadBudget, SceneError};
use crate::transform::InstanceTransform;
use glam::{DMat3, DQuat, DVec3, Vec3};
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
}

/// A camera node met by the walk: its placement, camera index and node index.
pub(super) type CameraNode = (Placement, usize, usize);

/// The depth-first walk of a scene's nodes.
pub(super) struct Walk<'a> {
    pub(super) file: &'a Path,
    /// Each instance and camera met is reserved from it.
    pub(super) budget: &'a mut LoadBudget,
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
    /// The nodes from the root to the one being visited.
    pub(super) path: Vec<usize>,
}

impl Walk<'_> {
    pub(super) fn visit(
        &mut self,
        node: &gltf::Node,
        parent: &Placement,
    ) -> Result<(), SceneError> {
        let at = node_path(node);
        if self.path.contains(&node.index()) || self.path.len() > 1000 {
            return Err(error(
                self.file,
                &at,
                "is its own ancestor (the node graph has a cycle)",
            ));
        }
        if std::mem::replace(&mut self.visited[node.index()], true) {
            return Err(error(
                self.file,
                &at,
                "is reached a second time: glTF nodes form trees, in which a node has one parent \
                 at most and a scene lists only roots",
            ));
        }
        self.parents[node.index()] = self.path.last().copied();
        self.path.push(node.index());
        let local = local_placement(self.file, node)?;
        let placement = parent.then(&local).ok_or_else(|| {
            error(
                self.file,
                &at,
                "an ancestor's non-uniform scale and this node's rotation make a shear, which an \
                 instance cannot carry",
            )
        })?;
        if let Some(mesh) = node.mesh() {
            let transform = InstanceTransform {
                translation: placement.translation,
                rotation: placement.rotation,
                scale: placement.scale,
                mirror: None,
                inner: None,
            };
            if !(transform.scale.abs().min_element() >= 1e-12) {
                return Err(error(self.file, &at, "a zero scale: the node is singular"));
            }
            self.reserve::<Instance>(&at, "placing its mesh")?;
            self.instances.push(Instance {
                mesh: mesh.index(),
                transform,
                color: None,
                reflectance: 0.0,
            });
            self.instance_nodes.push(node.index());
        }
        if let Some(camera) = node.camera() {
            self.reserve::<CameraNode>(&at, "placing its camera")?;
            self.cameras.push((placement, camera.index(), node.index()));
        }
        if let Some(light) = node.light() {
            self.light(&light, &placement, &at)?;
        }
        for child in node.children() {
            self.visit(&child, &placement)?;
        }
        self.path.pop();
        Ok(())
    }
}

impl Walk<'_> {
    /// Reserves what a `T` met at `at` takes, with its node's index.
    fn reserve<T>(&mut self, at: &str, what: &str) -> Result<(), SceneError> {
        let bytes = std::mem::size_of::<T>() + std::mem::size_of::<usize>();
        self.budget.reserve(self.file, at, what, bytes as u64)
    }

    /// A `KHR_lights_punctual` light at `placement`: directional along the node's −Z, or a point
    /// at its origin, of `color · intensity` (glTF's lux and candela taken as quatrace's radiance
    /// and intensity). Spot lights are warned about and left out.
    fn light(
        &mut self,
        light: &gltf::khr_lights_punctual::Light,
        placement: &Placement,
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
                direction: placement.rotation.rotate(DVec3::NEG_Z).normalize(),
                radiance: power,
            }),
            Kind::Point => self.lights.push(Light::Point {
                position: placement.translation,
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

/// A node's own placement: its TRS, or its matrix decomposed (refused with a shear or singular).
pub(super) fn local_placement(file: &Path, node: &gltf::Node) -> Result<Placement, SceneError> {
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
            Ok(placement)
        }
        gltf::scene::Transform::Matrix { matrix } => {
            decompose(matrix).map_err(|why| error(file, format!("{at}.matrix"), why))
        }
    }
}

/// A column-major 4×4 matrix as translation, rotation and per-axis scale, if it has no shear,
/// no projection and is not singular.
pub(super) fn decompose(m: [[f32; 4]; 4]) -> Result<Placement, String> {
    let column = |c: usize| DVec3::new(f64::from(m[c][0]), f64::from(m[c][1]), f64::from(m[c][2]));
    let (c0, c1, c2) = (column(0), column(1), column(2));
    if [m[0][3], m[1][3], m[2][3]] != [0.0; 3] || m[3][3] != 1.0 {
        return Err("has a projective part (its last row is not 0 0 0 1)".into());
    }
    let mut scale = DVec3::new(c0.length(), c1.length(), c2.length());
    if !(scale.min_element() > 1e-12) || !scale.is_finite() {
        return Err("is singular (a zero scale)".into());
    }
    if c0.cross(c1).dot(c2) < 0.0 {
        scale.x = -scale.x;
    }
    let axes = DMat3::from_cols(c0 / scale.x, c1 / scale.y, c2 / scale.z);
    let off_orthogonal = (axes.transpose() * axes - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0f64, |worst, x| worst.max(x.abs()));
    if off_orthogonal > 1e-5 {
        return Err(format!("has a shear (its axes are {off_orthogonal:.1e} from orthogonal), which an instance cannot carry"));
    }
    let rotation = Quaternion::from_dquat(DQuat::from_mat3(&axes))
        .normalized()
        .ok_or("has no rotation")?;
    Ok(Placement {
        translation: DVec3::new(f64::from(m[3][0]), f64::from(m[3][1]), f64::from(m[3][2])),
        rotation,
        scale,
    })
}
