//! The BVH against brute force, under every obvhs preset, and the watertightness of the test.

use super::*;
use crate::camera::Camera;
use crate::quat::Quaternion;
use crate::scene::{framing_camera, world_bounds, Instance, Mesh};
use glam::Vec3;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng};
use rand::RngExt;

fn mesh(name: &str, (positions, triangles): (Vec<Vec3>, Vec<[u32; 3]>)) -> Mesh {
    Mesh {
        name: name.into(),
        positions,
        parsed_positions: Vec::new(),
        triangles,
        color: Vec3::ONE,
        triangle_colors: vec![],
        surface: Default::default(),
    }
}

fn sphere_mesh(segments: u32) -> Mesh {
    mesh("sphere", crate::scene::builtin::sphere(segments, false))
}

/// A scene of one mesh placed once, untransformed.
fn one_instance_scene(mesh: Mesh) -> Scene {
    let instance = Instance {
        mesh: 0,
        transform: InstanceTransform::default(),
        color: None,
        reflectance: 0.0,
    };
    scene_of(vec![mesh], vec![instance])
}

fn scene_of(meshes: Vec<Mesh>, instances: Vec<Instance>) -> Scene {
    let bounds = world_bounds(&meshes, &instances);
    Scene {
        camera: framing_camera(bounds, 64, 48),
        framed_bounds: Some(bounds),
        meshes,
        instances,
        animation: Default::default(),
        lighting: Default::default(),
        warnings: vec![],
        inputs: vec![],
    }
}

fn random_unit_quaternion(rng: &mut TestRng) -> Quaternion {
    loop {
        let q = Quaternion::new(
            rng.random_range(-1.0..1.0),
            DVec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ),
        );
        if q.norm() > 0.1 {
            return q.normalized().unwrap();
        }
    }
}

/// `n` rotated, non-uniformly scaled (some negatively, some mirrored) instances of two meshes on a
/// jittered grid.
fn many_instances(n: usize, rng: &mut TestRng) -> Scene {
    let meshes = vec![sphere_mesh(16), mesh("cube", crate::scene::builtin::cube())];
    let side = (n as f64).sqrt().ceil() as usize;
    let instances = (0..n)
        .map(|i| Instance {
            mesh: i % 2,
            transform: InstanceTransform {
                translation: DVec3::new(
                    (i % side) as f64 * 2.5 + rng.random_range(-0.5..0.5),
                    rng.random_range(-1.0..1.0),
                    (i / side) as f64 * 2.5 + rng.random_range(-0.5..0.5),
                ),
                rotation: random_unit_quaternion(rng),
                scale: DVec3::new(
                    rng.random_range(0.4..1.3),
                    rng.random_range(0.4..1.3) * if i % 7 == 3 { -1.0 } else { 1.0 },
                    rng.random_range(0.4..1.3),
                ),
                // Some are mirrored by the reflection sandwich first, in a random plane.
                mirror: (i % 5 == 1).then(|| random_unit_quaternion(rng).vector.normalize()),
                // Some are affine: an inner rotation before the scale (a shear).
                inner: (i % 3 == 2).then(|| random_unit_quaternion(rng)),
            },
            color: None,
            reflectance: 0.0,
        })
        .collect();
    scene_of(meshes, instances)
}

/// Random rays: half from the scene's camera through random raster points, half from random
/// points inside the scene's bounds in random directions.
fn random_rays(scene: &Scene, count: usize, rng: &mut TestRng) -> Vec<WorldRay> {
    let (lo, hi) = scene.world_bounds();
    let camera = &scene.camera;
    (0..count)
        .map(|k| {
            if k % 2 == 0 {
                let px = rng.random_range(0.0..f64::from(camera.width));
                let py = rng.random_range(0.0..f64::from(camera.height));
                WorldRay::from_camera(camera, camera.ray_direction(px, py))
            } else {
                let pick =
                    |l: f64, h: f64, rng: &mut TestRng| l + (h - l) * rng.random_range(0.0..1.0);
                let origin = DVec3::new(
                    pick(lo.x, hi.x, rng),
                    pick(lo.y, hi.y, rng),
                    pick(lo.z, hi.z, rng),
                );
                let direction = DVec3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
                WorldRay::secondary(origin, direction)
            }
        })
        .collect()
}

const PRESETS: [(&str, BvhBuildParams); 4] = [
    ("fastest", BvhBuildParams::fastest_build()),
    ("very_fast", BvhBuildParams::very_fast_build()),
    ("medium", BvhBuildParams::medium_build()),
    ("slow", BvhBuildParams::slow_build()),
];

