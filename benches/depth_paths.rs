//! The two depth paths side by side on the ~1M-triangle bumpy sphere at 1920×1080: the ray tracer's
//! primary-ray pass (throughput in rays = pixels; also the all-miss frame, the film and packet
//! floor) and the rasterizer (throughput in triangles).
//!
//! `cargo bench --bench depth_paths`; under `cargo test` each runs once as a smoke test.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use indicatif::ProgressBar;
use quatrace::accel::Accel;
use quatrace::accel::BvhQuality;
use quatrace::film::{Channel, ChannelSet};
use quatrace::scene::Scene;
use std::path::Path;

const SPHERE_1M: &str = r#"
[camera]
position = [0.0, 0.0, 3.1]
fov_y_deg = 45.0
[image]
width = 1920
height = 1080
[[mesh]]
name = "sphere"
builtin = "sphere"
segments = 1000
bumpy = true
[[instance]]
mesh = "sphere"
"#;

fn depth_paths(c: &mut Criterion) {
    let scene = Scene::from_toml(SPHERE_1M, Path::new("sphere_1m"), Path::new(".")).unwrap();
    let triangles = scene.instanced_triangle_count() as u64;
    let pixels = u64::from(scene.camera.width) * u64::from(scene.camera.height);
    let mut group = c.benchmark_group("sphere_1m_1080p");
    group.sample_size(10);
    group.throughput(Throughput::Elements(triangles));
    group.bench_function("bvh_build_very_fast", |b| {
        b.iter(|| Accel::build(&scene, BvhQuality::Fast.settings()))
    });
    group.bench_function("raster_frame", |b| {
        b.iter(|| quatrace::raster::rasterize(&scene, &ProgressBar::hidden(), ChannelSet::DEFAULT))
    });
    let accel = Accel::build(&scene, BvhQuality::Fast.settings());
    group.throughput(Throughput::Elements(pixels));
    for (name, channels) in [
        ("trace_frame", ChannelSet::DEFAULT),
        ("trace_frame_depth_only", ChannelSet::of(&[Channel::Z])),
    ] {
        group.bench_function(name, |b| {
            b.iter(|| quatrace::render::render(&scene, &accel, &ProgressBar::hidden(), channels))
        });
    }
    // The floor: a frame in which every ray misses (the sphere behind the camera), depth only.
    let behind_toml = SPHERE_1M.replace("[0.0, 0.0, 3.1]", "[0.0, 0.0, -3.1]");
    let behind = Scene::from_toml(&behind_toml, Path::new("behind"), Path::new(".")).unwrap();
    group.bench_function("trace_frame_all_miss_depth_only", |b| {
        b.iter(|| {
            quatrace::render::render(
                &behind,
                &accel,
                &ProgressBar::hidden(),
                ChannelSet::of(&[Channel::Z]),
            )
        })
    });
    group.finish();
}

criterion_group!(benches, depth_paths);
criterion_main!(benches);
