//! glTF 2.0 scenes (`.gltf`, `.glb`) through the `gltf` crate: meshes, the node hierarchy composed
//! as quaternion products and sandwiches, perspective cameras, base colours and their textures,
//! punctual lights and node animation. Every index and byte range the crate would trust is checked
//! first, so that a damaged file is an error naming its glTF path, never a panic.

use super::budget::{bytes_of, mesh_bytes};
use super::material::{Texture, Wrap};
use super::{
    framing_camera, world_bounds, Animation, InputFile, Instance, Key, LoadBudget, Material, Mesh,
    Scene, SceneError, Track, MAX_COORDINATE,
};
use super::{Light, Lighting};
use crate::camera::Camera;
use crate::quat::Quaternion;
use crate::transform::InstanceTransform;
use glam::{DMat3, DQuat, DVec3, Vec2, Vec3};
use gltf::json;
use std::collections::HashMap;
use std::ops::Range;
use std::path::Path;
use std::sync::Arc;

/// The image width when neither the scene nor the flags give a size (the height follows the
/// camera's aspect ratio).
const DEFAULT_WIDTH: u32 = 640;

/// How a glTF file is read: which camera, and how many frames a second of its animation holds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GltfOptions {
    /// Which camera to look through (`--camera`).
    pub camera: CameraChoice,
    /// `--fps`: frame `F` is the animation at `F / fps` seconds ([`DEFAULT_FPS`] if not given).
    pub fps: Option<f64>,
}

/// Frames per second of a glTF animation when neither the flags nor the TOML give them.
pub const DEFAULT_FPS: f64 = 24.0;

impl GltfOptions {
    /// Frames per second of the animation.
    pub fn fps(&self) -> f64 {
        self.fps.unwrap_or(DEFAULT_FPS)
    }

    /// These options with those of `flags` given on the command line in their place.
    pub fn overridden_by(&self, flags: &GltfOptions) -> GltfOptions {
        GltfOptions {
            camera: match &flags.camera {
                CameraChoice::First => self.camera.clone(),
                named => named.clone(),
            },
            fps: flags.fps.or(self.fps),
        }
    }
}

/// Which camera to look through (`--camera`).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum CameraChoice {
    /// The first camera node met in a depth-first walk of the default scene.
    #[default]
    First,
    /// A camera or node name, or an index into `cameras[]`.
    Named(String),
}

/// A node's placement: `T + q (S ⊙ p) q*` (the instance convention).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Placement {
    translation: DVec3,
    rotation: Quaternion,
    scale: DVec3,
}

impl Placement {
    const IDENTITY: Placement = Placement {
        translation: DVec3::ZERO,
        rotation: Quaternion::IDENTITY,
        scale: DVec3::ONE,
    };