fn rng() -> TestRng {
    TestRng::deterministic_rng(RngAlgorithm::ChaCha)
}

fn assert_bvh_equals_brute_force(scene: &Scene, rays: &[WorldRay]) {
    let reference = Accel::build(scene, BvhQuality::Fast.settings());
    let expected: Vec<Option<Hit>> = rays
        .iter()
        .map(|r| reference.intersect_brute_force(r))
        .collect();
    let hits = expected.iter().filter(|h| h.is_some()).count();
    assert!(
        hits > rays.len() / 10,
        "the rays must mostly hit something ({hits} of {})",
        rays.len()
    );
    for (name, params) in PRESETS {
        for collapse in [Collapse::LargestChild, Collapse::SurfaceArea] {
            let accel = Accel::build(scene, BuildSettings { params, collapse });
            for (ray, want) in rays.iter().zip(&expected) {
                assert_eq!(
                    accel.intersect(ray),
                    *want,
                    "preset {name}, {collapse:?}, ray {ray:?}"
                );
            }
        }
    }
}

#[test]
fn bvh_equals_brute_force_on_many_rotated_scaled_instances() {
    let mut rng = rng();
    let scene = many_instances(150, &mut rng);
    let rays = random_rays(&scene, 3000, &mut rng);
    assert_bvh_equals_brute_force(&scene, &rays);
}

/// Regression: obvhs's own `ray_traverse_tlas_blas` skipped instances sharing a TLAS leaf (8 of 16
/// found). Every one of 16 instances in a row must be found by a ray aimed at its centre.
#[test]
fn every_instance_of_a_tlas_leaf_is_found() {
    let meshes = vec![sphere_mesh(12)];
    let instances = (0..16)
        .map(|i| Instance {
            mesh: 0,
            transform: InstanceTransform {
                translation: DVec3::new(f64::from(i) * 3.0, 0.0, 0.0),
                ..Default::default()
            },
            color: None,
            reflectance: 0.0,
        })
        .collect();
    let scene = scene_of(meshes, instances);
    let accel = Accel::build(&scene, BvhQuality::Fast.settings());
    for i in 0..16u32 {
        let ray = WorldRay::secondary(DVec3::new(f64::from(i) * 3.0, 0.0, 10.0), DVec3::NEG_Z);
        assert_eq!(accel.intersect(&ray).map(|h| h.instance), Some(i));
    }
}

#[test]
fn hit_reports_t_barycentrics_and_obj_order() {
    // One triangle in the z = -2 plane, behind a degenerate one that must be skipped.
    let tri = mesh(
        "tri",
        (
            vec![
                Vec3::new(-1.0, -1.0, -2.0),
                Vec3::new(1.0, -1.0, -2.0),
                Vec3::new(-1.0, 1.0, -2.0),
                Vec3::ZERO,
            ],
            vec![[3, 3, 3], [0, 1, 2]],
        ),
    );
    let scene = one_instance_scene(tri);
    let accel = Accel::build(&scene, BvhQuality::Fast.settings());
    let hit = accel
        .intersect(&WorldRay::secondary(
            DVec3::new(-0.5, -0.5, 0.0),
            DVec3::new(0.0, 0.0, -0.5),
        ))
        .unwrap();
    assert_eq!(
        (hit.instance, hit.primitive, hit.t, hit.mass),
        (0, 1, 4.0, 4.0)
    );
    assert!((hit.barycentrics - Vec2::new(0.25, 0.25)).length() < 1e-6);
}

