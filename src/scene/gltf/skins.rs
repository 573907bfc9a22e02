//! glTF skins and deformed meshes: each vertex's joints and weights, read beside it; the joints'
//! world matrices at a time, composed down the node tree from the nodes' animated TRS; and the
//! meshes that morph targets and skins move, posed at each frame (docs/math.md, skinning and
//! morph targets): `v' = Σᵢ wᵢ·Jᵢ·(base + Σₖ wₖ·Δₖ)` with `Jᵢ = World(jointᵢ)·InverseBindᵢ`.

use super::animation::NodeChannels;
use super::error;
use super::morphs::{morphed, static_weights, MorphWeights, Target};
use super::nodes::{self, local_pose, node_path, Placement};
use crate::quat::Quaternion;
use crate::scene::budget::mesh_bytes;
use crate::scene::{positions_from_parsed, Instance, LoadBudget, Mesh, SceneError, MAX_COORDINATE};
use crate::transform::InstanceTransform;
use glam::{DMat3, DMat4, DVec3, Vec3};
use std::collections::HashMap;
use std::mem::size_of;
use std::path::Path;
use std::sync::Arc;

/// A mesh's vertices as the file gives them, in the mesh's order of vertices, kept for the meshes
/// that have morph targets or joints: what posing starts from.
#[derive(Clone, Debug, Default, PartialEq)]
pub(super) struct Rest {
    pub(super) positions: Vec<Vec3>,
    /// Each vertex's normal (zero in a primitive without normals); empty if none has any.
    pub(super) normals: Vec<Vec3>,
    pub(super) targets: Vec<Target>,
    pub(super) influences: Influences,
}

/// Each vertex's joints (indices into its skin's `joints`) and weights: `JOINTS_n` and
/// `WEIGHTS_n`, four for each set `n`.
#[derive(Clone, Debug, Default, PartialEq)]
pub(super) struct Influences {
    /// Four for each set of the primitive with the most.
    pub(super) per_vertex: usize,
    pub(super) joints: Vec<u16>,
    pub(super) weights: Vec<f32>,
    /// Each primitive's path and the highest joint it weighs (`None` without `JOINTS_0`).
    pub(super) primitives: Vec<(String, Option<u16>)>,
}

/// How many `JOINTS_n` sets a primitive has (the `n` from 0 that it has without a gap).
pub(super) fn joint_sets(primitive: &gltf::Primitive) -> usize {
    (0..)
        .take_while(|&n| primitive.get(&gltf::Semantic::Joints(n)).is_some())
        .count()
}

/// Reads one primitive's joints and weights (its `count` vertices) onto the end of `influences`:
/// each set's four joints and weights, zero weights for the sets it lacks. A set of joints without
/// its weights (or the reverse), a count that is not the vertices', or a weight that is not finite
/// is an error naming the attribute.
pub(super) fn read_influences<'a, F: Clone + Fn(gltf::Buffer<'a>) -> Option<&'a [u8]>>(
    path: &Path,
    at: &str,
    reader: &gltf::mesh::Reader<'a, 'a, F>,
    count: usize,
    influences: &mut Influences,
) -> Result<(), SceneError> {
    let stride = influences.per_vertex;
    let start = influences.weights.len();
    influences.joints.resize(start + count * stride, 0);
    influences.weights.resize(start + count * stride, 0.0);
    let mut highest = None;
    for set in 0..stride / 4 {
        let (joints, weights) = match (
            reader.read_joints(set as u32),
            reader.read_weights(set as u32),
        ) {
            (None, None) => continue,
            (Some(joints), Some(weights)) => (joints.into_u16(), weights.into_f32()),
            (joints, _) => {
                let (has, lacks) = if joints.is_some() {
                    ("JOINTS", "WEIGHTS")
                } else {
                    ("WEIGHTS", "JOINTS")
                };
                let message = format!("has {has}_{set} but no {lacks}_{set}");
                return Err(error(path, format!("{at}.attributes"), message));
            }
        };
        let mismatch = |what: &str, n: usize| {
            let message = format!("has {n} values for {count} vertices");
            error(path, format!("{at}.attributes.{what}_{set}"), message)
        };
        let (joints, weights): (Vec<[u16; 4]>, Vec<[f32; 4]>) =
            (joints.collect(), weights.collect());
        for (what, n) in [("JOINTS", joints.len()), ("WEIGHTS", weights.len())] {
            if n != count {
                return Err(mismatch(what, n));
            }
        }
        for (v, (j, w)) in joints.iter().zip(&weights).enumerate() {
            if let Some(bad) = w.iter().find(|w| !w.is_finite()) {
                let message = format!("holds the weight {bad} (vertex {v}), not finite");
                return Err(error(
                    path,
                    format!("{at}.attributes.WEIGHTS_{set}"),
                    message,
                ));
            }
            let slot = start + v * stride + 4 * set;
            influences.joints[slot..][..4].copy_from_slice(j);
            influences.weights[slot..][..4].copy_from_slice(w);
            let weighed = (j.iter().zip(w))
                .filter(|(_, &w)| w != 0.0)
                .map(|(&j, _)| j);
            highest = highest.max(weighed.max());
        }
    }
    let has_joints = reader.read_joints(0).is_some();
    influences
        .primitives
        .push((at.to_string(), has_joints.then_some(highest.unwrap_or(0))));
    Ok(())
}