    /// `self ∘ child` as one placement, by quaternion products and sandwiches: with a uniform
    /// scale `s`, `T + q(s·T_c)q*`, `q·q_c`, `s·S_c`; with a non-uniform one only for an unrotated
    /// child (`S ⊙ S_c`). Otherwise the product has a shear, which no placement carries: `None`.
    fn then(&self, child: &Placement) -> Option<Placement> {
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

/// A glTF error naming the file and the glTF path.
fn error(file: &Path, path: impl Into<String>, message: impl Into<String>) -> SceneError {
    SceneError::new(file, path, message)
}

/// Loads `path` as a whole scene: its meshes placed by its default scene's nodes, looked at through
/// the chosen camera (or framed when it has none), at `size` (or 640 wide and as high as the
/// camera's aspect ratio asks). What it allocates that grows with the file (buffers, textures,
/// meshes, key frames) is reserved from `budget` before it is allocated, and refused there naming
/// the field that asks for it.
pub fn load(
    path: &Path,
    options: &GltfOptions,
    budget: &mut LoadBudget,
) -> Result<Scene, SceneError> {
    let (choice, size) = (&options.camera, None::<(u32, u32)>);
    let (root, blob) = {
        let bytes = std::fs::read(path)
            .map_err(|e| error(path, "file", format!("cannot read the glTF file: {e}")))?;
        parse(path, &bytes)?
    };
    check_indices(path, &root)?;
    let mut root = gltf::Document::from_json(root)
        .map_err(|e| error(path, "file", format!("not a valid glTF 2.0 document: {e}")))?
        .into_json();
    let base = path.parent().unwrap_or(Path::new("."));
    let mut inputs = vec![InputFile::new(path, "the scene (glTF)")];
    let buffers = buffers(path, &mut root, base, blob, &mut inputs, budget)?;
    // Validated above: only the buffer views' offsets have moved, to where their bytes now are.
    let document = gltf::Document::from_json_without_validation(root);
    let root = document.as_json();
    check_accessors(path, root)?;
    let mut warnings = Vec::new();
    let textures = base_color_textures(path, root, &buffers.bytes, base, &mut inputs, budget)?;
    let materials: Vec<Material> = (document.materials())
        .zip(&textures)
        .map(|(m, texture)| material(&m, texture))
        .collect();
    let meshes = (document.meshes())
        .map(|m| {
            mesh(
                path,
                &m,
                &buffers.bytes,
                &materials,
                &textures,
                &mut warnings,
                budget,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let (channels, channel_bytes) =
        channels(path, &document, &buffers.bytes, &mut warnings, budget)?;
    let mut walk = Walk {
        file: path,
        budget,
        visited: vec![false; root.nodes.len()],
        parents: vec![None; root.nodes.len()],
        instances: Vec::new(),
        instance_nodes: Vec::new(),
        cameras: Vec::new(),
        lights: Vec::new(),
        warnings: Vec::new(),
        path: Vec::new(),
    };
    let scene = document
        .default_scene()
        .or_else(|| document.scenes().next());
    for node in scene.iter().flat_map(|s| s.nodes()) {
        walk.visit(&node, &Placement::IDENTITY)?;
    }
    let Walk {
        parents,
        instances,
        instance_nodes,
        cameras,
        lights,
        warnings: walk_warnings,
        ..
    } = walk;
    warnings.extend(walk_warnings);
    let animator = Animator {
        file: path,
        nodes: document.nodes().collect(),
        parents,
        channels: &channels,
        fps: options.fps(),
    };
    let mut animation = Animation::default();
    for (i, &node) in instance_nodes.iter().enumerate() {
        if let Some(track) = animator.track(node, budget)? {
            animation.instances.push((i, track));
        }
    }
    for warning in unknown_extensions(root) {
        warnings.push(format!("{}: {warning}", path.display()));
    }
    let bounds = world_bounds(&meshes, &instances);
    let chosen = choose_camera(path, &document, &cameras, choice)?;
    let (camera, framed_bounds) = match chosen {
        Some((placement, yfov, aspect, node)) => {
            animation.camera = animator.track(node, budget)?;
            let (width, height) = size.unwrap_or_else(|| {
                let aspect = aspect.filter(|a| *a > 0.0).unwrap_or(4.0 / 3.0);
                (
                    DEFAULT_WIDTH,
                    ((f64::from(DEFAULT_WIDTH) / aspect).round() as u32).max(1),
                )
            });
            let camera = Camera::new(
                placement.translation,
                placement.rotation,
                yfov,
                std::f64::consts::FRAC_PI_2,
                width,
                height,
            );
            (camera, None)
        }
        None => {
            let (width, height) = size.unwrap_or((DEFAULT_WIDTH, 480));
            (framing_camera(bounds, width, height), Some(bounds))
        }
    };
    let mut scene = Scene {
        camera,
        framed_bounds,
        meshes,
        instances,
        animation,
        lighting: Lighting {
            lights,
            ..Lighting::default()
        },
        warnings,
        inputs,
    };
    if !scene.animation.is_empty() {
        scene.set_frame(0.0);
    }
    budget.release(buffers.read + channel_bytes);
    Ok(scene)
}

/// A node's animated translation or rotation: key times in seconds and values, LINEAR (lerp,
/// slerp) or STEP.
struct Sampler<T> {
    times: Vec<f64>,
    values: Vec<T>,
    step: bool,
}

impl<T: Copy> Sampler<T> {
    /// The value at `time` seconds: the first or last key's before and after the keys, a key's own
    /// at its time.
    fn at(&self, time: f64, lerp: impl Fn(T, T, f64) -> T) -> T {
        let after = self.times.partition_point(|&t| t <= time);
        match after {
            0 => self.values[0],
            n if n == self.times.len() => self.values[n - 1],
            n if self.step || self.times[n - 1] == time => self.values[n - 1],
            n => {
                let (t0, t1) = (self.times[n - 1], self.times[n]);
                lerp(self.values[n - 1], self.values[n], (time - t0) / (t1 - t0))
            }
        }
    }
}

/// The animated parts of one node.
#[derive(Default)]
struct NodeChannels {
    translation: Option<Sampler<DVec3>>,
    rotation: Option<Sampler<Quaternion>>,
}

/// Every node's translation and rotation channels, by node index (scale and weights channels and
/// CUBICSPLINE interpolation are warned about and left out), and the bytes reserved for them
/// (each channel's key times and values, before they are read).
fn channels(
    file: &Path,
    document: &gltf::Document,
    buffers: &[Vec<u8>],
    warnings: &mut Vec<String>,
    budget: &mut LoadBudget,
) -> Result<(HashMap<usize, NodeChannels>, u64), SceneError> {
    use gltf::animation::util::ReadOutputs;
    use gltf::animation::Interpolation;
    let mut nodes: HashMap<usize, NodeChannels> = HashMap::new();
    let mut reserved = 0;
    for animation in document.animations() {
        for channel in animation.channels() {
            let at = format!(
                "animations[{}].channels[{}]",
                animation.index(),
                channel.index()
            );
            let interpolation = channel.sampler().interpolation();
            if interpolation == Interpolation::CubicSpline {
                warnings.push(format!(
                    "{}: {at}: CUBICSPLINE interpolation is not read; the channel is left out",
                    file.display()
                ));
                continue;
            }
            reserved += reserve_channel(file, &at, &channel, budget)?;
            let reader = channel.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
            let no_data = |what: &str| error(file, format!("{at}.sampler.{what}"), "has no data");
            let times: Vec<f64> = (reader.read_inputs().ok_or_else(|| no_data("input"))?)
                .map(f64::from)
                .collect();
            let increasing = times.windows(2).all(|w| w[0] < w[1]);
            if times.is_empty() || !times.iter().all(|t| t.is_finite()) || !increasing {
                return Err(error(
                    file,
                    format!("{at}.sampler.input"),
                    "key times must be finite and strictly increasing, and there must be one",
                ));
            }
            let step = interpolation == Interpolation::Step;
            let counted = |n: usize| {
                (n == times.len()).then_some(()).ok_or_else(|| {
                    let message = format!("has {n} values for {} key times", times.len());
                    error(file, format!("{at}.sampler.output"), message)
                })
            };
            let bad_value = |what: &str| error(file, format!("{at}.sampler.output"), what);
            let node = nodes.entry(channel.target().node().index()).or_default();
            match reader.read_outputs().ok_or_else(|| no_data("output"))? {
                ReadOutputs::Translations(values) => {
                    let values: Vec<DVec3> =
                        values.map(|v| DVec3::from(v.map(f64::from))).collect();
                    counted(values.len())?;
                    if !values.iter().all(|v| v.is_finite()) {
                        return Err(bad_value("holds a translation that is not finite"));
                    }
                    node.translation = Some(Sampler { times, values, step });
                }
                ReadOutputs::Rotations(values) => {
                    let values = values.into_f32();
                    let mut rotations = Vec::with_capacity(values.len());
                    for q in values {
                        let q = Quaternion::from_xyzw(q.map(f64::from)).normalized();
                        rotations.push(
                            q.ok_or_else(|| bad_value("holds a zero or non-finite rotation"))?,
                        );
                    }
                    counted(rotations.len())?;
                    node.rotation = Some(Sampler {
                        times,
                        values: rotations,
                        step,
                    });
                }
                _ => warnings.push(format!(
                    "{}: {at}: only translation and rotation are animated; this channel is left out",
                    file.display()
                )),
            }
        }
    }
    Ok((nodes, reserved))
}

/// Reserves what reading `channel` (at `at`) takes, from its accessors' counts: its key times
/// and, for a translation or a rotation, its values. Returns the bytes reserved.
fn reserve_channel(
    file: &Path,
    at: &str,
    channel: &gltf::animation::Channel,
    budget: &mut LoadBudget,
) -> Result<u64, SceneError> {
    use gltf::animation::Property;
    use std::mem::size_of;
    let value = match channel.target().property() {
        Property::Translation => size_of::<DVec3>(),
        Property::Rotation => size_of::<Quaternion>(),
        _ => 0,
    };
    let sampler = channel.sampler();
    let (keys, values) = (sampler.input().count(), sampler.output().count());
    let bytes = (keys.saturating_mul(size_of::<f64>()) as u64)
        .saturating_add(values.saturating_mul(value) as u64);
    let what = format!("reading its {keys} key times and {values} values");
    budget.reserve(file, at, &what, bytes)?;
    Ok(bytes)
}

/// The most keys one track may have (a STEP channel is sampled at every frame).
const MAX_KEYS: usize = 1_000_000;

/// Turns the animated nodes above a mesh or camera into its track.
struct Animator<'a> {
    file: &'a Path,
    /// The document's nodes, by index.
    nodes: Vec<gltf::Node<'a>>,
    /// Each node's parent in the scene walked.
    parents: Vec<Option<usize>>,
    channels: &'a HashMap<usize, NodeChannels>,
    fps: f64,
}

impl Animator<'_> {
    /// The track of the object at `node`: a key at every key time of the animated nodes from the
    /// scene's root down to it, and at every frame where one of them steps, each the world pose
    /// composed there; `None` if none of them moves. At those times the pose is exactly the
    /// file's; between them the track interpolates the composed poses, which is the file's too
    /// when one node moves and nothing below it is offset.
    fn track(&self, node: usize, budget: &mut LoadBudget) -> Result<Option<Track>, SceneError> {
        let path = self.path_to(node);
        let path = &path[..];
        let animated: Vec<&NodeChannels> =
            path.iter().filter_map(|n| self.channels.get(n)).collect();
        if animated.is_empty() {
            return Ok(None);
        }
        let samplers: Vec<(&[f64], bool)> = (animated.iter())
            .flat_map(|c| {
                let t = c.translation.as_ref().map(|s| (&s.times[..], s.step));
                let r = c.rotation.as_ref().map(|s| (&s.times[..], s.step));
                t.into_iter().chain(r)
            })
            .collect();
        let frames = self.step_frames(&samplers)?;
        let count = samplers.iter().map(|(times, _)| times.len()).sum::<usize>()
            + frames.clone().map_or(0, Iterator::count);
        // The key times gathered, then a key for each distinct one.
        let bytes = (count * (std::mem::size_of::<f64>() + std::mem::size_of::<Key>())) as u64;
        let what = format!("its animation track of up to {count} keys");
        budget.reserve(self.file, node_path(&self.nodes[node]), &what, bytes)?;
        let mut times = Vec::with_capacity(count);
        for (key_times, _) in &samplers {
            times.extend_from_slice(key_times);
        }
        times.extend(frames.into_iter().flatten().map(|f| f as f64 / self.fps));
        times.sort_by(f64::total_cmp);
        times.dedup();
        if times.len() > MAX_KEYS {
            return Err(error(
                self.file,
                "animations",
                format!("more than {MAX_KEYS} keys for one object"),
            ));
        }
        let mut keys = Vec::with_capacity(times.len());
        for &time in &times {
            let placement = self.placement_at(path, time)?;
            keys.push(Key {
                frame: time * self.fps,
                position: placement.translation,
                rotation: placement.rotation,
            });
        }
        budget.release(bytes - bytes_of(&keys, keys.len() as u64));
        Ok(Track::new(keys))
    }

    /// The nodes from the scene's root down to `node`.
    fn path_to(&self, node: usize) -> Vec<usize> {
        let mut path: Vec<usize> =
            std::iter::successors(Some(node), |&n| self.parents[n]).collect();
        path.reverse();
        path
    }

    /// The whole frames from the first key time of `samplers` (key times, each strictly
    /// increasing, and whether it steps) to the last, at which a STEP sampler among them is
    /// keyed; `None` if none steps.
    fn step_frames(
        &self,
        samplers: &[(&[f64], bool)],
    ) -> Result<Option<std::ops::RangeInclusive<i64>>, SceneError> {
        if !samplers.iter().any(|&(_, step)| step) {
            return Ok(None);
        }
        let (first, last) = (samplers.iter())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (times, _)| {
                (a.min(times[0]), b.max(times[times.len() - 1]))
            });
        let frames = ((first * self.fps).ceil() as i64)..=((last * self.fps).floor() as i64);
        if frames.clone().count() > MAX_KEYS {
            return Err(error(
                self.file,
                "animations",
                format!("a STEP animation over more than {MAX_KEYS} frames"),
            ));
        }
        Ok(Some(frames))
    }

    /// The world placement of the end of `path` at `time` seconds.
    fn placement_at(&self, path: &[usize], time: f64) -> Result<Placement, SceneError> {
        let mut placement = Placement::IDENTITY;
        for &n in path {
            let node = &self.nodes[n];
            let mut local = local_placement(self.file, node)?;
            if let Some(channels) = self.channels.get(&n) {
                if let Some(t) = &channels.translation {
                    local.translation = t.at(time, |a, b, u| a.lerp(b, u));
                }
                if let Some(r) = &channels.rotation {
                    local.rotation = r.at(time, |a, b, u| a.slerp(b, u));
                }
            }
            placement = placement.then(&local).ok_or_else(|| {
                let message = "an ancestor's non-uniform scale and this node's animated rotation \
                               make a shear";
                error(self.file, node_path(node), message)
            })?;
        }
        Ok(placement)
    }
}

/// The JSON document and the GLB binary chunk, if any.
fn parse(path: &Path, bytes: &[u8]) -> Result<(json::Root, Option<Vec<u8>>), SceneError> {
    let (text, blob) = if bytes.starts_with(b"glTF") {
        let glb = gltf::Glb::from_slice(bytes)
            .map_err(|e| error(path, "file", format!("not a valid GLB file: {e}")))?;
        (glb.json.into_owned(), glb.bin.map(|b| b.into_owned()))
    } else {
        (bytes.to_vec(), None)
    };
    let root: json::Root = serde_json::from_slice(super::without_bom(&text)).map_err(|e| {
        error(
            path,
            format!("line {}, column {}", e.line(), e.column()),
            format!("not glTF JSON: {e}"),
        )
    })?;
    Ok((root, blob))
}

/// Checks every index the crate would follow without checking (it panics on some): the
/// attributes' and indices' accessors, the accessors' buffer views, the views' buffers, the
/// nodes' meshes, cameras and children, and the scenes' nodes.
fn check_indices(path: &Path, root: &json::Root) -> Result<(), SceneError> {
    let in_range = |what: &str, index: usize, len: usize, at: String| {
        if index < len {
            Ok(())
        } else {
            Err(error(
                path,
                at,
                format!("{what} {index} does not exist (the file has {len})"),
            ))
        }
    };
    let accessors = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            let at = format!("meshes[{m}].primitives[{p}]");
            for (semantic, index) in &primitive.attributes {
                let name = match semantic {
                    json::validation::Checked::Valid(s) => format!("{s:?}"),
                    json::validation::Checked::Invalid => "an unknown attribute".into(),
                };
                in_range(
                    "accessor",
                    index.value(),
                    accessors,
                    format!("{at}.attributes.{name}"),
                )?;
            }
            if let Some(indices) = &primitive.indices {
                in_range(
                    "accessor",
                    indices.value(),
                    accessors,
                    format!("{at}.indices"),
                )?;
            }
            if let Some(material) = &primitive.material {
                in_range(
                    "material",
                    material.value(),
                    root.materials.len(),
                    format!("{at}.material"),
                )?;
            }
        }
    }
    for (m, material) in root.materials.iter().enumerate() {
        if let Some(info) = &material.pbr_metallic_roughness.base_color_texture {
            let at = format!("materials[{m}].pbrMetallicRoughness.baseColorTexture.index");
            in_range("texture", info.index.value(), root.textures.len(), at)?;
        }
    }
    for (t, texture) in root.textures.iter().enumerate() {
        let at = |key: &str| format!("textures[{t}].{key}");
        in_range(
            "image",
            texture.source.value(),
            root.images.len(),
            at("source"),
        )?;
        if let Some(sampler) = &texture.sampler {
            in_range(
                "sampler",
                sampler.value(),
                root.samplers.len(),
                at("sampler"),
            )?;
        }
    }
    for (i, image) in root.images.iter().enumerate() {
        if let Some(view) = &image.buffer_view {
            in_range(
                "buffer view",
                view.value(),
                root.buffer_views.len(),
                format!("images[{i}].bufferView"),
            )?;
        }
    }
    for (a, accessor) in root.accessors.iter().enumerate() {
        if let Some(view) = &accessor.buffer_view {
            in_range(
                "buffer view",
                view.value(),
                root.buffer_views.len(),
                format!("accessors[{a}].bufferView"),
            )?;
        }
    }
    for (v, view) in root.buffer_views.iter().enumerate() {
        in_range(
            "buffer",
            view.buffer.value(),
            root.buffers.len(),
            format!("bufferViews[{v}].buffer"),
        )?;
    }
    for (n, node) in root.nodes.iter().enumerate() {
        let at = |key: &str| format!("nodes[{n}].{key}");
        if let Some(mesh) = &node.mesh {
            in_range("mesh", mesh.value(), root.meshes.len(), at("mesh"))?;
        }
        if let Some(camera) = &node.camera {
            in_range("camera", camera.value(), root.cameras.len(), at("camera"))?;
        }
        for child in node.children.iter().flatten() {
            in_range("node", child.value(), root.nodes.len(), at("children"))?;
        }
    }
    for (s, scene) in root.scenes.iter().enumerate() {
        for node in &scene.nodes {
            in_range(
                "node",
                node.value(),
                root.nodes.len(),
                format!("scenes[{s}].nodes"),
            )?;
        }
    }
    if let Some(scene) = &root.scene {
        in_range("scene", scene.value(), root.scenes.len(), "scene".into())?;
    }
    for (a, animation) in root.animations.iter().enumerate() {
        for (c, channel) in animation.channels.iter().enumerate() {
            let at = format!("animations[{a}].channels[{c}]");
            let samplers = animation.samplers.len();
            in_range(
                "sampler",
                channel.sampler.value(),
                samplers,
                format!("{at}.sampler"),
            )?;
            in_range(
                "node",
                channel.target.node.value(),
                root.nodes.len(),
                format!("{at}.target.node"),
            )?;
        }
        for (k, sampler) in animation.samplers.iter().enumerate() {
            let at = format!("animations[{a}].samplers[{k}]");
            in_range(
                "accessor",
                sampler.input.value(),
                accessors,
                format!("{at}.input"),
            )?;
            in_range(
                "accessor",
                sampler.output.value(),
                accessors,
                format!("{at}.output"),
            )?;
        }
    }
    for (k, required) in root.extensions_required.iter().enumerate() {
        if !SUPPORTED_EXTENSIONS.contains(&required.as_str()) {
            return Err(error(
                path,
                format!("extensionsRequired[{k}]"),
                format!("the file requires the extension {required}, which quatrace does not read"),
            ));
        }
    }
    Ok(())
}