/// Watertightness: rays aimed exactly at the vertices and edge midpoints of a closed mesh (where a
/// non-watertight test lets rays slip between triangles) all hit it, from outside and inside.
#[test]
fn rays_through_shared_vertices_and_edges_never_leak() {
    let sphere = sphere_mesh(64);
    let targets: Vec<DVec3> = sphere
        .triangles
        .iter()
        .flat_map(|t| {
            let [a, b, c] = t.map(|v| sphere.positions[v as usize].as_dvec3());
            [a, (a + b) / 2.0, (b + c) / 2.0, (c + a) / 2.0]
        })
        .collect();
    let mut rng = rng();
    let transform = InstanceTransform {
        translation: DVec3::new(0.3, -0.2, 0.1),
        rotation: random_unit_quaternion(&mut rng),
        scale: DVec3::new(1.5, 0.7, 1.1),
        mirror: None,
        inner: None,
    };
    let instances = vec![Instance {
        mesh: 0,
        transform,
        color: None,
        reflectance: 0.0,
    }];
    let scene = scene_of(vec![sphere], instances);
    let accel = Accel::build(&scene, BvhQuality::Fast.settings());
    let eyes = [
        DVec3::new(0.2, 0.1, -0.1),
        DVec3::new(3.0, 4.0, 5.0),
        DVec3::new(-6.0, 0.5, 0.0),
    ];
    for eye in eyes {
        let mut missed = 0;
        let local_eye = transform.local_from_world_point(eye);
        // From outside, only points the eye faces: a ray grazing the silhouette may rightly miss.
        let entering = |t: &&DVec3| t.normalize().dot((local_eye - **t).normalize()) > 0.2;
        for &target in targets.iter().filter(entering) {
            let world = transform.world_from_local_point(target);
            let ray = WorldRay::secondary(eye, world - eye);
            missed += usize::from(accel.intersect(&ray).is_none());
        }
        assert_eq!(missed, 0, "rays from {eye} slipped through the closed mesh");
    }
}

/// A camera inside a closed, instanced mesh sees it in every pixel.
#[test]
fn camera_inside_closed_mesh_covers_every_pixel() {
    let cube = mesh("cube", crate::scene::builtin::cube());
    let transform = InstanceTransform {
        rotation: Quaternion::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 0.7),
        scale: DVec3::new(2.0, 3.0, 4.0),
        ..Default::default()
    };
    let scene = scene_of(
        vec![cube],
        vec![Instance {
            mesh: 0,
            transform,
            color: None,
            reflectance: 0.0,
        }],
    );
    let accel = Accel::build(&scene, BvhQuality::Fast.settings());
    let camera = Camera::new(
        DVec3::new(0.1, 0.2, 0.3),
        Quaternion::IDENTITY,
        2.5,
        0.9,
        101,
        77,
    );
    for j in 0..camera.height {
        for i in 0..camera.width {
            let ray = WorldRay::from_camera(&camera, camera.pixel_ray_direction(i, j));
            assert!(accel.intersect(&ray).is_some(), "pixel ({i}, {j}) leaked");
        }
    }
}

#[test]
fn empty_scene_misses_everything() {
    let scene = scene_of(vec![], vec![]);
    let accel = Accel::build(&scene, BvhQuality::Fast.settings());
    assert_eq!(
        accel.intersect(&WorldRay::secondary(DVec3::ZERO, DVec3::X)),
        None
    );
}

/// Thousands of overlapping, nearly identical triangles build a BVH deeper than obvhs's fixed
/// 32-entry traversal stack (and than our inline stack): traversal must still equal brute force.
/// Exact duplicates are left out and counted.
#[test]
fn deep_bvh_of_overlapping_triangles_is_traversed_fully() {
    let mut rng = rng();
    let mut positions = Vec::new();
    for _ in 0..80_000 {
        let mut jitter = || {
            Vec3::new(
                rng.random_range(-2e-7..2e-7),
                rng.random_range(-2e-7..2e-7),
                rng.random_range(-2e-7..2e-7),
            )
        };
        positions.extend([
            Vec3::ZERO + jitter(),
            Vec3::X + jitter(),
            Vec3::Y + jitter(),
        ]);
    }
    let mut triangles: Vec<[u32; 3]> = (0..80_000u32)
        .map(|i| [3 * i, 3 * i + 1, 3 * i + 2])
        .collect();
    triangles.extend((0..500).map(|_| [0, 1, 2]));
    let overlapping = mesh("overlapping", (positions, triangles));
    let scene = one_instance_scene(overlapping);
    // obvhs's surface-area collapse builds the deeper tree here (the largest-child collapse: 34).
    let settings = BuildSettings {
        params: BvhBuildParams::very_fast_build(),
        collapse: Collapse::SurfaceArea,
    };
    let accel = Accel::build(&scene, settings);
    let depth = cwbvh_depth(&accel.blases[0].bvh);
    assert!(
        depth > 48,
        "the test needs a BVH deeper than the inline stack, got {depth}"
    );
    assert_eq!(accel.blases[0].duplicates, 500);
    let rays: Vec<WorldRay> = (0..200)
        .map(|k| {
            WorldRay::secondary(
                DVec3::new(0.3 + f64::from(k) * 1e-3, 0.3, 2.0),
                DVec3::new(
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.05..0.05),
                    -1.0,
                ),
            )
        })
        .collect();
    for ray in &rays {
        assert_eq!(accel.intersect(ray), accel.intersect_brute_force(ray));
    }
}