/// A node's own transform as the skeleton composes it: its TRS (animated by its channels), or its
/// matrix as it is when nothing animates it.
#[derive(Clone, Debug, PartialEq)]
enum Local {
    Trs(Placement),
    Matrix(DMat4),
}

/// A node on the way from a root of the scene to a joint.
#[derive(Clone, Debug, PartialEq)]
struct SkeletonNode {
    /// Its parent's index among the skeleton's nodes (which comes before it).
    parent: Option<usize>,
    local: Local,
    channels: Option<NodeChannels>,
}

impl SkeletonNode {
    /// Bounds on its local matrix at any time: the norm of its linear part (its scale's largest,
    /// rotations being unit; a matrix's Frobenius norm) and the length of its translation (the
    /// largest of its keys', which bounds their interpolations).
    fn local_bounds(&self) -> (f64, f64) {
        match &self.local {
            Local::Matrix(m) => (linear_norm(m), m.w_axis.truncate().length()),
            Local::Trs(trs) => {
                let keys = self.channels.iter().filter_map(|c| c.translation.as_ref());
                let keyed = keys.flat_map(|s| &s.values).map(|t| t.length());
                let translation = keyed.fold(trs.translation.length(), f64::max);
                let scales = self.channels.iter().filter_map(|c| c.scale.as_ref());
                let scale = (scales
                    .flat_map(|s| &s.values)
                    .map(|s| s.abs().max_element()))
                .fold(trs.scale.abs().max_element(), f64::max);
                (scale, translation)
            }
        }
    }

    /// Its local matrix at `time` seconds: `T·R·S` of its translation, rotation and scale, each
    /// its channel's value where it is animated (glTF 2.0, 3.5.3 and 3.11).
    fn local_at(&self, time: f64) -> DMat4 {
        let mut trs = match &self.local {
            Local::Matrix(matrix) => return *matrix,
            Local::Trs(trs) => *trs,
        };
        if let Some(channels) = &self.channels {
            if let Some(t) = &channels.translation {
                trs.translation = t.at(time, |a, b, u| a.lerp(b, u));
            }
            if let Some(r) = &channels.rotation {
                trs.rotation = r.at(time, |a, b, u| a.slerp(b, u));
            }
            if let Some(s) = &channels.scale {
                trs.scale = s.at(time, |a, b, u| a.lerp(b, u));
            }
        }
        DMat4::from_scale_rotation_translation(trs.scale, trs.rotation.to_dquat(), trs.translation)
    }

    /// Its channels' first and last key times of translation, rotation and scale.
    fn key_times(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.channels
            .iter()
            .flat_map(|c| {
                let t = c.translation.as_ref().map(|s| &s.times);
                let r = c.rotation.as_ref().map(|s| &s.times);
                let s = c.scale.as_ref().map(|s| &s.times);
                t.into_iter().chain(r).chain(s)
            })
            .map(|times| (times[0], times[times.len() - 1]))
    }
}

/// A skin's joints, with the nodes above them.
#[derive(Clone, Debug, PartialEq)]
struct Skeleton {
    /// Every node from the scene's roots down to each joint, each after its parent.
    nodes: Vec<SkeletonNode>,
    /// Each joint's index among `nodes` and its inverse bind matrix.
    joints: Vec<(usize, DMat4)>,
}

