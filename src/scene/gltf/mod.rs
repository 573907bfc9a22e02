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
mod nodes;

use accessors::check_accessors;
use animation::{channels, Animator};
use cameras::choose_camera;
use document::{check_indices, parse, unknown_extensions};
use materials::{base_color_textures, material};
use meshes::mesh;
use nodes::{Placement, Walk};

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
    let (mut root, base) = (root, path.parent().unwrap_or(Path::new(".")));
    let mut inputs = vec![InputFile::new(path, "the scene (glTF)")];
    let buffers =
        compression::decompressed_buffers(path, &mut root, base, blob, &mut inputs, budget)?;
    // Validated once its compressed geometry is decoded into plain buffers and accessors.
    let document = gltf::Document::from_json(root)
        .map_err(|e| error(path, "file", format!("not a valid glTF 2.0 document: {e}")))?;
    let root = document.as_json();
    check_accessors(path, root)?;
    let mut warnings = Vec::new();
    let textures = base_color_textures(path, root, &buffers.bytes, base, &mut inputs, budget)?;
    let materials: Vec<Material> = (document.materials())
        .zip(&textures)
        .map(|(m, texture)| material(path, &m, texture))
        .collect::<Result<_, _>>()?;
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