/// Depth (in levels) of a CwBvh, counting the root as 1.
fn cwbvh_depth(bvh: &CwBvh) -> usize {
    let mut deepest = 0;
    let mut stack = if bvh.nodes.is_empty() {
        vec![]
    } else {
        vec![(0usize, 1usize)]
    };
    while let Some((index, depth)) = stack.pop() {
        deepest = deepest.max(depth);
        let node = &bvh.nodes[index];
        stack.extend(
            (0..8)
                .filter(|&child| node.imask & (1 << child) != 0)
                .map(|child| (node.child_node_index(child) as usize, depth + 1)),
        );
    }
    deepest
}

#[test]
fn axis_parallel_rays_hit_boxes_they_start_inside() {
    let cube = mesh("cube", crate::scene::builtin::cube());
    let scene = one_instance_scene(cube);
    let accel = Accel::build(&scene, BvhQuality::Fast.settings());
    for direction in [
        DVec3::X,
        DVec3::NEG_X,
        DVec3::Y,
        DVec3::NEG_Y,
        DVec3::Z,
        DVec3::NEG_Z,
    ] {
        let hit = accel
            .intersect(&WorldRay::secondary(DVec3::ZERO, direction))
            .unwrap();
        assert_eq!(hit.t, 1.0, "direction {direction}");
    }
}

proptest! {
    #![proptest_config(Config { cases: 64, ..Config::default() })]
    /// The watertight test agrees with an exact (f64) computation for rays that hit well inside,
    /// not grazing.
    #[test]
    fn watertight_test_matches_exact_hit(
        a in (-5.0..5.0f32, -5.0..5.0f32, -5.0..5.0f32),
        b in (-5.0..5.0f32, -5.0..5.0f32, -5.0..5.0f32),
        c in (-5.0..5.0f32, -5.0..5.0f32, -5.0..5.0f32),
        w in (0.05..0.9f64, 0.05..0.9f64),
        origin in (-9.0..9.0f64, -9.0..9.0f64, -9.0..9.0f64),
    ) {
        let tri = [Vec3A::new(a.0, a.1, a.2), Vec3A::new(b.0, b.1, b.2), Vec3A::new(c.0, c.1, c.2)];
        let (b1, b2) = (w.0 * 0.5, w.1 * 0.5);
        let [pa, pb, pc] = tri.map(|v| v.as_dvec3());
        prop_assume!((pb - pa).cross(pc - pa).length() > 1e-2);
        let target = pa * (1.0 - b1 - b2) + pb * b1 + pc * b2;
        let origin = DVec3::new(origin.0, origin.1, origin.2);
        prop_assume!((target - origin).length() > 0.5);
        // Not grazing: the f32 test's barycentrics lose precision as 1/cos(incidence) (a ray at
        // cos 3e-4 missed the 1e-3 bound in one CI run).
        let normal = (pb - pa).cross(pc - pa).normalize();
        prop_assume!(normal.dot((target - origin).normalize()).abs() > 1e-2);
        let ray = PreparedRay::new(origin, (target - origin) * 0.5, 1e-4);
        let (t, bary) = ray.intersect(&tri, f32::INFINITY).expect("hit inside the triangle");
        prop_assert!((f64::from(t) - 2.0).abs() < 1e-3, "t = {t}");
        prop_assert!((bary.as_dvec2() - glam::DVec2::new(b1, b2)).length() < 1e-3);
    }
}

/// Coherent packets give exactly the single-ray hits, on every scene in `scenes/` and on the
/// random-instance scene, with tiles of odd sizes at the image border.
#[test]
fn packets_equal_single_rays_on_every_scene() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let mut scenes: Vec<Scene> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .map(|p| Scene::load(&p).unwrap())
        .collect();
    scenes.push(many_instances(150, &mut rng()));
    for mut scene in scenes {
        scene.set_resolution(157, 93);
        assert_packets_equal_single_rays(&scene);
    }
}