impl Skeleton {
    /// Bounds on each joint matrix at any time: the norm of its linear part and the length of its
    /// translation, composed as the matrices are (`‖A·B‖ ≤ ‖A‖·‖B‖`, `|t| ≤ |t_A| + ‖A‖·|t_B|`).
    fn joint_bounds(&self) -> Vec<(f64, f64)> {
        let mut world: Vec<(f64, f64)> = Vec::with_capacity(self.nodes.len());
        for node in &self.nodes {
            let (a, t) = node.local_bounds();
            world.push(node.parent.map_or((a, t), |p| {
                let (pa, pt) = world[p];
                (pa * a, pt + pa * t)
            }));
        }
        (self.joints.iter())
            .map(|(node, inverse_bind)| {
                let (a, t) = world[*node];
                (
                    a * linear_norm(inverse_bind),
                    t + a * inverse_bind.w_axis.truncate().length(),
                )
            })
            .collect()
    }

    /// The joint matrices at `time`: `Jᵢ = World(jointᵢ)·InverseBindᵢ`, each node's world matrix
    /// its parent's times its local one.
    fn joint_matrices(&self, time: f64) -> Vec<DMat4> {
        let mut world: Vec<DMat4> = Vec::with_capacity(self.nodes.len());
        for node in &self.nodes {
            let local = node.local_at(time);
            world.push(node.parent.map_or(local, |p| world[p] * local));
        }
        (self.joints.iter())
            .map(|&(node, inverse_bind)| world[node] * inverse_bind)
            .collect()
    }
}

/// Where a deformed mesh's morph target weights come from.
#[derive(Clone, Debug, PartialEq)]
enum Weights {
    /// A node's or the mesh's `weights` (zeros without).
    Static(Vec<f64>),
    /// The node's `weights` channel.
    Animated(MorphWeights),
}

/// What poses a deformed mesh at one time: its morph target weights and its joint matrices (none
/// unskinned).
#[derive(Clone, Debug, PartialEq)]
pub struct Pose {
    weights: Vec<f64>,
    joints: Vec<DMat4>,
}

/// A mesh that morph targets or a skin move: what it is made of, and how it is posed.
#[derive(Clone, Debug, PartialEq)]
pub struct Deformation {
    /// The mesh it poses, an index into [`crate::scene::Scene::meshes`].
    pub mesh: usize,
    rest: Arc<Rest>,
    /// Frame `F` is the animation at `F / fps` seconds.
    fps: f64,
    weights: Weights,
    skeleton: Option<Skeleton>,
    /// The pose its mesh has now.
    posed: Option<Pose>,
}

impl Deformation {
    /// Checks that no pose puts a vertex beyond [`MAX_COORDINATE`] (of the origin, for a skinned
    /// mesh, else of its node), from bounds on every pose: `|p| ≤ |base| + Σₖ |wₖ|·|Δₖ|` with each
    /// weight's largest, `|v'| ≤ Σᵢ |wᵢ|·(‖Aᵢ‖·|p| + |tᵢ|)` with each joint matrix's bounds. An
    /// error names `at`.
    fn check_reach(&self, file: &Path, at: &str) -> Result<(), SceneError> {
        let weights = match &self.weights {
            Weights::Static(weights) => weights.iter().map(|w| w.abs()).collect(),
            Weights::Animated(channel) => channel.largest(),
        };
        let joints = (self.skeleton.as_ref()).map_or(Vec::new(), Skeleton::joint_bounds);
        let rest = &*self.rest;
        let reach = |v: usize| {
            let length = |d: &[Vec3]| d.get(v).map_or(0.0, |d| d.as_dvec3().length());
            let targets = rest.targets.iter().zip(&weights);
            let p = targets.fold(rest.positions[v].as_dvec3().length(), |p, (target, w)| {
                p + w * length(&target.positions)
            });
            if joints.is_empty() {
                return p;
            }
            let slots = v * rest.influences.per_vertex..(v + 1) * rest.influences.per_vertex;
            let influences = rest.influences.joints[slots.clone()]
                .iter()
                .zip(&rest.influences.weights[slots]);
            influences.fold(0.0, |reach, (&j, &w)| {
                let (a, t) = joints[usize::from(j)];
                reach + f64::from(w.abs()) * (a * p + t)
            })
        };
        let farthest = (0..rest.positions.len()).map(reach).fold(0.0, f64::max);
        if farthest <= MAX_COORDINATE {
            return Ok(());
        }
        let message = format!(
            "its posed vertices may reach {farthest:e} from the origin, beyond {MAX_COORDINATE:e}"
        );
        Err(error(file, at, message))
    }

