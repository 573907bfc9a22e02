//! glTF 2.0 scenes (`.gltf`, `.glb`) through the `gltf` crate: how a file is read (options, the
//! order of loading) and the file as one baked mesh. Every index and byte range the crate would
//! trust is checked first, so that a damaged file is an error naming its glTF path, never a panic.

mod accessors;
mod animation;
mod buffers;
mod cameras;
mod compression;
mod document;
mod materials;
mod meshes;
mod morphs;
mod nodes;
mod skins;

use accessors::{check_accessors, undeclared_quantization};
use animation::{channels, Animator, Tracked};
use buffers::UriBase;
use cameras::choose_camera;
use document::{check_indices, parse, unknown_extensions};
use materials::{base_color_textures, material};
use meshes::mesh;
use nodes::Walk;
use skins::Deformer;
pub use skins::{Deformation, Pose};

use super::budget::mesh_bytes;
use super::Lighting;
use super::{
    framing_camera, world_bounds, Animation, InputFile, LoadBudget, Material, Mesh, Scene,
    SceneError,
};
use crate::camera::Camera;
use glam::Vec3;
use std::path::Path;

/// The image width when neither the scene nor the flags give a size (the height follows the
/// camera's aspect ratio).
pub(super) const DEFAULT_WIDTH: u32 = 640;

/// How a glTF file is read: which camera, and how many frames a second of its animation holds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GltfOptions {
    /// Which camera to look through (`--camera`).
    pub camera: CameraChoice,
    /// `--fps`: frame `F` is the animation at `F / fps` seconds ([`DEFAULT_FPS`] if not given).
    pub fps: Option<f64>,
    /// `--allow-outside-uris`: buffers and images may be files outside the scene's folder
    /// (absolute URIs, or climbing out with `..`), which are refused otherwise.
    pub allow_outside_uris: bool,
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
            allow_outside_uris: flags.allow_outside_uris || self.allow_outside_uris,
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

/// A glTF error naming the file and the glTF path.
fn error(file: &Path, path: impl Into<String>, message: impl Into<String>) -> SceneError {
    SceneError::new(file, path, message)
}

/// Loads `path` as a whole scene ([`read`]), which must place a triangle to draw: a file that
/// places none is an error saying what it holds instead.
pub fn load(
    path: &Path,
    options: &GltfOptions,
    budget: &mut LoadBudget,
) -> Result<Scene, SceneError> {
    read(path, options, Purpose::Scene, budget)
}

/// Loads `path` as a TOML scene's `[gltf]` shot ([`read`]), which may place nothing (a camera and
/// lights for the TOML's meshes).
pub fn load_shot(
    path: &Path,
    options: &GltfOptions,
    budget: &mut LoadBudget,
) -> Result<Scene, SceneError> {
    read(path, options, Purpose::Shot, budget)
}

/// What a file is read for: a whole scene, looked at through its camera; a TOML's `[gltf]` shot,
/// looked at through its camera, which may place nothing (its camera and lights then serve the
/// TOML's meshes); or its meshes only (the framing camera stands in, and the file's cameras are
/// not looked at, so an orthographic one is no error).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Purpose {
    Scene,
    Shot,
    Meshes,
}

impl Purpose {
    fn looks_through_camera(self) -> bool {
        self != Purpose::Meshes
    }

    fn must_draw(self) -> bool {
        self != Purpose::Shot
    }
}

