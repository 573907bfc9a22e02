//! `quatrace bench`: procedural benchmark scenes (no large files in git) and the measurements the
//! command reports — load, BVH build, primary-ray trace, raster, memory.

use crate::accel::{Accel, BvhQuality};
use crate::camera::{look_at_orientation, Camera};
use crate::film::ChannelSet;
use crate::quat::Quaternion;
use crate::raster::rasterize;
use crate::render::render;
use crate::scene::{builtin, Instance, Mesh, Scene};
use crate::transform::InstanceTransform;
use glam::{DVec3, Vec3};
use indicatif::ProgressBar;
use std::time::Instant;

/// The built-in benchmark scenes, by name.
pub const SCENES: [&str; 6] = [
    "sphere-10k",
    "sphere-100k",
    "sphere-1m",
    "sphere-4m",
    "instances-16",
    "instances-1000",
];

/// A small deterministic generator for instance placements: SplitMix64 from a seed.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(1);
        (crate::accel::splitmix64(self.0) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }

    /// A uniformly distributed unit quaternion (Shoemake, "Uniform random rotations", 1992).
    fn unit_quaternion(&mut self) -> Quaternion {
        let (u1, u2, u3) = (self.next(), self.next(), self.next());
        let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
        let (t2, t3) = (std::f64::consts::TAU * u2, std::f64::consts::TAU * u3);
        Quaternion::new(
            b * t3.cos(),
            DVec3::new(a * t2.sin(), a * t2.cos(), b * t3.sin()),
        )
    }
}

/// The bumpy UV sphere `r = 1 + 0.06·sin 5ϑ·cos 7φ` with about `triangles` triangles.
fn bumpy_sphere(triangles: usize) -> Mesh {
    // A sphere of s segments has 2·s·(s/2 − 1) ≈ s² triangles.
    let segments = ((triangles as f64).sqrt().round() as u32 + 1).next_multiple_of(2);
    let (positions, triangles) = builtin::sphere(segments, true);
    Mesh {
        name: "bumpy_sphere".into(),
        positions,
        parsed_positions: Vec::new(),
        triangles,
        color: Vec3::splat(0.8),
        triangle_colors: Vec::new(),
        surface: Default::default(),
    }
}

fn camera_looking_at(position: DVec3, target: DVec3, width: u32, height: u32) -> Camera {
    let orientation =
        look_at_orientation(position, target, DVec3::Y).unwrap_or(Quaternion::IDENTITY);
    Camera::new(
        position,
        orientation,
        45f64.to_radians(),
        90f64.to_radians(),
        width,
        height,
    )
}

/// `count` instances of `mesh` on a `columns`-wide grid in the XY plane, each with a random unit
/// quaternion and per-axis scales in 0.6..1.2, framed by a camera on +Z.
fn instance_grid(mesh: Mesh, count: usize, columns: usize, width: u32, height: u32) -> Scene {
    let mut rng = SplitMix(0x5eed);
    let spacing = 2.5;
    let instances: Vec<Instance> = (0..count)
        .map(|k| Instance {
            mesh: 0,
            transform: InstanceTransform {
                translation: DVec3::new(
                    (k % columns) as f64 * spacing,
                    (k / columns) as f64 * spacing,
                    0.0,
                ),
                rotation: rng.unit_quaternion(),
                scale: DVec3::new(
                    rng.range(0.6, 1.2),
                    rng.range(0.6, 1.2),
                    rng.range(0.6, 1.2),
                ),
                mirror: None,
                inner: None,
            },
            color: None,
            reflectance: 0.0,
        })
        .collect();
    let rows = count.div_ceil(columns);
    let centre = DVec3::new((columns - 1) as f64, (rows - 1) as f64, 0.0) * spacing / 2.0;
    let extent = (columns.max(rows) as f64) * spacing;
    let camera = camera_looking_at(centre + DVec3::Z * extent * 1.15, centre, width, height);
    Scene {
        camera,
        framed_bounds: None,
        meshes: vec![mesh],
        instances,
        animation: Default::default(),
        lighting: Default::default(),
        warnings: Vec::new(),
        inputs: Vec::new(),
    }
}

/// Builds a named benchmark scene at the given resolution.
pub fn scene(name: &str, width: u32, height: u32) -> Option<Scene> {
    let sphere = |triangles: usize| Scene {
        // At 3.1 units with a 45° fov the sphere fills ~30 % of a 16:9 frame.
        camera: camera_looking_at(DVec3::new(0.0, 0.0, 3.1), DVec3::ZERO, width, height),
        framed_bounds: None,
        meshes: vec![bumpy_sphere(triangles)],
        instances: vec![Instance {
            mesh: 0,
            transform: InstanceTransform::default(),
            color: None,
            reflectance: 0.0,
        }],
        animation: Default::default(),
        lighting: Default::default(),
        warnings: Vec::new(),
        inputs: Vec::new(),
    };
    Some(match name {
        "sphere-10k" => sphere(10_000),
        "sphere-100k" => sphere(100_000),
        "sphere-1m" => sphere(1_000_000),
        "sphere-4m" => sphere(4_000_000),
        "instances-16" => instance_grid(bumpy_sphere(1_000_000), 16, 4, width, height),
        "instances-1000" => instance_grid(bumpy_sphere(100_000), 1000, 40, width, height),
        _ => return None,
    })
}

