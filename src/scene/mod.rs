//! Scene loading: the TOML scene format, OBJ meshes, built-in meshes, and validation that names the
//! file and the field or line of every problem.
//!
//! ```toml
//! [camera]
//! position = [0.0, 1.0, 5.0]
//! rotation = [0.0, 0.0, 0.0, 1.0]   # [x, y, z, w]; or look_at = [..] with up = [..]; or axis + angle_deg
//! fov_y_deg = 45.0                  # vertical field of view, (0, 180); default 45
//! theta_deg = 90.0                  # sandwich angle θ in (0, 180); default 90
//! [image]
//! width = 640                       # default 640
//! height = 480                      # default 480
//! [[mesh]]
//! name = "bunny"
//! path = "meshes/bunny.obj"         # relative to the scene file; or builtin = "cube" | "plane" | "sphere" | "torus"
//! color = [0.8, 0.7, 0.6]           # optional base colour (default: the OBJ's first Kd, else grey)
//! [[instance]]
//! mesh = "bunny"
//! translation = [0.0, 0.0, 0.0]
//! rotation = [0.0, 0.0, 0.0, 1.0]   # same forms as the camera
//! scale = [1.0, 1.0, 1.0]           # or one number
//! color = [1.0, 0.2, 0.2]           # optional, overrides the mesh colour
//! ```
//! Without a `[camera]`, a camera is placed that frames the scene's bounding box.

pub mod animation;
mod budget;
pub mod builtin;
pub mod gltf;
pub mod inversion;
pub mod lights;
pub mod material;
mod obj;
mod plain_obj;
mod spec;
mod toml_batches;

use crate::camera::Camera;
use crate::transform::InstanceTransform;
pub use animation::{Animation, InstanceTracks, Key, Shape, Track};
use glam::{DVec3, Vec2, Vec3};
pub use lights::{Environment, Light, Lighting};
pub use material::{Material, Surface, Texture};
use std::f64::consts::FRAC_PI_2;
use std::path::{Path, PathBuf};

pub use spec::{
    camera_from_parts, check_image_size, CameraParts, MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE,
    MAX_SAMPLES_PER_PIXEL,
};

/// Coordinates (after instancing) are limited to this magnitude so that the `f32` traversal and the
/// products in the watertight test stay finite.
pub const MAX_COORDINATE: f64 = 1e15;

/// The built-in default scene (rendered when no scene is given).
pub const DEFAULT_SCENE: &str = include_str!("default.toml");

/// Memory that loading takes per byte of a TOML scene parsed whole (the toml crate's document tree
/// and the typed scene; measured: 45–48 for 705,269 instances or 10⁶ camera keys in 44–57 MB).
pub const LOAD_BYTES_PER_TOML_BYTE: u64 = 48;

/// The same for a large TOML scene whose `[[instance]]` or `[[camera.keyframes]]` tables are
/// parsed in batches (measured, the whole render included: 9.6 for the 705,269 instances, 5.9 for
/// the 10⁶ camera keys).
pub const LOAD_BYTES_PER_BATCHED_TOML_BYTE: u64 = 10;

/// Memory that loading takes per byte of an OBJ (measured: 5.4 for 10⁷ faces in 80 MB).
pub const LOAD_BYTES_PER_OBJ_BYTE: u64 = 6;

/// The memory loading may take, checked against the size of each file before it is read, so that
/// a huge scene is refused before it is parsed (the limit on the whole run is checked after).
#[derive(Clone, Copy, Debug)]
pub struct LoadBudget {
    /// The limit in bytes (`--memory-limit`).
    pub limit: u64,
    /// What the files read so far are expected to take.
    used: u64,
}

impl LoadBudget {
    /// A budget of `limit` bytes.
    pub fn new(limit: u64) -> Self {
        Self { limit, used: 0 }
    }

    /// No limit (tests, built-in scenes).
    pub fn unlimited() -> Self {
        Self::new(u64::MAX)
    }