/// Extensions read.
const SUPPORTED_EXTENSIONS: [&str; 1] = ["KHR_lights_punctual"];

/// A warning for each optional extension the file uses that quatrace does not read.
fn unknown_extensions(root: &json::Root) -> Vec<String> {
    (root.extensions_used.iter())
        .filter(|e| !SUPPORTED_EXTENSIONS.contains(&e.as_str()))
        .map(|e| format!("extensionsUsed: the optional extension {e} is not read; the scene renders without it"))
        .collect()
}

/// The buffers' bytes, and how many of them were read from files (reserved until they are
/// dropped, at the end of loading).
struct Buffers {
    bytes: Vec<Vec<u8>>,
    read: u64,
}

/// The buffers' bytes: the GLB chunk and embedded `data:` URIs whole (they are in memory already),
/// and of a file beside the scene only the bytes that the buffer views an accessor or an image
/// names cover, each run of overlapping views read once (reserved first, naming `buffers[i]`)
/// and the runs packed one after another, those views' offsets in `root` moved to match. Every
/// view is first checked to lie inside its buffer.
fn buffers(
    path: &Path,
    root: &mut json::Root,
    base: &Path,
    mut blob: Option<Vec<u8>>,
    inputs: &mut Vec<InputFile>,
    budget: &mut LoadBudget,
) -> Result<Buffers, SceneError> {
    let is_named = named_views(root);
    let mut views_of = vec![Vec::new(); root.buffers.len()];
    for (v, view) in root.buffer_views.iter().enumerate() {
        views_of[view.buffer.value()].push(v);
    }
    let mut out = Buffers {
        bytes: Vec::new(),
        read: 0,
    };
    for (b, views) in views_of.iter().enumerate() {
        let at = format!("buffers[{b}]");
        let source = match root.buffers[b].uri.as_deref() {
            None => Source::Bytes(blob.take().ok_or_else(|| {
                error(path, &at, "has no uri and the file has no GLB binary chunk")
            })?),
            Some(uri) => {
                let role = format!("buffer {b} of the glTF");
                uri_source(path, &format!("{at}.uri"), uri, base, inputs, role)?
            }
        };
        let held = match &source {
            Source::Bytes(bytes) => bytes.len() as u64,
            Source::File(file) => super::file_len(file),
        };
        let length = root.buffers[b].byte_length.0;
        if held < length {
            return Err(error(
                path,
                format!("{at}.byteLength"),
                format!("is {length}, but the buffer holds only {held} bytes"),
            ));
        }
        check_views(path, root, views, held)?;
        let bytes = match source {
            Source::Bytes(bytes) => bytes,
            Source::File(file) => {
                let named: Vec<usize> = views.iter().copied().filter(|&v| is_named[v]).collect();
                let runs = view_runs(root, &named);
                let total: u64 = runs.iter().map(|r| r.end - r.start).sum();
                let what = format!("reading the {total} bytes of it that its buffer views cover");
                budget.reserve(path, &at, &what, total)?;
                out.read += total;
                let bytes = read_runs(path, &format!("{at}.uri"), &file, &runs, total)?;
                move_views(root, &named, &runs);
                bytes
            }
        };
        out.bytes.push(bytes);
    }
    Ok(out)
}

