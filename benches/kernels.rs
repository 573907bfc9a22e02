//! The hot kernels, one call each: the perspective sandwich and its inverse (one primary ray), the
//! instance ray transform, the ray set-up, the conservative CWBVH node test, the watertight
//! ray/triangle test, and a BLAS build.
//!
//! `cargo bench --bench kernels`; under `cargo test` each runs once as a smoke test.

use criterion::{criterion_group, criterion_main, Criterion};
use glam::{DVec3, Vec3A};
use obvhs::cwbvh::builder::build_cwbvh_from_tris;
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;
use quatrace::accel::kernels::{intersect_node, octant_inv4, PreparedRay};
use quatrace::accel::{Blas, BvhQuality};
use quatrace::camera::Camera;
use quatrace::quat::Quaternion;
use quatrace::scene::{builtin, Mesh};
use quatrace::transform::InstanceTransform;
use std::hint::black_box;

fn kernels(c: &mut Criterion) {
    let rotation = Quaternion::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 0.7);
    let camera = Camera::new(DVec3::new(0.0, 1.0, 5.0), rotation, 0.8, 1.2, 1920, 1080);
    let point = DVec3::new(0.3, -0.2, -1.5);
    c.bench_function("perspective_sandwich_forward", |b| {
        b.iter(|| camera.project(black_box(point)))
    });
    c.bench_function("perspective_sandwich_inverse_ray", |b| {
        b.iter(|| camera.ray_direction(black_box(960.5), black_box(540.5)))
    });
    let transform = InstanceTransform {
        translation: DVec3::new(1.0, 2.0, 3.0),
        rotation,
        scale: DVec3::new(0.7, 1.3, 0.9),
        mirror: None,
        inner: None,
    };
    let direction = camera.ray_direction(960.5, 540.5);
    c.bench_function("instance_ray_transform", |b| {
        b.iter(|| {
            (
                transform.local_from_world_point(black_box(camera.position)),
                transform.local_from_world_vector(black_box(direction)),
            )
        })
    });
    c.bench_function("ray_setup", |b| {
        b.iter(|| {
            PreparedRay::new(
                black_box(camera.position),
                black_box(direction),
                camera.near_mass(),
            )
        })
    });

    let (positions, triangles) = builtin::sphere(200, true);
    let tris: Vec<Triangle> = triangles
        .iter()
        .map(|t| {
            let [v0, v1, v2] = t.map(|i| Vec3A::from(positions[i as usize]));
            Triangle { v0, v1, v2 }
        })
        .collect();
    let bvh = build_cwbvh_from_tris(
        &tris,
        BvhBuildParams::very_fast_build(),
        &mut Default::default(),
    );
    let ray = PreparedRay::new(
        DVec3::new(0.1, 0.2, 3.0),
        DVec3::new(-0.03, -0.05, -1.0),
        1e-4,
    );
    let oct = octant_inv4(ray.ray.direction);
    c.bench_function("cwbvh_node_test", |b| {
        b.iter(|| intersect_node(black_box(&bvh.nodes[0]), &ray.ray, oct))
    });
    let triangle = [tris[0].v0, tris[0].v1, tris[0].v2];
    c.bench_function("watertight_triangle_test", |b| {
        b.iter(|| ray.intersect(black_box(&triangle), f32::INFINITY))
    });

    let mesh = Mesh {
        name: "sphere".into(),
        positions,
        parsed_positions: Vec::new(),
        triangles,
        color: glam::Vec3::ONE,
        triangle_colors: Vec::new(),
        surface: Default::default(),
    };
    let mut group = c.benchmark_group("blas_build_80k");
    group.sample_size(10);
    group.bench_function("very_fast", |b| {
        b.iter(|| Blas::build(&mesh, BvhQuality::Fast.settings()))
    });
    group.finish();
}

criterion_group!(benches, kernels);
criterion_main!(benches);