    /// Takes what reading `bytes` of `path` (a `what` file, `per_byte` bytes of memory per byte)
    /// needs, or says why it cannot.
    pub(crate) fn take(
        &mut self,
        path: &Path,
        what: &str,
        bytes: u64,
        per_byte: u64,
    ) -> Result<(), SceneError> {
        let need = self.used.saturating_add(bytes.saturating_mul(per_byte));
        if need > self.limit {
            let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
            return Err(SceneError::new(
                path,
                "file",
                format!(
                    "loading this {what} of {:.1} MB would take about {:.2} GiB, above the memory \
                     limit of {:.2} GiB (refused before parsing): raise --memory-limit or split \
                     the scene",
                    bytes as f64 / 1e6,
                    gib(need),
                    gib(self.limit)
                ),
            ));
        }
        self.used = need;
        Ok(())
    }
}

/// The size of a file in bytes (0 if it cannot be read: the reading then says why).
pub(crate) fn file_len(path: &Path) -> u64 {
    std::fs::metadata(path).map_or(0, |m| m.len())
}

/// Why `path` cannot be read as an input file, if it cannot: it does not exist, cannot be reached
/// (a symlink loop, a denied directory) or is not a regular file (a FIFO would block the load
/// forever, a device never end).
pub fn unreadable_input(path: &Path) -> Option<String> {
    match std::fs::metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Some("does not exist".into()),
        Err(e) => Some(format!("cannot be opened ({e})")),
        Ok(m) if m.is_file() => None,
        Ok(m) => Some(format!(
            "is {}, not a regular file",
            file_kind(&m.file_type())
        )),
    }
}

/// What kind of file a non-regular file is, for messages.
fn file_kind(kind: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if kind.is_fifo() {
            return "a FIFO";
        }
        if kind.is_char_device() {
            return "a character device";
        }
        if kind.is_block_device() {
            return "a block device";
        }
        if kind.is_socket() {
            return "a socket";
        }
    }
    if kind.is_dir() {
        "a directory"
    } else {
        "a special file"
    }
}

/// `bytes` without a leading UTF-8 byte-order mark (Windows exporters and editors write one before
/// OBJ, MTL and TOML text; it is not part of the first line).
pub(crate) fn without_bom(bytes: &[u8]) -> &[u8] {
    bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes)
}

/// A problem with a scene, located in its file.
#[derive(Debug, thiserror::Error)]
#[error("{}: {location}: {message}", file.display())]
pub struct SceneError {
    /// The file the problem is in.
    pub file: PathBuf,
    /// The field path (`camera.fov_y_deg`, `instance[3].rotation`) or `line N`.
    pub location: String,
    /// What is wrong.
    pub message: String,
}

impl SceneError {
    pub(crate) fn new(
        file: &Path,
        location: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self {
            file: file.to_path_buf(),
            location: location.into(),
            message: message.into(),
        }
    }
}

/// A triangle mesh in its local space.
#[derive(Clone, Debug, PartialEq)]
pub struct Mesh {
    /// The name instances refer to.
    pub name: String,
    /// Vertex positions, in `f32`: what the ray tracer's and the rasterizer's coverage tests see.
    pub positions: Vec<Vec3>,
    /// The vertex positions as parsed, in `f64`, when some are not exactly their `f32` in
    /// `positions` (an OBJ's decimals usually are not); empty when all are (glTF, built-in
    /// meshes, OBJs of `f32`-exact numbers). Both paths' depths are taken on these
    /// ([`Mesh::parsed_triangle_vertices`]), 24 bytes a vertex.
    pub parsed_positions: Vec<DVec3>,
    /// Triangles as vertex indices, in the OBJ's face order (after triangulation).
    pub triangles: Vec<[u32; 3]>,
    /// Base colour (linear RGB) of triangles without a colour of their own.
    pub color: Vec3,
    /// Per-triangle colours from the OBJ's materials (`Kd`), or empty.
    pub triangle_colors: Vec<Vec3>,
    /// Normals, texture coordinates and materials from the OBJ, for the lit ray tracer.
    pub surface: Surface,
}

/// The unnormalised face normal `(b − a) × (c − a)` of a triangle, in `f64` (its length is twice
/// the area): the one expression that the ray tracer's hits and the rasterizer's shading share.
#[inline(always)]
pub fn face_normal([a, b, c]: [DVec3; 3]) -> DVec3 {
    (b - a).cross(c - a)
}