/// Whether each buffer view is named by an accessor or an image (the others are never read).
fn named_views(root: &json::Root) -> Vec<bool> {
    let mut named = vec![false; root.buffer_views.len()];
    let accessors = root.accessors.iter().filter_map(|a| a.buffer_view);
    let images = root.images.iter().filter_map(|i| i.buffer_view);
    for view in accessors.chain(images) {
        named[view.value()] = true;
    }
    named
}

/// Checks that `views` (those of one buffer) lie inside its `held` bytes.
fn check_views(
    path: &Path,
    root: &json::Root,
    views: &[usize],
    held: u64,
) -> Result<(), SceneError> {
    for &v in views {
        let end = view_range(&root.buffer_views[v]).end;
        if end > held {
            return Err(error(
                path,
                format!("bufferViews[{v}]"),
                format!("runs to byte {end}, past the end of its buffer ({held} bytes)"),
            ));
        }
    }
    Ok(())
}

/// The bytes of its buffer that `view` covers.
fn view_range(view: &json::buffer::View) -> Range<u64> {
    let start = view.byte_offset.map_or(0, |o| o.0);
    start..start.saturating_add(view.byte_length.0)
}

/// The byte ranges of their buffer that `views` (of one buffer) cover, overlapping or touching
/// ones merged, in order.
fn view_runs(root: &json::Root, views: &[usize]) -> Vec<Range<u64>> {
    let mut ranges: Vec<Range<u64>> = (views.iter())
        .map(|&v| view_range(&root.buffer_views[v]))
        .collect();
    ranges.sort_by_key(|r| r.start);
    let mut runs: Vec<Range<u64>> = Vec::new();
    for range in ranges {
        match runs.last_mut() {
            Some(last) if range.start <= last.end => last.end = last.end.max(range.end),
            _ => runs.push(range),
        }
    }
    runs
}

/// The `runs` of `file` (`total` bytes), one after another.
fn read_runs(
    path: &Path,
    at: &str,
    file: &Path,
    runs: &[Range<u64>],
    total: u64,
) -> Result<Vec<u8>, SceneError> {
    use std::io::{Read, Seek, SeekFrom};
    let failed = |e: std::io::Error| {
        error(
            path,
            at,
            format!("cannot read the buffer file {}: {e}", file.display()),
        )
    };
    let mut bytes = vec![0; total as usize];
    let mut reader = std::fs::File::open(file).map_err(failed)?;
    let mut packed = 0;
    for run in runs {
        let length = (run.end - run.start) as usize;
        reader.seek(SeekFrom::Start(run.start)).map_err(failed)?;
        (reader.read_exact(&mut bytes[packed..packed + length])).map_err(failed)?;
        packed += length;
    }
    Ok(bytes)
}