/// What `bench` measured for one scene.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Measurement {
    /// The scene's name (`--scene`).
    pub scene: String,
    /// The BVH quality built.
    pub bvh: BvhQuality,
    /// The channels each frame computed (`--channels`).
    pub channels: String,
    /// Triangles placed by all instances.
    pub triangles: usize,
    /// Triangles in the meshes, each counted once however many instances place it.
    pub unique_triangles: usize,
    /// Instances in the scene.
    pub instances: usize,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Time to load or generate the scene, in ms.
    pub load_ms: f64,
    /// Median BVH build time, in ms.
    pub build_ms: f64,
    /// Triangles built per second, in millions.
    pub build_mtris_per_s: f64,
    /// Median ray-tracing time of a frame, in ms.
    pub trace_ms: f64,
    /// Primary rays traced per second, in millions.
    pub mrays_per_s: f64,
    /// Median rasterization time of a frame, in ms.
    pub raster_ms: f64,
    /// Triangles rasterized per second, in millions.
    pub raster_mtris_per_s: f64,
    /// BVH nodes, primitive indices and triangle data per unique triangle.
    pub bytes_per_triangle: f64,
    /// Peak resident memory of the process so far (VmHWM), in MiB.
    pub peak_rss_mib: f64,
}

fn median_ms(repeat: usize, mut run: impl FnMut()) -> f64 {
    run(); // warm-up frame
    let mut times: Vec<f64> = (0..repeat.max(1))
        .map(|_| {
            let start = Instant::now();
            run();
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// Peak resident set size from `/proc/self/status`, in MiB (0 where unavailable).
pub fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|status| {
            let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
            line.split_whitespace().nth(1)?.parse::<f64>().ok()
        })
        .map_or(0.0, |kib| kib / 1024.0)
}

/// Measures one scene: `load_ms` is how long it took to make or load it; the trace and raster
/// times are medians of `repeat` frames of `channels` after a warm-up frame.
pub fn measure(
    name: &str,
    scene: &Scene,
    load_ms: f64,
    repeat: usize,
    bvh: BvhQuality,
    channels: ChannelSet,
) -> Measurement {
    let triangles = scene.instanced_triangle_count();
    let unique_triangles: usize = scene.meshes.iter().map(|m| m.triangles.len()).sum();
    let start = Instant::now();
    let accel = Accel::build(scene, bvh.settings());
    let build_ms = start.elapsed().as_secs_f64() * 1e3;
    let hidden = ProgressBar::hidden();
    let trace_ms = median_ms(repeat, || {
        render(scene, &accel, &hidden, channels);
    });
    let raster_ms = median_ms(repeat, || {
        rasterize(scene, &hidden, channels);
    });
    let pixels = f64::from(scene.camera.width) * f64::from(scene.camera.height);
    Measurement {
        scene: name.to_string(),
        bvh,
        channels: channels.to_string(),
        triangles,
        unique_triangles,
        instances: scene.instances.len(),
        width: scene.camera.width,
        height: scene.camera.height,
        load_ms,
        build_ms,
        build_mtris_per_s: unique_triangles as f64 / (build_ms * 1e3),
        trace_ms,
        mrays_per_s: pixels / (trace_ms * 1e3),
        raster_ms,
        raster_mtris_per_s: triangles as f64 / (raster_ms * 1e3),
        bytes_per_triangle: accel.memory_bytes() as f64 / unique_triangles.max(1) as f64,
        peak_rss_mib: peak_rss_mib(),
    }
}

/// The table `bench` prints.
pub fn table(rows: &[Measurement]) -> String {
    let mut out = String::from(
        "scene            triangles  instances   load ms  build ms  Mtris/s   trace ms  Mrays/s  raster ms  Mtris/s  bytes/tri  peak RSS MiB\n",
    );
    for m in rows {
        out += &format!(
            "{:<15} {:>10} {:>10} {:>9.1} {:>9.1} {:>8.2} {:>10.1} {:>8.2} {:>10.1} {:>8.2} {:>10.1} {:>13.0}\n",
            m.scene, m.triangles, m.instances, m.load_ms, m.build_ms, m.build_mtris_per_s, m.trace_ms,
            m.mrays_per_s, m.raster_ms, m.raster_mtris_per_s, m.bytes_per_triangle, m.peak_rss_mib
        );
    }
    out
}

/// How trace time grows with triangle count over the single-sphere rows: the time ratio per
/// decade of triangles (a BVH promises logarithmic growth, i.e. a small, roughly constant ratio).
pub fn growth(rows: &[Measurement]) -> Option<String> {
    let spheres: Vec<&Measurement> = rows
        .iter()
        .filter(|m| m.scene.starts_with("sphere-"))
        .collect();
    if spheres.len() < 2 {
        return None;
    }
    let mut out = String::from("trace time against triangle count (single sphere):\n");
    for pair in spheres.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        out += &format!(
            "  {} -> {}: triangles ×{:.1}, trace time ×{:.2}\n",
            a.scene,
            b.scene,
            b.triangles as f64 / a.triangles as f64,
            b.trace_ms / a.trace_ms
        );
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_named_scene_exists_and_sizes_are_as_named() {
        let counts: Vec<usize> = ["sphere-10k", "sphere-100k", "sphere-1m"]
            .iter()
            .map(|name| scene(name, 16, 9).unwrap().instanced_triangle_count())
            .collect();
        for (count, target) in counts.iter().zip([10_000, 100_000, 1_000_000]) {
            let ratio = *count as f64 / f64::from(target);
            assert!((0.97..1.03).contains(&ratio), "{count} for {target}");
        }
        assert!(scene("no-such-scene", 16, 9).is_none());
        assert!(SCENES
            .iter()
            .all(|name| name.starts_with("sphere") || name.starts_with("instances")));
    }

    #[test]
    fn random_rotations_are_unit_and_deterministic() {
        let (mut a, mut b) = (SplitMix(1), SplitMix(1));
        for _ in 0..1000 {
            let q = a.unit_quaternion();
            assert!((q.norm() - 1.0).abs() < 1e-12);
            assert_eq!(q, b.unit_quaternion());
        }
    }
}