/// Every pixel's packet hit is the single-ray hit of its centre ray, each pixel given once.
fn assert_packets_equal_single_rays(scene: &Scene) {
    let accel = Accel::build(scene, BvhQuality::Fast.settings());
    let camera = &scene.camera;
    let mut compared = 0;
    for tile in crate::film::tiles(crate::film::Tile::full(camera.width, camera.height)) {
        let mut pixels = Vec::new();
        accel.trace_primary(camera, tile, |hits| {
            let mut any = false;
            for (i, j, packet_hit) in hits.iter() {
                let ray = WorldRay::from_camera(camera, camera.pixel_ray_direction(i, j));
                assert_eq!(
                    packet_hit.copied(),
                    accel.intersect(&ray),
                    "pixel ({i}, {j})"
                );
                compared += usize::from(packet_hit.is_some());
                any |= packet_hit.is_some();
                pixels.push((i, j));
            }
            assert_eq!(hits.any(), any);
        });
        pixels.sort_by_key(|&(i, j)| (j, i));
        assert!(pixels.into_iter().eq(tile.pixels()), "each pixel once");
    }
    assert!(compared > 0);
}

/// A mesh baked 10⁶ from the origin is tested in its own frame: the shift is exact (each stored
/// vertex plus the shift is the mesh's vertex), and the BVH under every preset, the brute force
/// and the packets agree on it.
#[test]
fn a_far_baked_mesh_is_tested_exactly_in_its_own_frame() {
    let (positions, triangles) = crate::scene::builtin::sphere(24, false);
    let far = DVec3::new(1e6, 1e6, -1e6);
    let baked = (positions.iter())
        .map(|p| (far + 48.0 * p.as_dvec3()).as_vec3())
        .collect();
    let scene = one_instance_scene(mesh("far", (baked, triangles)));
    let accel = Accel::build(&scene, BvhQuality::Fast.settings());
    let blas = &accel.blases[0];
    let shift = blas.frame.shift;
    assert!((shift - far).abs().max_element() < 1.0, "{shift}");
    for (triangle, &id) in blas.triangles.iter().zip(&blas.triangle_ids) {
        let mesh = scene.meshes[0].triangle_vertices(id as usize);
        let unshifted = triangle.map(|v| v.as_dvec3() + shift);
        assert_eq!(unshifted, mesh.map(|v| v.as_dvec3()));
    }
    assert_bvh_equals_brute_force(&scene, &random_rays(&scene, 2000, &mut rng()));
    assert_packets_equal_single_rays(&scene);
}

/// An axis is shifted only where every coordinate minus the shift is exact in `f32`: 2²⁴ steps of
/// the finest coordinate's grid at most.
#[test]
fn frames_shift_only_the_axes_they_can_shift_exactly() {
    let sixteenth = 1.0 / 16.0;
    let lo = DVec3::new(1e6 - 48.0, 1.0, -3e6);
    let hi = DVec3::new(1e6 + 48.0, 1e6, -1e6);
    let grid = DVec3::new(sixteenth, f64::from(f32::EPSILON), 0.125);
    let frame = Frame::of((lo, hi), grid);
    assert_eq!(frame.shift, DVec3::new(1e6, 0.0, -2e6));
    // The shift is an f32: the middle 2 + 2⁻²³ of 1 and 3 + 2⁻²² is on their grid, but the f32s
    // there are 2⁻²² apart.
    let span = (DVec3::ONE, DVec3::splat(3.0 + 2f64.powi(-22)));
    let fine = Frame::of(span, DVec3::splat(2f64.powi(-23)));
    assert_eq!(fine.shift, DVec3::splat(2.0 + 2f64.powi(-22)));
    assert_eq!(fine.shift.as_vec3().as_dvec3(), fine.shift);
    assert_eq!(frame.centre, (lo + hi) / 2.0 - frame.shift);
    // 2²⁴ steps either side is the limit.
    let reach = sixteenth * f64::from(1u32 << 24);
    let offset = DVec3::splat(1e6);
    let shifted = Frame::of((offset - reach, offset + reach), DVec3::splat(sixteenth));
    assert_eq!(shifted.shift, offset);
    let beyond = Frame::of(
        (offset - reach - 1.0, offset + reach),
        DVec3::splat(sixteenth),
    );
    assert_eq!(beyond.shift, DVec3::ZERO);
}