/// Moves the offset of each of `views` (of one buffer) to where its bytes are once `runs` (those
/// the views cover) are packed one after another.
fn move_views(root: &mut json::Root, views: &[usize], runs: &[Range<u64>]) {
    let packed_starts: Vec<u64> = (runs.iter())
        .scan(0, |packed, run| {
            let start = *packed;
            *packed += run.end - run.start;
            Some(start)
        })
        .collect();
    for &v in views {
        let view = &mut root.buffer_views[v];
        let start = view_range(view).start;
        // The last run starting at or before the view's start holds it (runs are disjoint).
        let k = runs.partition_point(|run| run.start <= start) - 1;
        view.byte_offset = Some(json::validation::USize64(
            packed_starts[k] + (start - runs[k].start),
        ));
    }
}

/// Where a buffer's or an image's bytes are: in memory (the GLB chunk, an embedded `data:` URI),
/// or in a file beside the scene.
enum Source {
    Bytes(Vec<u8>),
    File(std::path::PathBuf),
}

/// What a buffer's or an image's `uri` names: an embedded base64 `data:` URI (decoded), or a
/// file relative to the scene (percent-decoded, checked to be a regular file), which becomes one
/// of the run's inputs as `role`.
fn uri_source(
    path: &Path,
    at: &str,
    uri: &str,
    base: &Path,
    inputs: &mut Vec<InputFile>,
    role: String,
) -> Result<Source, SceneError> {
    if uri.starts_with("data:") {
        let data = (uri.split_once(";base64,").map(|(_, d)| d))
            .ok_or_else(|| error(path, at, "a data URI that is not base64"))?;
        let bytes =
            base64::decode(data).map_err(|e| error(path, at, format!("bad base64: {e}")))?;
        return Ok(Source::Bytes(bytes));
    }
    let decoded =
        urlencoding::decode(uri).map_err(|e| error(path, at, format!("not a valid URI: {e}")))?;
    let file = base.join(decoded.as_ref());
    if let Some(problem) = super::unreadable_input(&file) {
        return Err(error(
            path,
            at,
            format!("the {role}, {}, {problem}", file.display()),
        ));
    }
    inputs.push(InputFile::new(&file, role));
    Ok(Source::File(file))
}

/// A material's base colour texture, wrapped by its texture's sampler, and the `TEXCOORD_n` set
/// it is read at.
#[derive(Clone)]
struct BaseColorTexture {
    texture: Arc<Texture>,
    uv_set: u32,
}

/// Each material's base colour texture, if it has one. Each image is decoded once (PNG or JPEG,
/// sRGB to linear) and shared by the textures that show it; the samplers' filters are not read
/// (lookups are bilinear).
fn base_color_textures(
    path: &Path,
    root: &json::Root,
    buffers: &[Vec<u8>],
    base: &Path,
    inputs: &mut Vec<InputFile>,
    budget: &mut LoadBudget,
) -> Result<Vec<Option<BaseColorTexture>>, SceneError> {
    let mut images: HashMap<usize, Texture> = HashMap::new();
    let mut out = Vec::new();
    for material in &root.materials {
        let Some(info) = &material.pbr_metallic_roughness.base_color_texture else {
            out.push(None);
            continue;
        };
        let texture = &root.textures[info.index.value()];
        let image = texture.source.value();
        if let std::collections::hash_map::Entry::Vacant(entry) = images.entry(image) {
            entry.insert(decode_image(
                path, root, image, buffers, base, inputs, budget,
            )?);
        }
        let [u, v] = match &texture.sampler {
            Some(sampler) => sampler_wrap(path, root, sampler.value())?,
            None => [Wrap::Repeat; 2],
        };
        out.push(Some(BaseColorTexture {
            texture: Arc::new(images[&image].clone().with_wrap(u, v)),
            uv_set: info.tex_coord,
        }));
    }
    Ok(out)
}

/// `images[i]` decoded, from its buffer view or its `uri`, within what `budget` leaves (an image
/// file's bytes are reserved while it is decoded, and the texels kept).
fn decode_image(
    path: &Path,
    root: &json::Root,
    i: usize,
    buffers: &[Vec<u8>],
    base: &Path,
    inputs: &mut Vec<InputFile>,
    budget: &mut LoadBudget,
) -> Result<Texture, SceneError> {
    let at = format!("images[{i}]");
    let image = &root.images[i];
    let decode = |bytes: &[u8], budget: &LoadBudget| {
        Texture::decode(bytes, budget.remaining())
            .map_err(|e| error(path, &at, format!("cannot decode the image: {e}")))
    };
    let texture = match (&image.buffer_view, image.uri.as_deref()) {
        (Some(view), _) => {
            // In range: checked with its buffer's views (`buffers`).
            let view = &root.buffer_views[view.value()];
            let range = view_range(view);
            let buffer = &buffers[view.buffer.value()];
            decode(&buffer[range.start as usize..range.end as usize], budget)?
        }
        (None, Some(uri)) => {
            let role = format!("image {i} of the glTF");
            let at_uri = format!("{at}.uri");
            match uri_source(path, &at_uri, uri, base, inputs, role.clone())? {
                Source::Bytes(bytes) => decode(&bytes, budget)?,
                Source::File(file) => {
                    let length = super::file_len(&file);
                    budget.reserve(path, &at_uri, &format!("reading the {role}"), length)?;
                    let bytes = std::fs::read(&file).map_err(|e| {
                        let message = format!("cannot read the {role}, {}: {e}", file.display());
                        error(path, &at_uri, message)
                    })?;
                    let texture = decode(&bytes, budget);
                    budget.release(length);
                    texture?
                }
            }
        }
        (None, None) => return Err(error(path, &at, "has neither a uri nor a bufferView")),
    };
    budget.reserve(path, &at, "its texels", texture.bytes())?;
    Ok(texture)
}

/// `samplers[k]`'s `wrapS` and `wrapT`.
fn sampler_wrap(path: &Path, root: &json::Root, k: usize) -> Result<[Wrap; 2], SceneError> {
    use json::texture::WrappingMode;
    let sampler = &root.samplers[k];
    let wrap = |mode: &json::validation::Checked<WrappingMode>, key: &str| match mode {
        json::validation::Checked::Valid(WrappingMode::Repeat) => Ok(Wrap::Repeat),
        json::validation::Checked::Valid(WrappingMode::ClampToEdge) => Ok(Wrap::ClampToEdge),
        json::validation::Checked::Valid(WrappingMode::MirroredRepeat) => Ok(Wrap::MirroredRepeat),
        json::validation::Checked::Invalid => Err(error(
            path,
            format!("samplers[{k}].{key}"),
            "not a wrap mode (10497 REPEAT, 33071 CLAMP_TO_EDGE or 33648 MIRRORED_REPEAT)",
        )),
    };
    Ok([
        wrap(&sampler.wrap_s, "wrapS")?,
        wrap(&sampler.wrap_t, "wrapT")?,
    ])
}