/// The parameter `t = n·(v − o)/n·d` at which the ray `o + t·d` meets the plane through `vertex`
/// with normal `normal`, in `f64`: the one expression of both paths' depths.
#[inline(always)]
pub fn plane_hit(vertex: DVec3, normal: DVec3, origin: DVec3, direction: DVec3) -> f64 {
    normal.dot(vertex - origin) / normal.dot(direction)
}

/// A mesh's positions from `parsed` ones: `(positions, parsed_positions)` of [`Mesh`], each `f32`
/// the nearest to its parsed `f64`, and the parsed ones kept only if some differ from their `f32`.
/// (Of a decimal of at most 8 significant digits, or the shortest decimal of an `f32`, this is
/// the nearest `f32` to the decimal itself: that double rounding can only differ by landing
/// exactly halfway between two `f32`s, which needs 9 digits or more.)
pub(crate) fn positions_from_parsed(parsed: Vec<DVec3>) -> (Vec<Vec3>, Vec<DVec3>) {
    use rayon::prelude::*;
    let positions: Vec<Vec3> = parsed.par_iter().map(|p| p.as_vec3()).collect();
    let exact = (parsed.par_iter().zip(&positions)).all(|(p, q)| *p == q.as_dvec3());
    (positions, if exact { Vec::new() } else { parsed })
}

impl Mesh {
    /// The base colour of triangle `i`.
    pub fn triangle_color(&self, i: usize) -> Vec3 {
        self.triangle_colors.get(i).copied().unwrap_or(self.color)
    }

    /// The barycentric weights `(b1, b2)` of triangle `i`'s second and third corners at `p` (in
    /// instance space, on or near the triangle's plane): `p − a = b1 (b − a) + b2 (c − a)` for
    /// the projection of `p` on the plane, `b1 = ((p − a) × (c − a))·n/|n|²` and
    /// `b2 = ((b − a) × (p − a))·n/|n|²` with `n` the face normal.
    pub fn barycentrics_at(&self, i: usize, p: DVec3) -> Vec2 {
        let [a, b, c] = self.triangle_vertices(i).map(|v| v.as_dvec3());
        let n = face_normal([a, b, c]);
        let area2 = n.length_squared();
        let b1 = (p - a).cross(c - a).dot(n) / area2;
        let b2 = (b - a).cross(p - a).dot(n) / area2;
        Vec2::new(b1 as f32, b2 as f32)
    }

    /// The unnormalised normal `(b − a) × (c − a)` of triangle `i` (see [`face_normal`]).
    pub fn triangle_normal(&self, i: usize) -> DVec3 {
        face_normal(self.triangle_vertices(i).map(|v| v.as_dvec3()))
    }

    /// Whether triangle `i` has zero area (coincident or collinear vertices), decided exactly: the
    /// differences and products of `f32` coordinates are exact in `f64` up to one rounding that
    /// cannot turn a non-zero cross product into zero. Neither path draws such a triangle.
    pub fn is_degenerate(&self, i: usize) -> bool {
        self.triangle_normal(i) == DVec3::ZERO
    }

    /// The three vertices of triangle `i`.
    pub fn triangle_vertices(&self, i: usize) -> [Vec3; 3] {
        self.triangles[i].map(|v| self.positions[v as usize])
    }

    /// The three vertices of triangle `i` as parsed: from [`Mesh::parsed_positions`] if the mesh
    /// keeps them, else its `f32` positions (which then are the parsed ones).
    pub fn parsed_triangle_vertices(&self, i: usize) -> [DVec3; 3] {
        if self.parsed_positions.is_empty() {
            self.triangle_vertices(i).map(Vec3::as_dvec3)
        } else {
            self.triangles[i].map(|v| self.parsed_positions[v as usize])
        }
    }

    /// Local bounding box of the referenced vertices, `(min, max)`.
    pub fn bounds(&self) -> (DVec3, DVec3) {
        self.triangles.iter().flatten().fold(
            (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
            |(lo, hi), &v| {
                let p = self.positions[v as usize].as_dvec3();
                (lo.min(p), hi.max(p))
            },
        )
    }
}

/// One placed copy of a mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct Instance {
    /// Index into [`Scene::meshes`].
    pub mesh: usize,
    /// Where it sits in the world.
    pub transform: InstanceTransform,
    /// Colour override (linear RGB) for all of the mesh's triangles.
    pub color: Option<Vec3>,
    /// Mirror reflectance in [0, 1]: the share of its colour that is the reflection (`N d N`).
    pub reflectance: f32,
}