/// Regression: a ray direction component of −0.0 (the centre column of an odd-width image, or a
/// 180° rotation of an instance) made the box test swap near and far planes and cull every box,
/// so the single-ray traversal missed what brute force and the packets found.
#[test]
fn negative_zero_direction_components_do_not_cull() {
    let cube = mesh("cube", crate::scene::builtin::cube());
    let flipped = InstanceTransform {
        translation: DVec3::new(0.3, 0.2, -4.0),
        rotation: Quaternion::from_axis_angle(DVec3::Z, std::f64::consts::PI),
        scale: DVec3::new(0.5, 0.8, 0.5),
        mirror: None,
        inner: None,
    };
    let scene = scene_of(
        vec![cube],
        vec![Instance {
            mesh: 0,
            transform: flipped,
            color: None,
            reflectance: 0.0,
        }],
    );
    let accel = Accel::build(&scene, BvhQuality::Fast.settings());
    for direction in [
        DVec3::new(-0.0, -0.0, -1.0),
        DVec3::new(0.0, -0.0, -1.0),
        DVec3::new(-0.0, 0.01, -1.0),
    ] {
        let ray = WorldRay::secondary(DVec3::new(0.3, 0.2, 0.0), direction);
        let hit = accel.intersect(&ray);
        assert!(hit.is_some(), "direction {direction:?}");
        assert_eq!(hit, accel.intersect_brute_force(&ray));
    }
}

/// Thousands of distinct triangles with one identical bounding box (obvhs's PLOC would tie on
/// every merge and go quadratic) are built on tie-broken boxes and refitted: hits equal brute force.
#[test]
fn triangles_sharing_one_bounding_box_build_a_valid_bvh() {
    let mut rng = rng();
    let mut positions = Vec::new();
    for _ in 0..3000 {
        let (r, q): (f32, f32) = (rng.random_range(0.0..1.0), rng.random_range(0.0..1.0));
        positions.extend([Vec3::ZERO, Vec3::new(1.0, r, 0.0), Vec3::new(q, 1.0, 1.0)]);
    }
    let triangles: Vec<[u32; 3]> = (0..3000u32)
        .map(|i| [3 * i, 3 * i + 1, 3 * i + 2])
        .collect();
    let tied = mesh("tied", (positions, triangles));
    let scene = one_instance_scene(tied);
    let accel = Accel::build(&scene, BvhQuality::Fast.settings());
    let boxes: Vec<Aabb> = accel.blases[0]
        .triangles
        .iter()
        .map(|&[v0, v1, v2]| Triangle { v0, v1, v2 }.aabb())
        .collect();
    assert!(PrimitiveBoxes::of(&boxes).largest_tie() > MAX_TIED_BOXES);
    let rays = random_rays(&scene, 400, &mut rng);
    let hits = rays
        .iter()
        .filter(|r| accel.intersect_brute_force(r).is_some())
        .count();
    assert!(hits > 100, "{hits} of the rays hit");
    for ray in &rays {
        assert_eq!(accel.intersect(ray), accel.intersect_brute_force(ray));
    }
}

/// The same for the TLAS: thousands of instances placed identically (and a few elsewhere).
#[test]
fn identically_placed_instances_build_a_valid_tlas() {
    let mut rng = rng();
    let cube = mesh("cube", crate::scene::builtin::cube());
    let instances = (0..2000)
        .map(|i| Instance {
            mesh: 0,
            transform: InstanceTransform {
                translation: if i % 500 == 7 {
                    DVec3::new(3.0, 0.0, 0.0)
                } else {
                    DVec3::ZERO
                },
                ..Default::default()
            },
            color: None,
            reflectance: 0.0,
        })
        .collect();
    let scene = scene_of(vec![cube], instances);
    let accel = Accel::build(&scene, BvhQuality::Fast.settings());
    let rays = random_rays(&scene, 200, &mut rng);
    for ray in &rays {
        assert_eq!(accel.intersect(ray), accel.intersect_brute_force(ray));
    }
}

/// Any-hit agrees with closest-hit: a ray is occluded up to `t_max` exactly when its closest hit
/// (brute force, no BVH) lies within it — for limits before, at and after that hit.
#[test]
fn occlusion_agrees_with_the_closest_hit() {
    let mut rng = rng();
    let scene = many_instances(30, &mut rng);
    let accel = Accel::build(&scene, BvhQuality::Fast.settings());
    let (mut occluded, mut clear) = (0, 0);
    for ray in random_rays(&scene, 3000, &mut rng) {
        let closest = accel.intersect_brute_force(&ray);
        let limits = match closest {
            Some(hit) => vec![hit.t * 0.5, hit.t, hit.t * 2.0],
            None => vec![1.0, f32::INFINITY],
        };
        for t_max in limits {
            let expected = closest.is_some_and(|h| h.t <= t_max);
            assert_eq!(
                accel.occluded(&ray, t_max),
                expected,
                "{ray:?} up to {t_max}"
            );
            if expected {
                occluded += 1;
            } else {
                clear += 1;
            }
        }
    }
    assert!(
        occluded > 500 && clear > 500,
        "{occluded} occluded, {clear} clear"
    );
}