/// Checks that the accessors read have the types the crate reads them as (it reads bytes as
/// the type it expects, past the data when the file's type is smaller): positions and normals
/// `FLOAT VEC3`, texture coordinates `VEC2` of floats or normalised unsigned bytes or shorts,
/// indices unsigned `SCALAR`s, key times `FLOAT SCALAR`, translations `FLOAT VEC3`,
/// rotations `VEC4`.
fn check_accessor_types(path: &Path, root: &json::Root) -> Result<(), SceneError> {
    use json::accessor::{ComponentType as C, Type as T};
    use json::validation::Checked::Valid;
    let check = |index: usize, at: String, kinds: &[T], components: &[C]| {
        let accessor = &root.accessors[index];
        let ok = matches!(&accessor.type_, Valid(t) if kinds.contains(t))
            && matches!(&accessor.component_type, Valid(c) if components.contains(&c.0));
        if accessor.sparse.is_some() {
            return Err(error(
                path,
                at,
                format!("accessor {index} is sparse, which is not read"),
            ));
        }
        if ok {
            Ok(())
        } else {
            Err(error(
                path,
                at,
                format!("accessor {index} must be {kinds:?} of {components:?}"),
            ))
        }
    };
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            let at = format!("meshes[{m}].primitives[{p}]");
            for (semantic, index) in &primitive.attributes {
                let (kinds, components): (&[T], &[C]) = match semantic {
                    Valid(json::mesh::Semantic::Positions | json::mesh::Semantic::Normals) => {
                        (&[T::Vec3], &[C::F32])
                    }
                    Valid(json::mesh::Semantic::TexCoords(_)) => {
                        (&[T::Vec2], &[C::F32, C::U8, C::U16])
                    }
                    _ => continue,
                };
                check(index.value(), format!("{at}.attributes"), kinds, components)?;
            }
            if let Some(indices) = &primitive.indices {
                check(
                    indices.value(),
                    format!("{at}.indices"),
                    &[T::Scalar],
                    &[C::U8, C::U16, C::U32],
                )?;
            }
        }
    }
    for (a, animation) in root.animations.iter().enumerate() {
        for (c, channel) in animation.channels.iter().enumerate() {
            let at = format!("animations[{a}].channels[{c}]");
            let sampler = &animation.samplers[channel.sampler.value()];
            check(
                sampler.input.value(),
                format!("{at}.sampler.input"),
                &[T::Scalar],
                &[C::F32],
            )?;
            let output = (sampler.output.value(), format!("{at}.sampler.output"));
            match &channel.target.path {
                Valid(json::animation::Property::Translation) => {
                    check(output.0, output.1, &[T::Vec3], &[C::F32])?
                }
                Valid(json::animation::Property::Rotation) => check(
                    output.0,
                    output.1,
                    &[T::Vec4],
                    &[C::F32, C::I8, C::U8, C::I16, C::U16],
                )?,
                _ => {}
            }
        }
    }
    Ok(())
}

/// Checks that the accessors have the types they are read as, and that every accessor's elements
/// lie inside its view (the crate would return no data, or read past them; [`buffers`] checks
/// that every view lies inside its buffer).
fn check_accessors(path: &Path, root: &json::Root) -> Result<(), SceneError> {
    check_accessor_types(path, root)?;
    for (a, accessor) in root.accessors.iter().enumerate() {
        let Some(view_index) = &accessor.buffer_view else {
            continue;
        };
        let view = &root.buffer_views[view_index.value()];
        let (json::validation::Checked::Valid(kind), json::validation::Checked::Valid(component)) =
            (&accessor.type_, &accessor.component_type)
        else {
            return Err(error(
                path,
                format!("accessors[{a}]"),
                "an unknown type or component type",
            ));
        };
        let element = (kind.multiplicity() * component.0.size()) as u64;
        let stride = view.byte_stride.map_or(element, |s| s.0 as u64);
        let count = accessor.count.0;
        let start = accessor.byte_offset.map_or(0, |o| o.0);
        let end = match count.checked_sub(1) {
            None => start,
            Some(last) => (last.saturating_mul(stride))
                .saturating_add(start)
                .saturating_add(element),
        };
        if end > view.byte_length.0 {
            return Err(error(
                path,
                format!("accessors[{a}]"),
                format!(
                    "its {count} elements run to byte {end} of buffer view {}, which has {} bytes",
                    view_index.value(),
                    view.byte_length.0
                ),
            ));
        }
    }
    Ok(())
}

/// One glTF mesh as one quatrace mesh: every triangle primitive (strips and fans triangulated), in
/// the file's order of primitives and triangles; its triangle index is `id.primitive`. What it
/// takes is reserved first ([`reserve_primitives`]).
fn mesh(
    path: &Path,
    source: &gltf::Mesh,
    buffers: &[Vec<u8>],
    materials: &[Material],
    textures: &[Option<BaseColorTexture>],
    warnings: &mut Vec<String>,
    budget: &mut LoadBudget,
) -> Result<Mesh, SceneError> {
    let name = source
        .name()
        .map_or(format!("mesh {}", source.index()), str::to_string);
    let (vertices, triangles, reading) = reserve_primitives(path, source, materials.len(), budget)?;
    let mut mesh = Mesh {
        name,
        positions: Vec::with_capacity(vertices),
        parsed_positions: Vec::new(),
        triangles: Vec::with_capacity(triangles),
        color: Vec3::splat(0.8),
        triangle_colors: Vec::with_capacity(triangles),
        surface: Default::default(),
    };
    mesh.surface.triangle_materials.reserve_exact(triangles);
    let (mut any_normals, mut any_uvs) = (false, false);
    let (mut corner_normals, mut corner_uvs) =
        (Vec::with_capacity(triangles), Vec::with_capacity(triangles));
    for primitive in source.primitives() {
        let at = primitive_path(source, &primitive);
        if !is_surface(primitive.mode()) {
            warnings.push(format!(
                "{}: {at}: {:?} are not surfaces and are left out",
                path.display(),
                primitive.mode()
            ));
            continue;
        }
        let reader = primitive.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
        let positions: Vec<[f32; 3]> = reader
            .read_positions()
            .ok_or_else(|| error(path, format!("{at}.attributes.POSITION"), "is missing"))?
            .collect();
        if let Some(p) = positions.iter().find(|p| {
            p.iter()
                .any(|c| !c.is_finite() || f64::from(c.abs()) > MAX_COORDINATE)
        }) {
            return Err(error(
                path,
                format!("{at}.attributes.POSITION"),
                format!("holds {p:?}, not a finite coordinate within {MAX_COORDINATE:e}"),
            ));
        }
        let count = positions.len() as u32;
        let indices: Vec<u32> = match reader.read_indices() {
            Some(indices) => indices.into_u32().collect(),
            None => (0..count).collect(),
        };
        if let Some(&bad) = indices.iter().find(|&&i| i >= count) {
            return Err(error(
                path,
                format!("{at}.indices"),
                format!("index {bad} is beyond the {count} vertices"),
            ));
        }
        let corners = triangulate(primitive.mode(), &indices);
        let normals: Option<Vec<[f32; 3]>> = reader.read_normals().map(Iterator::collect);
        let texture = (primitive.material().index()).and_then(|m| textures[m].as_ref());
        let uvs = primitive_uvs(path, &at, &reader, texture, warnings)?;
        let color = base_color(&primitive.material());
        // glTF's default material (used where none is named) comes after the file's.
        let material_index = primitive.material().index().unwrap_or(materials.len()) as u32;
        let first = mesh.positions.len() as u32;
        mesh.positions
            .extend(positions.iter().map(|&p| Vec3::from(p)));
        for triangle in corners {
            mesh.triangles.push(triangle.map(|i| first + i));
            mesh.triangle_colors.push(color);
            mesh.surface.triangle_materials.push(material_index);
            let normal = |i: u32| {
                normals
                    .as_ref()
                    .and_then(|n| n.get(i as usize))
                    .map_or(Vec3::ZERO, |&n| Vec3::from(n))
            };
            any_normals |= normals.is_some();
            corner_normals.push(triangle.map(normal));
            let uv = |i: u32| uvs.as_ref().map_or(Vec2::ZERO, |uvs| uvs[i as usize]);
            any_uvs |= uvs.is_some();
            corner_uvs.push(triangle.map(uv));
        }
    }
    if any_normals {
        mesh.surface.corner_normals = corner_normals;
    }
    if any_uvs {
        mesh.surface.corner_uvs = corner_uvs;
    }
    mesh.surface.materials = materials.to_vec();
    mesh.surface.materials.push(Material {
        diffuse: Vec3::ONE,
        ..Material::default()
    });
    budget.release(reading);
    Ok(mesh)
}