    /// Poses `mesh` (its [`Deformation::mesh`]) at `frame`, unless it is posed so already.
    pub fn set_frame(&mut self, frame: f64, mesh: &mut Mesh) {
        let pose = self.pose_at(frame / self.fps);
        if self.posed.as_ref() != Some(&pose) {
            self.apply(&pose, mesh);
            self.posed = Some(pose);
        }
    }

    /// The pose its mesh has now (`None` before the first [`Deformation::set_frame`]).
    pub fn pose(&self) -> Option<&Pose> {
        self.posed.as_ref()
    }

    /// The frames from its first key to its last, or `None` if nothing animates it.
    pub fn frames(&self) -> Option<(f64, f64)> {
        let weights = match &self.weights {
            Weights::Animated(channel) => Some(channel.times()),
            Weights::Static(_) => None,
        };
        let joints = self
            .skeleton
            .iter()
            .flat_map(|s| &s.nodes)
            .flat_map(SkeletonNode::key_times);
        (weights.into_iter().chain(joints))
            .reduce(|(lo, hi), (a, b)| (lo.min(a), hi.max(b)))
            .map(|(first, last)| (first * self.fps, last * self.fps))
    }

    fn pose_at(&self, time: f64) -> Pose {
        Pose {
            weights: match &self.weights {
                Weights::Static(weights) => weights.clone(),
                Weights::Animated(channel) => channel.at(time),
            },
            joints: (self.skeleton.as_ref()).map_or(Vec::new(), |s| s.joint_matrices(time)),
        }
    }

    /// Sets `mesh`'s positions and corner normals to those of `pose`: each vertex morphed, then
    /// skinned by its blended joint matrix `M = Σᵢ wᵢ·Jᵢ` (`M·v`, normals by `M`'s inverse
    /// transpose, normalised), in `f64`; the positions as the nearest `f32`s with the `f64`s
    /// kept where they differ ([`positions_from_parsed`]).
    fn apply(&self, pose: &Pose, mesh: &mut Mesh) {
        use rayon::prelude::*;
        let rest = &*self.rest;
        let has_normals = !rest.normals.is_empty();
        let (positions, normals): (Vec<DVec3>, Vec<Vec3>) = (0..rest.positions.len())
            .into_par_iter()
            .map(|v| {
                let deltas = |of: fn(&Target) -> &[Vec3]| rest.targets.iter().map(of);
                let p = morphed(
                    rest.positions[v],
                    v,
                    deltas(|t| &t.positions),
                    &pose.weights,
                );
                let n = if has_normals {
                    morphed(rest.normals[v], v, deltas(|t| &t.normals), &pose.weights)
                } else {
                    DVec3::ZERO
                };
                if pose.joints.is_empty() {
                    return (p, n.normalize_or_zero().as_vec3());
                }
                let m = blended_matrix(&rest.influences, v, &pose.joints);
                let normal = normal_matrix(&m) * n;
                (m.transform_point3(p), normal.normalize_or_zero().as_vec3())
            })
            .unzip();
        (mesh.positions, mesh.parsed_positions) = positions_from_parsed(positions);
        if has_normals && !mesh.surface.corner_normals.is_empty() {
            for (corners, triangle) in mesh.surface.corner_normals.iter_mut().zip(&mesh.triangles) {
                *corners = triangle.map(|v| normals[v as usize]);
            }
        }
    }
}

/// The Frobenius norm of a matrix's 3 × 3 linear part (which bounds how much it lengthens).
fn linear_norm(m: &DMat4) -> f64 {
    let axes = [m.x_axis, m.y_axis, m.z_axis].map(|a| a.truncate().length_squared());
    axes.iter().sum::<f64>().sqrt()
}