/// A loaded, validated scene.
#[derive(Clone, Debug)]
pub struct Scene {
    /// The camera, posed at the current frame.
    pub camera: Camera,
    /// The world bounds the camera was framed on, when it was placed by [`framing_camera`] (no
    /// `[camera]` in the file); kept so that a new resolution frames again without a pass over
    /// every vertex.
    pub framed_bounds: Option<(DVec3, DVec3)>,
    /// The meshes, each built into one BLAS.
    pub meshes: Vec<Mesh>,
    /// The instances placing the meshes, in the scene's order (`id.instance`).
    pub instances: Vec<Instance>,
    /// Key-frame tracks of the camera and instances; [`Scene::set_frame`] poses them.
    pub animation: Animation,
    /// Lights, environment and samples per pixel.
    pub lighting: Lighting,
    /// Recoverable problems, each reported once (renormalised quaternions, degenerate triangles).
    pub warnings: Vec<String>,
    /// Every file loading read (the scene, OBJs, MTLs, textures), so that no output replaces one.
    pub inputs: Vec<InputFile>,
}

/// A file a scene was read from, and what it is to the scene.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InputFile {
    /// The file.
    pub path: PathBuf,
    /// What the file is, for messages: `the scene`, `the OBJ of mesh 'teapot'` …
    pub role: String,
}

impl InputFile {
    pub(crate) fn new(path: &Path, role: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            role: role.into(),
        }
    }
}

impl Scene {
    /// Loads a scene file: TOML, or a bare `.obj` (framed by an automatic camera).
    pub fn load(path: &Path) -> Result<Self, SceneError> {
        Self::load_within(path, LoadBudget::unlimited())
    }

    /// [`Scene::load`], refusing before it is read any file whose loading would exceed `budget`.
    pub fn load_within(path: &Path, budget: LoadBudget) -> Result<Self, SceneError> {
        Self::load_with(path, budget, &gltf::GltfOptions::default())
    }