/// `meshes[m].primitives[p]`.
fn primitive_path(mesh: &gltf::Mesh, primitive: &gltf::Primitive) -> String {
    format!("meshes[{}].primitives[{}]", mesh.index(), primitive.index())
}

/// Whether primitives of `mode` are surfaces (triangles, strips or fans), which are read.
fn is_surface(mode: gltf::mesh::Mode) -> bool {
    use gltf::mesh::Mode;
    matches!(
        mode,
        Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
    )
}

/// The triangles `indices` indices of a surface primitive of `mode` make ([`triangulate`]).
fn triangle_count(mode: gltf::mesh::Mode, indices: u64) -> u64 {
    match mode {
        gltf::mesh::Mode::Triangles => indices / 3,
        _ => indices.saturating_sub(2),
    }
}

/// Reserves what reading `source` takes, from its accessors' counts, before any is read: each
/// surface primitive's vertices and triangles with every attribute, in turn (so that an accessor
/// that several primitives share counts once for each), and the mesh's copy of the file's
/// `materials`; then the attributes and indices of its largest primitive as they are read, which
/// are freed once it is added. Returns the mesh's vertex and triangle counts and the bytes of that
/// last reservation.
fn reserve_primitives(
    path: &Path,
    source: &gltf::Mesh,
    materials: usize,
    budget: &mut LoadBudget,
) -> Result<(usize, usize, u64), SceneError> {
    use std::mem::size_of;
    let at = format!("meshes[{}]", source.index());
    let copy = ((materials + 1) * size_of::<Material>()) as u64;
    budget.reserve(path, &at, "its copy of the file's materials", copy)?;
    let (mut vertices, mut triangles, mut reading) = (0, 0, 0);
    for primitive in source.primitives().filter(|p| is_surface(p.mode())) {
        // An accessor without a buffer view has no data to read (checked: the rest lie in theirs).
        let count = |accessor: Option<gltf::Accessor>| {
            (accessor.filter(|a| a.view().is_some())).map(|a| a.count() as u64)
        };
        let corners = count(primitive.get(&gltf::Semantic::Positions)).unwrap_or(0);
        let indices = count(primitive.indices()).unwrap_or(corners);
        let pieces = triangle_count(primitive.mode(), indices);
        let what = format!("its {corners} vertices and {pieces} triangles");
        let at = primitive_path(source, &primitive);
        budget.reserve(path, at, &what, mesh_bytes(corners, pieces))?;
        vertices += corners;
        triangles += pieces;
        // Positions, normals and texture coordinates; indices; triangles.
        let per_vertex = 2 * size_of::<[f32; 3]>() + size_of::<Vec2>();
        let read = corners * per_vertex as u64
            + indices * size_of::<u32>() as u64
            + pieces * size_of::<[u32; 3]>() as u64;
        reading = reading.max(read);
    }
    let what = "reading its largest primitive's attributes and indices";
    budget.reserve(path, at, what, reading)?;
    Ok((vertices as usize, triangles as usize, reading))
}

/// A primitive's texture coordinates, as quatrace's `(u, 1 − v)` (glTF's `v` points down the
/// image, OBJ's and quatrace's up): the set its material's base colour texture reads, else
/// `TEXCOORD_0` if it has one. A textured primitive without its set is warned about (and sampled
/// at the texture's corner).
fn primitive_uvs<'a, F: Clone + Fn(gltf::Buffer<'a>) -> Option<&'a [u8]>>(
    path: &Path,
    at: &str,
    reader: &gltf::mesh::Reader<'a, 'a, F>,
    texture: Option<&BaseColorTexture>,
    warnings: &mut Vec<String>,
) -> Result<Option<Vec<Vec2>>, SceneError> {
    let set = texture.map_or(0, |t| t.uv_set);
    let Some(uvs) = reader.read_tex_coords(set) else {
        if texture.is_some() {
            warnings.push(format!(
                "{}: {at}: its material's base colour texture reads TEXCOORD_{set}, which the \
                 primitive does not have",
                path.display()
            ));
        }
        return Ok(None);
    };
    let uvs: Vec<Vec2> = uvs.into_f32().map(|[u, v]| Vec2::new(u, 1.0 - v)).collect();
    if let Some(bad) = uvs.iter().find(|uv| !uv.is_finite()) {
        return Err(error(
            path,
            format!("{at}.attributes.TEXCOORD_{set}"),
            format!("holds {:?}, not finite", [bad.x, 1.0 - bad.y]),
        ));
    }
    Ok(Some(uvs))
}

/// The triangles of a primitive's index list.
fn triangulate(mode: gltf::mesh::Mode, indices: &[u32]) -> Vec<[u32; 3]> {
    use gltf::mesh::Mode;
    match mode {
        Mode::Triangles => indices
            .chunks_exact(3)
            .map(|t| [t[0], t[1], t[2]])
            .collect(),
        // glTF: strip triangle i is (i, i+1, i+2), every other one reversed to keep the winding.
        Mode::TriangleStrip => (0..indices.len().saturating_sub(2))
            .map(|i| {
                let (a, b, c) = (indices[i], indices[i + 1], indices[i + 2]);
                if i % 2 == 0 {
                    [a, b, c]
                } else {
                    [b, a, c]
                }
            })
            .collect(),
        Mode::TriangleFan => (1..indices.len().saturating_sub(1))
            .map(|i| [indices[i], indices[i + 1], indices[0]])
            .collect(),
        _ => Vec::new(),
    }
}

/// A glTF material as quatrace's: the base colour factor (times the base colour texture) is the
/// diffuse colour, `emissiveFactor` the emission, and a metallic (≥ 0.9), smooth (roughness ≤ 0.1)
/// surface a mirror whose reflectance is its base colour factor's mean.
fn material(source: &gltf::Material, texture: &Option<BaseColorTexture>) -> Material {
    let pbr = source.pbr_metallic_roughness();
    let color = base_color(source);
    let mirror = pbr.metallic_factor() >= 0.9 && pbr.roughness_factor() <= 0.1;
    Material {
        diffuse: color,
        emission: Vec3::from(source.emissive_factor()),
        specular: if mirror { color } else { Vec3::ZERO },
        illumination: if mirror { 3 } else { 2 },
        diffuse_texture: texture.as_ref().map(|t| t.texture.clone()),
        ..Material::default()
    }
}

/// `pbrMetallicRoughness.baseColorFactor`'s linear RGB (glTF's default material: white).
fn base_color(material: &gltf::Material) -> Vec3 {
    let [r, g, b, _] = material.pbr_metallic_roughness().base_color_factor();
    Vec3::new(r, g, b)
}

/// A camera node met by the walk: its placement, camera index and node index.
type CameraNode = (Placement, usize, usize);

/// The camera looked through: its placement, `yfov`, aspect ratio and node index.
type ChosenCamera = (Placement, f64, Option<f64>, usize);

/// The depth-first walk of a scene's nodes.
struct Walk<'a> {
    file: &'a Path,
    /// Each instance and camera met is reserved from it.
    budget: &'a mut LoadBudget,
    /// Whether each node has been visited (a node has one parent at most).
    visited: Vec<bool>,
    /// Each node's parent (`None` for a root, and for the nodes not visited).
    parents: Vec<Option<usize>>,
    instances: Vec<Instance>,
    /// Each instance's node.
    instance_nodes: Vec<usize>,
    /// Each camera node met.
    cameras: Vec<CameraNode>,
    /// `KHR_lights_punctual` lights placed by their nodes.
    lights: Vec<Light>,
    warnings: Vec<String>,
    /// The nodes from the root to the one being visited.
    path: Vec<usize>,
}