/// A vertex's blended joint matrix `Σᵢ wᵢ·Jᵢ` over its influences (`joints` by skin joint).
fn blended_matrix(influences: &Influences, vertex: usize, joints: &[DMat4]) -> DMat4 {
    let slots = vertex * influences.per_vertex..(vertex + 1) * influences.per_vertex;
    (influences.joints[slots.clone()]
        .iter()
        .zip(&influences.weights[slots]))
    .filter(|(_, &w)| w != 0.0)
    .fold(DMat4::ZERO, |m, (&j, &w)| {
        m + joints[usize::from(j)] * f64::from(w)
    })
}

/// The matrix that carries normals under `m`: its 3 × 3 part's inverse transpose, up to a positive
/// factor (the cofactor matrix times the determinant's sign), so that a singular `m` gives zero
/// rather than infinities.
fn normal_matrix(m: &DMat4) -> DMat3 {
    let (a, b, c) = (
        m.x_axis.truncate(),
        m.y_axis.truncate(),
        m.z_axis.truncate(),
    );
    let cofactors = DMat3::from_cols(b.cross(c), c.cross(a), a.cross(b));
    cofactors * a.dot(b.cross(c)).signum()
}

/// What deforming a scene's meshes reads: the file and its nodes, the meshes' rest vertices, the
/// scene's node tree and the nodes' channels.
pub(super) struct Deformer<'a> {
    pub(super) file: &'a Path,
    pub(super) document: &'a gltf::Document,
    /// The document's nodes, by index.
    pub(super) nodes: Vec<gltf::Node<'a>>,
    pub(super) buffers: &'a [Vec<u8>],
    /// Each mesh's [`Rest`], for those with morph targets or joints.
    pub(super) rests: Vec<Option<Arc<Rest>>>,
    /// Each node's parent in the scene walked.
    pub(super) parents: &'a [Option<usize>],
    pub(super) channels: &'a HashMap<usize, NodeChannels>,
    pub(super) fps: f64,
}