    /// [`Scene::load_within`], a glTF file read with `gltf` (`--camera`, `--fps`).
    pub fn load_with(
        path: &Path,
        mut budget: LoadBudget,
        gltf: &gltf::GltfOptions,
    ) -> Result<Self, SceneError> {
        let extension = path.extension().map(|e| e.to_ascii_lowercase());
        let is_obj = extension.as_ref().is_some_and(|e| e == "obj");
        let is_gltf = extension
            .as_ref()
            .is_some_and(|e| e == "gltf" || e == "glb");
        if let Some(problem) = unreadable_input(path) {
            return Err(SceneError::new(
                path,
                "file",
                format!("cannot read the scene: it {problem}"),
            ));
        }
        if is_gltf {
            budget.take(path, "glTF", file_len(path), LOAD_BYTES_PER_OBJ_BYTE)?;
            return gltf::load(path, gltf, &mut budget);
        }
        if is_obj {
            if gltf.camera != gltf::CameraChoice::First {
                return Err(SceneError::new(
                    path,
                    "--camera",
                    "picks a camera of a glTF scene; this scene is an OBJ",
                ));
            }
            budget.take(path, "OBJ", file_len(path), LOAD_BYTES_PER_OBJ_BYTE)?;
            return Self::from_obj(path, &mut budget);
        }
        // Reading takes the file twice over (bytes, then text); parsing is checked once it is known
        // whether the file splits into batches (spec::parse).
        budget.take(path, "TOML scene", file_len(path), 2)?;
        let text = std::fs::read(path)
            .map_err(|e| SceneError::new(path, "file", format!("cannot read the scene: {e}")))?;
        let text = String::from_utf8(without_bom(&text).to_vec()).map_err(|e| {
            SceneError::new(
                path,
                "file",
                format!(
                    "not UTF-8 text (byte {}): is this a TOML scene?",
                    e.utf8_error().valid_up_to()
                ),
            )
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        spec::parse(&text, path, base, budget, gltf)
    }

    /// Parses a TOML scene held in memory; errors name `file`, mesh paths are relative to `base`.
    pub fn from_toml(text: &str, file: &Path, base: &Path) -> Result<Self, SceneError> {
        spec::parse(
            text,
            file,
            base,
            LoadBudget::unlimited(),
            &gltf::GltfOptions::default(),
        )
    }

    /// The built-in default scene.
    pub fn default_scene() -> Result<Self, SceneError> {
        Self::from_toml(
            DEFAULT_SCENE,
            Path::new("<built-in default scene>"),
            Path::new("."),
        )
    }

    /// A bare OBJ: one instance at the origin, a camera framing its bounding box.
    fn from_obj(path: &Path, budget: &mut LoadBudget) -> Result<Self, SceneError> {
        let name = path
            .file_stem()
            .map_or("mesh".into(), |s| s.to_string_lossy().into_owned());
        let mut warnings = Vec::new();
        let mut inputs = vec![InputFile::new(path, "the scene (an OBJ)")];
        let mesh = obj::load(path, &name, &mut warnings, &mut inputs, budget)?;
        obj::check_mesh(&mesh, path, &name, &mut warnings)?;
        let instances = vec![Instance {
            mesh: 0,
            transform: InstanceTransform::default(),
            color: None,
            reflectance: 0.0,
        }];
        let meshes = vec![mesh];
        let bounds = world_bounds(&meshes, &instances);
        let camera = framing_camera(bounds, 640, 480);
        Ok(Self {
            camera,
            framed_bounds: Some(bounds),
            meshes,
            instances,
            animation: Animation::default(),
            lighting: Lighting::default(),
            warnings,
            inputs,
        })
    }

    /// Changes the image size; an automatic camera is placed again to frame the new aspect.
    pub fn set_resolution(&mut self, width: u32, height: u32) {
        self.camera = match self.framed_bounds {
            Some(bounds) => framing_camera(bounds, width, height),
            None => self.camera.with_resolution(width, height),
        };
    }

    /// This scene seen through the camera of `parts` (checked as a TOML `[camera]`; errors name
    /// `source`), at the same size: a still camera, whatever key frames the old one had. What
    /// `parts` leaves out (no `rotation` nor `look_at`, no `fov_y_deg`, no `theta_deg`) keeps
    /// this camera's value to the bit. Returns the camera's warnings too.
    pub fn with_camera(
        &self,
        source: &Path,
        parts: &CameraParts,
    ) -> Result<(Scene, Vec<String>), SceneError> {
        let current = &self.camera;
        let (width, height) = (current.width, current.height);
        let keeps_rotation = parts.rotation.is_none() && parts.look_at.is_none();
        let checked = CameraParts {
            rotation: match parts.rotation {
                None if keeps_rotation => Some(current.orientation.to_xyzw()),
                given => given,
            },
            ..parts.clone()
        };
        let (given, warnings) = camera_from_parts(source, &checked, width, height)?;
        let kept = |is_kept: bool, old: f64, new: f64| if is_kept { old } else { new };
        let camera = Camera::new(
            given.position,
            if keeps_rotation {
                current.orientation
            } else {
                given.orientation
            },
            kept(parts.fov_y_deg.is_none(), current.fov_y, given.fov_y),
            kept(parts.theta_deg.is_none(), current.theta, given.theta),
            width,
            height,
        );
        let mut scene = self.clone();
        scene.camera = camera;
        scene.framed_bounds = None;
        scene.animation.camera = None;
        Ok((scene, warnings))
    }

    /// Poses the camera and the instances that have key frames as they are at `frame`
    /// ([`Track::at`]: linear positions, slerped rotations; an affine instance's scale and inner
    /// rotation too, [`Track::shape_at`]); the rest stay as they are.
    pub fn set_frame(&mut self, frame: f64) {
        if let Some(track) = &self.animation.camera {
            let (position, rotation) = track.at(frame);
            let c = &self.camera;
            self.camera = Camera::new(position, rotation, c.fov_y, c.theta, c.width, c.height);
        }
        for (index, track) in &self.animation.instances {
            let transform = &mut self.instances[*index].transform;
            (transform.translation, transform.rotation) = track.at(frame);
            if let Some(shape) = track.shape_at(frame) {
                (transform.scale, transform.inner) = (shape.scale, Some(shape.inner));
            }
        }
        for deformation in &mut self.animation.deformations {
            deformation.set_frame(frame, &mut self.meshes[deformation.mesh]);
        }
    }

    /// What [`Scene::set_frame`] changes, exactly (`f64`s printed to round-trip): the camera, the
    /// animated instances' poses and the deformed meshes' (their morph target weights and joint
    /// matrices). Two frames with the same pose make the same image.
    pub fn pose(&self) -> String {
        let c = &self.camera;
        let mut pose = format!(
            "camera = {:?} {:?} {:?} {:?}\n",
            c.position, c.orientation, c.fov_y, c.theta
        );
        for (index, _) in &self.animation.instances {
            let t = &self.instances[*index].transform;
            pose += &format!("instance {index} = {:?} {:?}", t.translation, t.rotation);
            if let Some(inner) = t.inner {
                pose += &format!(" {:?} {:?}", t.scale, inner);
            }
            pose += "\n";
        }
        for deformation in &self.animation.deformations {
            pose += &format!("mesh {} = {:?}\n", deformation.mesh, deformation.pose());
        }
        pose
    }

    /// Total triangles over all instances (what the renderer sees).
    pub fn instanced_triangle_count(&self) -> usize {
        self.instances
            .iter()
            .map(|i| self.meshes[i.mesh].triangles.len())
            .sum()
    }

    /// The world-space bounding box of all instances, `(min, max)`.
    pub fn world_bounds(&self) -> (DVec3, DVec3) {
        world_bounds(&self.meshes, &self.instances)
    }
}

/// The world-space bounding box of all instances' referenced vertices, `(min, max)`.
pub fn world_bounds(meshes: &[Mesh], instances: &[Instance]) -> (DVec3, DVec3) {
    use rayon::prelude::*;
    let empty = || (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    let union = |(lo, hi): (DVec3, DVec3), (a, b): (DVec3, DVec3)| (lo.min(a), hi.max(b));
    // min and max are exact, so the parallel reduction is the same at any thread count.
    instances
        .iter()
        .map(|inst| {
            let mesh = &meshes[inst.mesh];
            mesh.triangles
                .par_iter()
                .fold(empty, |bounds, triangle| {
                    triangle.iter().fold(bounds, |(lo, hi), &v| {
                        let p = inst
                            .transform
                            .world_from_local_point(mesh.positions[v as usize].as_dvec3());
                        (lo.min(p), hi.max(p))
                    })
                })
                .reduce(empty, union)
        })
        .fold(empty(), union)
}

/// A camera that frames the scene's bounding box: it looks at the box centre from the front, a
/// little above and to the right, with a 45° vertical field of view, from the nearest distance at
/// which all eight corners are inside the image with a 5% margin.
pub fn framing_camera((lo, hi): (DVec3, DVec3), width: u32, height: u32) -> Camera {
    let fov_y = 45f64.to_radians();
    let (lo, hi) = if lo.x <= hi.x {
        (lo, hi)
    } else {
        (-DVec3::ONE, DVec3::ONE)
    };
    let centre = (lo + hi) / 2.0;
    let view = -DVec3::new(0.45, 0.35, 1.0).normalize();
    let orientation = crate::camera::look_at_orientation(DVec3::ZERO, view, DVec3::Y)
        .unwrap_or(crate::quat::Quaternion::IDENTITY);
    let oriented = Camera::new(DVec3::ZERO, orientation, fov_y, FRAC_PI_2, width, height);
    let tan_y = (fov_y / 2.0).tan() / 1.05;
    let tan_x = tan_y * oriented.aspect();
    let size = (hi - lo).length().max(1e-6);
    let distance = crate::transform::box_corners(lo, hi)
        .into_iter()
        .map(|corner| {
            let c = corner - centre;
            let along = c.dot(view);
            let needed_x = c.dot(oriented.right()).abs() / tan_x - along;
            let needed_y = c.dot(oriented.up()).abs() / tan_y - along;
            needed_x.max(needed_y).max(0.01 * size - along)
        })
        .fold(0.0, f64::max);
    Camera::new(
        centre - distance * view,
        orientation,
        fov_y,
        FRAC_PI_2,
        width,
        height,
    )
}

#[cfg(test)]
mod tests;
