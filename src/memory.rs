//! Memory budget: what a command will need, estimated from the resolution and the triangle counts
//! before the big allocations, and the limit it is checked against.

use crate::scene::{Key, Scene, Texture};
use std::collections::HashSet;
use std::fmt;

const GIB: f64 = (1u64 << 30) as f64;

/// Bytes per pixel of one film: eleven 4-byte channels (colour, coverage, depth, normal, ids,
/// distance) plus the tile buffers and preview in flight.
const FILM_BYTES_PER_PIXEL: u64 = 48;
/// Peak bytes per mesh triangle while its BVH is built and kept (obvhs's build arrays, the wide
/// BVH, the leaf-ordered triangles; about 330 measured on the 1M-triangle sphere).
const BVH_BYTES_PER_TRIANGLE: u64 = 400;
/// Bytes per instance in the top-level BVH and the per-instance tables.
const BVH_BYTES_PER_INSTANCE: u64 = 512;
/// Bytes the rasterizer may keep per instanced triangle: a 96-byte screen triangle (or two, when
/// clipping splits it) and its bin references.
const RASTER_BYTES_PER_TRIANGLE: u64 = 208;

/// Which image paths a command runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Paths {
    /// The ray tracer will run (its BVH is counted).
    pub ray_trace: bool,
    /// The rasterizer will run (its screen triangles are counted).
    pub rasterize: bool,
}

/// The estimate, part by part, in bytes.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    /// What needs the memory, and how many bytes.
    pub parts: Vec<(&'static str, u64)>,
}

impl Estimate {
    /// All the parts' bytes.
    pub fn total(&self) -> u64 {
        self.parts.iter().map(|(_, bytes)| bytes).sum()
    }
}

impl fmt::Display for Estimate {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        let parts: Vec<String> = self
            .parts
            .iter()
            .filter(|(_, bytes)| *bytes > 0)
            .map(|(what, bytes)| format!("{what} {}", gib(*bytes)))
            .collect();
        write!(f, "about {} ({})", gib(self.total()), parts.join(", "))
    }
}

/// `bytes` in GiB, for messages.
fn gib(bytes: u64) -> String {
    format!("{:.2} GiB", bytes as f64 / GIB)
}

/// A limit given in GiB (as `--memory-limit` takes it), in bytes.
pub fn bytes_from_gib(gib: f64) -> u64 {
    (gib * GIB) as u64
}

/// What rendering `scene` with `paths` needs at most: the loaded meshes, textures and key frames,
/// each path's working set, and one film of the whole frame per path plus one for a comparison's
/// difference image.
pub fn estimate(scene: &Scene, paths: Paths) -> Estimate {
    let pixels = u64::from(scene.camera.width) * u64::from(scene.camera.height);
    estimate_window(scene, paths, pixels)
}

/// [`estimate`] for films of `pixels` each: those of a `--crop` or `--tile` window, not the
/// frame's.
pub fn estimate_window(scene: &Scene, paths: Paths, pixels: u64) -> Estimate {
    let mesh_triangles: u64 = scene.meshes.iter().map(|m| m.triangles.len() as u64).sum();
    let meshes: u64 = scene
        .meshes
        .iter()
        .map(|m| {
            let f32_triples = m.positions.len() + m.triangles.len() + m.triangle_colors.len();
            (12 * f32_triples + 24 * m.parsed_positions.len()) as u64
        })
        .sum();
    let instanced = scene.instanced_triangle_count() as u64;
    let instances = scene.instances.len() as u64;
    // One film per path; comparing two adds the difference image.
    let films = match (paths.ray_trace, paths.rasterize) {
        (true, true) => 3,
        (false, false) => 0,
        _ => 1,
    };
    let bvh = mesh_triangles.saturating_mul(BVH_BYTES_PER_TRIANGLE)
        + instances.saturating_mul(BVH_BYTES_PER_INSTANCE);
    Estimate {
        parts: vec![
            ("meshes", meshes),
            ("textures", texture_bytes(scene)),
            ("animation", animation_bytes(scene)),
            ("BVH", if paths.ray_trace { bvh } else { 0 }),
            (
                "raster triangles",
                if paths.rasterize {
                    instanced.saturating_mul(RASTER_BYTES_PER_TRIANGLE)
                } else {
                    0
                },
            ),
            ("images", pixels * FILM_BYTES_PER_PIXEL * films),
        ],
    }
}

/// The texels of every texture the meshes' materials show, each once (clones share their texels).
fn texture_bytes(scene: &Scene) -> u64 {
    let mut seen = HashSet::new();
    (scene.meshes.iter())
        .flat_map(|mesh| &mesh.surface.materials)
        .filter_map(|material| material.diffuse_texture.as_deref())
        .filter(|texture| seen.insert(texture.texels().as_ptr()))
        .map(Texture::bytes)
        .sum()
}

/// The key frames of the camera's and the instances' tracks.
fn animation_bytes(scene: &Scene) -> u64 {
    (scene.animation.key_count() * std::mem::size_of::<Key>()) as u64
}

/// The default limit: three quarters of the machine's physical memory (`MemTotal` in
/// `/proc/meminfo`), or 16 GiB where that cannot be read.
pub fn default_limit() -> u64 {
    physical_memory().map_or(16 << 30, |total| total / 4 * 3)
}

fn physical_memory() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// Refuses an estimate above `limit` bytes, saying what it is made of.
pub fn check(estimate: &Estimate, limit: u64) -> Result<(), String> {
    if estimate.total() <= limit {
        return Ok(());
    }
    Err(format!(
        "this would need {estimate}, above the memory limit of {}: lower --width/--height, \
         simplify the scene, or raise --memory-limit",
        gib(limit)
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn default_scene(width: u32, height: u32) -> Scene {
        let mut scene = Scene::default_scene().unwrap();
        scene.set_resolution(width, height);
        scene
    }

    const RAY: Paths = Paths {
        ray_trace: true,
        rasterize: false,
    };

    #[test]
    fn check_refuses_above_the_limit_and_names_the_parts() {
        let estimate = estimate(&default_scene(2000, 1000), RAY);
        assert_eq!(check(&estimate, estimate.total()), Ok(()));
        let message = check(&estimate, estimate.total() - 1).unwrap_err();
        assert!(message.contains("images 0.09 GiB"), "{message}");
        assert!(message.contains("--memory-limit"), "{message}");
    }

    /// The meshes' part counts 24 bytes more for each position a mesh keeps as parsed.
    #[test]
    fn positions_kept_as_parsed_are_counted() {
        let meshes = |scene: &Scene| estimate(scene, RAY).parts[0];
        let mut scene = default_scene(64, 48);
        let before = meshes(&scene);
        let mesh = &mut scene.meshes[0];
        mesh.parsed_positions = mesh.positions.iter().map(|p| p.as_dvec3()).collect();
        let kept = mesh.parsed_positions.len() as u64;
        assert_eq!(meshes(&scene), ("meshes", before.1 + 24 * kept));
    }

    #[test]
    fn the_default_limit_is_below_physical_memory() {
        let limit = default_limit();
        assert!(limit >= 1 << 30);
        if let Some(total) = physical_memory() {
            assert!(limit < total && limit > total / 2, "{limit} of {total}");
        }
    }
}