impl Deformer<'_> {
    /// Morphs and skins the scene's meshes as its nodes place them: every mesh by its own weights
    /// (once, here); and for each instance (of node `instance_nodes[i]`) that is skinned, has
    /// weights of its own or a weights channel, a mesh of its own (a copy when another instance
    /// places the same mesh, reserved first), posed by a [`Deformation`]. A skinned instance is
    /// placed at the identity (glTF: the skinned mesh node's transform is ignored, the joints
    /// place its vertices in the world). Every mesh is posed at frame 0; returns the deformations
    /// that the animation moves.
    pub(super) fn deform(
        &self,
        meshes: &mut Vec<Mesh>,
        instances: &mut [Instance],
        instance_nodes: &[usize],
        budget: &mut LoadBudget,
    ) -> Result<Vec<Deformation>, SceneError> {
        let mut uses = vec![0usize; meshes.len()];
        for instance in instances.iter() {
            uses[instance.mesh] += 1;
        }
        let mut animated = Vec::new();
        for mesh in self.document.meshes() {
            let Some(rest) = &self.rests[mesh.index()] else {
                continue;
            };
            let weights = static_weights(self.file, None, &mesh, rest.targets.len())?;
            if weights.iter().any(|&w| w != 0.0) {
                let mut deformation =
                    self.deformation(mesh.index(), rest, Weights::Static(weights), None);
                deformation.check_reach(self.file, &format!("meshes[{}].weights", mesh.index()))?;
                deformation.set_frame(0.0, &mut meshes[mesh.index()]);
            }
        }
        for (instance, &n) in instances.iter_mut().zip(instance_nodes) {
            let node = &self.nodes[n];
            let original = instance.mesh;
            let rest = match (&self.rests[original], node.skin()) {
                (Some(rest), _) => rest,
                (None, None) => continue,
                (None, Some(_)) => {
                    let message = format!(
                        "is skinned, but its mesh (meshes[{original}]) has no JOINTS_0 and \
                         WEIGHTS_0"
                    );
                    return Err(error(self.file, node_path(node), message));
                }
            };
            let skeleton = (node.skin())
                .map(|skin| self.skeleton(node, &skin, rest, budget))
                .transpose()?;
            let channel = self.channels.get(&n).and_then(|c| c.weights.as_ref());
            if skeleton.is_none() && channel.is_none() && node.weights().is_none() {
                continue;
            }
            if let Some(channel) = channel {
                let what = "its copy of its weights channel";
                budget.reserve(self.file, node_path(node), what, channel.bytes())?;
            }
            let weights = match channel {
                Some(channel) => Weights::Animated(channel.clone()),
                None => {
                    let mesh = node.mesh().expect("an instance's node has a mesh");
                    Weights::Static(static_weights(
                        self.file,
                        Some(node),
                        &mesh,
                        rest.targets.len(),
                    )?)
                }
            };
            if skeleton.is_some() {
                instance.transform = InstanceTransform::default();
            }
            instance.mesh = if uses[original] == 1 {
                original
            } else {
                self.copy(meshes, original, node, budget)?
            };
            let mut deformation = self.deformation(instance.mesh, rest, weights, skeleton);
            deformation.check_reach(self.file, &node_path(node))?;
            deformation.set_frame(0.0, &mut meshes[instance.mesh]);
            if deformation.frames().is_some() {
                animated.push(deformation);
            }
        }
        Ok(animated)
    }

    fn deformation(
        &self,
        mesh: usize,
        rest: &Arc<Rest>,
        weights: Weights,
        skeleton: Option<Skeleton>,
    ) -> Deformation {
        Deformation {
            mesh,
            rest: Arc::clone(rest),
            fps: self.fps,
            weights,
            skeleton,
            posed: None,
        }
    }

    /// A copy of `meshes[original]` for `node` alone, reserved first (with the `f64` positions
    /// its poses keep): its index.
    fn copy(
        &self,
        meshes: &mut Vec<Mesh>,
        original: usize,
        node: &gltf::Node,
        budget: &mut LoadBudget,
    ) -> Result<usize, SceneError> {
        let source = &meshes[original];
        let (vertices, triangles) = (source.positions.len() as u64, source.triangles.len() as u64);
        let materials = std::mem::size_of_val(&source.surface.materials[..]) as u64;
        let parsed = vertices * size_of::<DVec3>() as u64;
        let bytes = mesh_bytes(vertices, triangles) + parsed + materials;
        let what = format!("its own posed copy of meshes[{original}]");
        budget.reserve(self.file, node_path(node), &what, bytes)?;
        meshes.push(source.clone());
        Ok(meshes.len() - 1)
    }

    /// The skeleton of `node`'s `skin` for its mesh's `rest` vertices, checked: every primitive has
    /// joints, and weighs only joints the skin has; its inverse bind matrices (identities without)
    /// are at least as many as its joints, and finite. What it holds is reserved first.
    fn skeleton(
        &self,
        node: &gltf::Node,
        skin: &gltf::Skin,
        rest: &Rest,
        budget: &mut LoadBudget,
    ) -> Result<Skeleton, SceneError> {
        let at = format!("skins[{}]", skin.index());
        let joints: Vec<usize> = skin.joints().map(|j| j.index()).collect();
        for (primitive, highest) in &rest.influences.primitives {
            let problem = match highest {
                None => "has no JOINTS_0 and WEIGHTS_0".to_string(),
                Some(j) if usize::from(*j) >= joints.len() => {
                    format!(
                        "weighs joint {j}, beyond the {} joints of {at}",
                        joints.len()
                    )
                }
                Some(_) => continue,
            };
            let message = format!("{primitive} {problem}, and {} skins it", node_path(node));
            return Err(error(self.file, format!("{primitive}.attributes"), message));
        }
        let mut index: HashMap<usize, usize> = HashMap::new();
        let mut order = Vec::new();
        for &joint in &joints {
            let up: Vec<usize> = std::iter::successors(Some(joint), |&n| self.parents[n]).collect();
            for &n in up.iter().rev() {
                if let std::collections::hash_map::Entry::Vacant(slot) = index.entry(n) {
                    slot.insert(order.len());
                    order.push(n);
                }
            }
        }
        // Each key's time and value, of the translations and rotations the copies keep.
        let sampled = |c: &NodeChannels| {
            let keys = |n: usize, value: usize| n * (size_of::<f64>() + value);
            let t = (c.translation.as_ref()).map_or(0, |s| keys(s.times.len(), size_of::<DVec3>()));
            let r =
                (c.rotation.as_ref()).map_or(0, |s| keys(s.times.len(), size_of::<Quaternion>()));
            (t + r) as u64
        };
        let channel_bytes: u64 = (order.iter())
            .filter_map(|n| self.channels.get(n))
            .map(sampled)
            .sum();
        let bytes = (order.len() * size_of::<SkeletonNode>()
            + joints.len() * 2 * size_of::<(usize, DMat4)>()) as u64
            + channel_bytes;
        let what = format!(
            "its skeleton of {} nodes and {} joints",
            order.len(),
            joints.len()
        );
        budget.reserve(self.file, node_path(node), &what, bytes)?;
        let inverse_binds = self.inverse_binds(&at, skin, joints.len())?;
        let nodes = (order.iter())
            .map(|&n| {
                let channels = self.channels.get(&n).cloned();
                Ok(SkeletonNode {
                    parent: self.parents[n].map(|p| index[&p]),
                    local: self.local(&self.nodes[n], channels.is_some())?,
                    channels,
                })
            })
            .collect::<Result<_, SceneError>>()?;
        let joints = (joints.iter().zip(inverse_binds))
            .map(|(j, inverse_bind)| (index[j], inverse_bind))
            .collect();
        Ok(Skeleton { nodes, joints })
    }

    /// A skin's first `count` inverse bind matrices (identities if it has none), checked.
    fn inverse_binds(
        &self,
        at: &str,
        skin: &gltf::Skin,
        count: usize,
    ) -> Result<Vec<DMat4>, SceneError> {
        let reader = skin.reader(|b| self.buffers.get(b.index()).map(Vec::as_slice));
        let Some(matrices) = reader.read_inverse_bind_matrices() else {
            return Ok(vec![DMat4::IDENTITY; count]);
        };
        let at = format!("{at}.inverseBindMatrices");
        let matrices: Vec<DMat4> = (matrices.take(count))
            .map(|m| DMat4::from_cols_array_2d(&m.map(|c| c.map(f64::from))))
            .collect();
        if matrices.len() < count {
            let message = format!("has {} matrices for {count} joints", matrices.len());
            return Err(error(self.file, at, message));
        }
        if let Some(bad) = matrices.iter().position(|m| !m.is_finite()) {
            return Err(error(self.file, at, format!("matrix {bad} is not finite")));
        }
        Ok(matrices)
    }

    /// A skeleton node's own transform: its matrix as it is, unless it is animated (glTF: an
    /// animated node has TRS), else its TRS ([`local_pose`]; a `matrix` with a shear as it is).
    fn local(&self, node: &gltf::Node, animated: bool) -> Result<Local, SceneError> {
        match node.transform() {
            gltf::scene::Transform::Matrix { matrix } if !animated => Ok(Local::Matrix(
                DMat4::from_cols_array_2d(&matrix.map(|c| c.map(f64::from))),
            )),
            _ => Ok(match local_pose(self.file, node)? {
                nodes::Pose::Placed(trs) => Local::Trs(trs),
                nodes::Pose::Affine(affine) => Local::Matrix(affine.matrix()),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    /// A vertex's influences: pairs of (joint, weight).
    fn influences(pairs: &[(u16, f32)]) -> Influences {
        let mut influences = Influences {
            per_vertex: 4,
            joints: vec![0; 4],
            weights: vec![0.0; 4],
            primitives: Vec::new(),
        };
        for (slot, &(j, w)) in pairs.iter().enumerate() {
            influences.joints[slot] = j;
            influences.weights[slot] = w;
        }
        influences
    }

    fn skinned(
        pairs: &[(u16, f32)],
        joints: Vec<DMat4>,
        position: Vec3,
        normal: Vec3,
    ) -> (DVec3, Vec3) {
        let rest = Rest {
            positions: vec![position],
            normals: vec![normal],
            targets: Vec::new(),
            influences: influences(pairs),
        };
        let mut mesh = Mesh {
            name: "m".into(),
            positions: vec![position],
            parsed_positions: Vec::new(),
            triangles: vec![[0, 0, 0]],
            color: Vec3::ONE,
            triangle_colors: Vec::new(),
            surface: Default::default(),
        };
        mesh.surface.corner_normals = vec![[normal; 3]];
        let deformation = Deformation {
            mesh: 0,
            rest: Arc::new(rest),
            fps: 24.0,
            weights: Weights::Static(Vec::new()),
            skeleton: None,
            posed: None,
        };
        deformation.apply(
            &Pose {
                weights: Vec::new(),
                joints,
            },
            &mut mesh,
        );
        let parsed = mesh.parsed_triangle_vertices(0)[0];
        (parsed, mesh.surface.corner_normals[0][0])
    }

    #[test]
    fn one_joint_at_the_identity_leaves_the_mesh_as_it_is() {
        let p = Vec3::new(0.1, -2.5, 3.0);
        let n = Vec3::new(0.0, 0.6, 0.8);
        assert_eq!(
            skinned(&[(0, 1.0)], vec![DMat4::IDENTITY], p, n),
            (p.as_dvec3(), n)
        );
    }

    #[test]
    fn one_joint_moves_points_by_its_matrix_and_normals_by_its_inverse_transpose() {
        let q = DQuat::from_axis_angle(DVec3::Z, 0.7);
        let joint = DMat4::from_scale_rotation_translation(DVec3::new(2.0, 1.0, 1.0), q, DVec3::X);
        let (p, n) = (
            Vec3::new(1.0, 1.0, 0.5),
            Vec3::new(1.0, 1.0, 0.0).normalize(),
        );
        let (moved, normal) = skinned(&[(1, 1.0)], vec![DMat4::ZERO, joint], p, n);
        assert_eq!(moved, joint.transform_point3(p.as_dvec3()));
        // The normal stays perpendicular to the moved surface: to a tangent carried by the joint.
        let tangent = joint.transform_vector3(DVec3::new(1.0, -1.0, 0.0));
        assert!(normal.as_dvec3().dot(tangent).abs() < 1e-7, "{normal}");
        assert!((normal.length() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn two_joints_blend_their_matrices_by_weights_summing_to_one() {
        let up = DMat4::from_translation(DVec3::Y * 2.0);
        let turned = DMat4::from_quat(DQuat::from_axis_angle(
            DVec3::Z,
            std::f64::consts::FRAC_PI_2,
        ));
        let p = Vec3::X;
        let pairs = [(0, 0.25), (1, 0.75)];
        let (blended, _) = skinned(&pairs, vec![up, turned], p, Vec3::Z);
        // 0.25·(1, 2, 0) + 0.75·(0, 1, 0): the blend of the two joints' images of p, which is not
        // on the circle the rotation keeps (a blend of rotations is not a rotation).
        let expected = DVec3::new(0.25, 1.25, 0.0);
        assert!(blended.distance(expected) < 1e-15, "{blended}");
        // The weights' sum is what keeps a shared translation: both joints moving by the same
        // translation move the vertex by it.
        let (both, _) = skinned(&pairs, vec![up, up], p, Vec3::Z);
        assert_eq!(both, DVec3::new(1.0, 2.0, 0.0));
    }

    #[test]
    fn joints_compose_down_the_tree_with_their_inverse_binds_within_their_bounds() {
        let trs = |t: DVec3, angle: f64| {
            Local::Trs(Placement {
                translation: t,
                rotation: Quaternion::from_axis_angle(DVec3::X, angle),
                scale: DVec3::ONE,
            })
        };
        let node = |parent, local| SkeletonNode {
            parent,
            local,
            channels: None,
        };
        let root = DMat4::from_scale(DVec3::splat(2.0));
        let skeleton = Skeleton {
            nodes: vec![
                node(None, Local::Matrix(root)),
                node(Some(0), trs(DVec3::Y, 0.5)),
            ],
            joints: vec![(1, DMat4::from_translation(-DVec3::Y))],
        };
        let child =
            DMat4::from_rotation_translation(DQuat::from_axis_angle(DVec3::X, 0.5), DVec3::Y);
        let [joint] = skeleton.joint_matrices(0.0)[..] else {
            panic!()
        };
        let expected = root * child * DMat4::from_translation(-DVec3::Y);
        assert!(joint.abs_diff_eq(expected, 1e-15), "{joint} vs {expected}");
        // The bounds on every pose hold this one: |J·p| ≤ ‖A‖·|p| + |t|.
        let [(a, t)] = skeleton.joint_bounds()[..] else {
            panic!()
        };
        for p in [DVec3::X, DVec3::Y, DVec3::Z, DVec3::new(-3.0, 0.5, 2.0)] {
            assert!(
                joint.transform_point3(p).length() <= a * p.length() + t,
                "{p}"
            );
        }
    }
}