impl Walk<'_> {
    fn visit(&mut self, node: &gltf::Node, parent: &Placement) -> Result<(), SceneError> {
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
fn node_path(node: &gltf::Node) -> String {
    match node.name() {
        Some(name) => format!("nodes[{}] ('{name}')", node.index()),
        None => format!("nodes[{}]", node.index()),
    }
}

/// A node's own placement: its TRS, or its matrix decomposed (refused with a shear or singular).
fn local_placement(file: &Path, node: &gltf::Node) -> Result<Placement, SceneError> {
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
fn decompose(m: [[f32; 4]; 4]) -> Result<Placement, String> {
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

/// The camera to look through: its placement, `yfov` and aspect ratio; `None` when the file has
/// no camera node (the framing camera is used).
fn choose_camera(
    file: &Path,
    document: &gltf::Document,
    cameras: &[CameraNode],
    choice: &CameraChoice,
) -> Result<Option<ChosenCamera>, SceneError> {
    let names = || {
        let listed: Vec<String> = (document.cameras())
            .map(|c| format!("{} ({})", c.index(), c.name().unwrap_or("unnamed")))
            .collect();
        if listed.is_empty() {
            "none".to_string()
        } else {
            listed.join(", ")
        }
    };
    let found = match choice {
        CameraChoice::First => cameras.first(),
        CameraChoice::Named(wanted) => {
            let node_name = |n: usize| {
                document
                    .nodes()
                    .nth(n)
                    .and_then(|n| n.name().map(str::to_string))
            };
            let camera_name = |c: usize| {
                document
                    .cameras()
                    .nth(c)
                    .and_then(|c| c.name().map(str::to_string))
            };
            let by_index = wanted.parse::<usize>().ok();
            let found = cameras.iter().find(|&&(_, c, node)| {
                Some(c) == by_index
                    || camera_name(c).as_deref() == Some(wanted)
                    || node_name(node).as_deref() == Some(wanted)
            });
            if found.is_none() {
                return Err(error(
                    file,
                    "cameras",
                    format!("camera {wanted}: no camera node of the default scene is named or numbered so (cameras: {})", names()),
                ));
            }
            found
        }
    };
    let Some((placement, index, node)) = found.cloned() else {
        return Ok(None);
    };
    let camera = document.cameras().nth(index).expect("checked index");
    let at = format!("cameras[{index}]");
    match camera.projection() {
        gltf::camera::Projection::Perspective(p) => {
            let yfov = f64::from(p.yfov());
            if !(yfov > 0.0 && yfov < std::f64::consts::PI) {
                return Err(error(
                    file,
                    format!("{at}.perspective.yfov"),
                    format!("must be in (0, π), got {yfov}"),
                ));
            }
            Ok(Some((
                placement,
                yfov,
                p.aspect_ratio().map(f64::from),
                node,
            )))
        }
        gltf::camera::Projection::Orthographic(_) => Err(error(
            file,
            at,
            format!(
                "'{}' is orthographic; quatrace's cameras are perspective sandwiches",
                camera.name().unwrap_or("unnamed")
            ),
        )),
    }
}

/// A glTF file as one mesh named `name` (a TOML `[[mesh]] path = "model.glb"`): every mesh its
/// default scene places, baked into the file's space by its node (mirrored ones with their
/// windings flipped, so that normals stay outward), with the file's materials. Its camera,
/// lights and animation are not used (the file is loaded at frame 0). The baked mesh is reserved
/// before it is made, and the file's own meshes given back once it is.
pub fn baked_mesh(
    path: &Path,
    name: &str,
    budget: &mut LoadBudget,
) -> Result<(Mesh, Vec<String>, Vec<InputFile>), SceneError> {
    let scene = load(path, &GltfOptions::default(), budget)?;
    let placed = |count: fn(&Mesh) -> usize| -> usize {
        (scene.instances.iter())
            .map(|i| count(&scene.meshes[i.mesh]))
            .sum()
    };
    let (vertices, triangles) = (placed(|m| m.positions.len()), placed(|m| m.triangles.len()));
    let what = format!(
        "baking the {} meshes its nodes place into one of {vertices} vertices and {triangles} \
         triangles",
        scene.instances.len()
    );
    budget.reserve(
        path,
        "nodes",
        &what,
        mesh_bytes(vertices as u64, triangles as u64),
    )?;
    let mut mesh = Mesh {
        name: name.to_string(),
        positions: Vec::with_capacity(vertices),
        parsed_positions: Vec::new(),
        triangles: Vec::with_capacity(triangles),
        color: Vec3::ONE,
        triangle_colors: Vec::with_capacity(triangles),
        surface: Default::default(),
    };
    mesh.surface.triangle_materials.reserve_exact(triangles);
    let has = |corners: fn(&Mesh) -> bool| scene.meshes.iter().any(corners);
    let has_normals = has(|m| !m.surface.corner_normals.is_empty());
    let has_uvs = has(|m| !m.surface.corner_uvs.is_empty());
    let corners = |has: bool| if has { triangles } else { 0 };
    (mesh.surface.corner_normals).reserve_exact(corners(has_normals));
    (mesh.surface.corner_uvs).reserve_exact(corners(has_uvs));
    for instance in &scene.instances {
        let source = &scene.meshes[instance.mesh];
        let transform = &instance.transform;
        let flip = transform.scale.element_product() < 0.0;
        let first = mesh.positions.len() as u32;
        mesh.positions.extend(
            (source.positions.iter())
                .map(|p| transform.world_from_local_point(p.as_dvec3()).as_vec3()),
        );
        let normals = transform.normal_matrix();
        for (t, &corners) in source.triangles.iter().enumerate() {
            mesh.triangles
                .push(flipped(corners, flip).map(|v| first + v));
            mesh.triangle_colors.push(source.triangle_color(t));
            let material = source
                .surface
                .triangle_materials
                .get(t)
                .copied()
                .unwrap_or(0);
            mesh.surface.triangle_materials.push(material);
            if has_normals {
                let corner = source
                    .surface
                    .corner_normals
                    .get(t)
                    .copied()
                    .unwrap_or_default();
                let world = corner.map(|n| (normals * n.as_dvec3()).normalize_or_zero().as_vec3());
                mesh.surface.corner_normals.push(flipped(world, flip));
            }
            if has_uvs {
                let uvs = source.surface.corner_uvs.get(t).copied();
                mesh.surface
                    .corner_uvs
                    .push(flipped(uvs.unwrap_or_default(), flip));
            }
        }
    }
    if let Some(first) = scene.meshes.first() {
        mesh.surface.materials = first.surface.materials.clone();
    }
    let own = |m: &Mesh| mesh_bytes(m.positions.len() as u64, m.triangles.len() as u64);
    budget.release(scene.meshes.iter().map(own).sum());
    Ok((mesh, scene.warnings, scene.inputs))
}

/// A triangle's corner values in the order of its corners, flipped (the second and third
/// swapped) as a mirrored triangle's winding is.
fn flipped<T: Copy>([a, b, c]: [T; 3], flip: bool) -> [T; 3] {
    if flip {
        [a, c, b]
    } else {
        [a, b, c]
    }
}