/// Reads `path`: its meshes placed by its default scene's nodes, looked at through the chosen
/// camera (or framed when it has none), at `size` (or 640 wide and as high as the camera's aspect
/// ratio asks); refused when it places no triangle unless `purpose` is a shot. What it allocates
/// that grows with the file (buffers, textures, meshes, key frames) is reserved from `budget`
/// before it is allocated, and refused there naming the field that asks for it.
fn read(
    path: &Path,
    options: &GltfOptions,
    purpose: Purpose,
    budget: &mut LoadBudget,
) -> Result<Scene, SceneError> {
    let (choice, size) = (&options.camera, None::<(u32, u32)>);
    let (mut root, blob) = {
        let bytes = std::fs::read(path)
            .map_err(|e| error(path, "file", format!("cannot read the glTF file: {e}")))?;
        parse(path, &bytes)?
    };
    check_indices(path, &root)?;
    let base = UriBase {
        folder: path.parent().unwrap_or(Path::new(".")),
        allow_outside: options.allow_outside_uris,
    };
    let mut inputs = vec![InputFile::new(path, "the scene (glTF)")];
    let buffers =
        compression::decompressed_buffers(path, &mut root, &base, blob, &mut inputs, budget)?;
    // Validated once its compressed geometry is decoded into plain buffers and accessors. The
    // crate refuses any required extension it does not know itself (KHR_mesh_quantization); those
    // the file requires are quatrace's own (checked above), so the crate validates without them.
    root.extensions_required.clear();
    let document = gltf::Document::from_json(root)
        .map_err(|e| error(path, "file", format!("not a valid glTF 2.0 document: {e}")))?;
    let root = document.as_json();
    check_accessors(path, root, &buffers.bytes)?;
    let mut warnings = Vec::new();
    let textures = base_color_textures(path, root, &buffers.bytes, &base, &mut inputs, budget)?;
    let materials: Vec<Material> = (document.materials())
        .zip(&textures)
        .map(|(m, texture)| material(path, &m, texture))
        .collect::<Result<_, _>>()?;
    let (mut meshes, rests): (Vec<Mesh>, Vec<_>) = (document.meshes())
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
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .unzip();
    let (channels, channel_bytes) =
        channels(path, &document, &buffers.bytes, &mut warnings, budget)?;
    let mut walk = Walk::new(path, root.nodes.len(), &meshes, budget);
    let scene = document
        .default_scene()
        .or_else(|| document.scenes().next());
    walk.walk(&document, scene.iter().flat_map(|s| s.nodes()))?;
    let Walk {
        parents,
        mut instances,
        instance_nodes,
        cameras,
        lights,
        warnings: walk_warnings,
        ..
    } = walk;
    warnings.extend(walk_warnings);
    if let Some(found) =
        (nothing_to_draw(root, &meshes, &instances)).filter(|_| purpose.must_draw())
    {
        return Err(error(
            path,
            "scenes",
            format!("the default scene places no triangle to draw: {found}"),
        ));
    }
    let animator = Animator {
        file: path,
        nodes: document.nodes().collect(),
        parents,
        channels: &channels,
        fps: options.fps(),
    };
    let mut animation = Animation::default();
    for (i, &node) in instance_nodes.iter().enumerate() {
        // A skinned mesh's node does not place it (its joints do).
        if animator.nodes[node].skin().is_some() {
            continue;
        }
        if let Some(track) = animator.track(node, Tracked::Instance, budget)? {
            animation.instances.push((i, track));
        }
    }
    let deformer = Deformer {
        file: path,
        document: &document,
        nodes: document.nodes().collect(),
        buffers: &buffers.bytes,
        rests: rests
            .into_iter()
            .map(|r| r.map(std::sync::Arc::new))
            .collect(),
        parents: &animator.parents,
        channels: &channels,
        fps: options.fps(),
    };
    animation.deformations =
        deformer.deform(&mut meshes, &mut instances, &instance_nodes, budget)?;
    for warning in unknown_extensions(root)
        .into_iter()
        .chain(undeclared_quantization(root))
    {
        warnings.push(format!("{}: {warning}", path.display()));
    }
    let bounds = world_bounds(&meshes, &instances);
    let chosen = if purpose.looks_through_camera() {
        choose_camera(path, &document, &cameras, choice, &mut warnings)?
    } else {
        None
    };
    let (camera, framed_bounds) = match chosen {
        Some((placement, yfov, asked_size, node)) => {
            animation.camera = animator.track(node, Tracked::Camera, budget)?;
            let (width, height) = size.unwrap_or(asked_size);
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

/// What a scene whose `instances` of `meshes` place no triangle holds instead (`None` if they
/// place one): no mesh, no node placing one, or primitives that are not surfaces or are empty.
fn nothing_to_draw(
    root: &gltf::json::Root,
    meshes: &[Mesh],
    instances: &[super::Instance],
) -> Option<String> {
    if instances
        .iter()
        .any(|i| !meshes[i.mesh].triangles.is_empty())
    {
        return None;
    }
    let primitives: Vec<_> = root.meshes.iter().flat_map(|m| &m.primitives).collect();
    if primitives.is_empty() {
        let meshes = root.meshes.len();
        return Some(format!("the file has {meshes} meshes and no primitives"));
    }
    if instances.is_empty() {
        return Some("none of its nodes places a mesh".into());
    }
    let mut modes: Vec<String> = (primitives.iter())
        .map(|p| match p.mode {
            gltf::json::validation::Checked::Valid(mode) => format!("{mode:?}"),
            gltf::json::validation::Checked::Invalid => "of an unknown mode".into(),
        })
        .collect();
    modes.sort();
    modes.dedup();
    Some(format!(
        "its {} primitives are {} (points and lines are not surfaces; a surface of fewer than \
         three indices has no triangle)",
        primitives.len(),
        modes.join(", ")
    ))
}

/// A glTF file as one mesh named `name` (a TOML `[[mesh]] path = "model.glb"`): every mesh its
/// default scene places, baked into the file's space by its node (mirrored ones with their
/// windings flipped, so that normals stay outward), with the file's materials. Its camera,
/// lights and animation are not used (the file is loaded at frame 0; its cameras are not looked at,
/// so an orthographic one is no error); its URIs may leave its folder if `allow_outside_uris`
/// (`--allow-outside-uris`). The baked mesh is reserved
/// before it is made, and the file's own meshes given back once it is.
pub fn baked_mesh(
    path: &Path,
    name: &str,
    allow_outside_uris: bool,
    budget: &mut LoadBudget,
) -> Result<(Mesh, Vec<String>, Vec<InputFile>), SceneError> {
    let options = GltfOptions {
        allow_outside_uris,
        ..GltfOptions::default()
    };
    let scene = read(path, &options, Purpose::Meshes, budget)?;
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
