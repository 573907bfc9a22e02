//! The AOV channels (normal, instance and primitive ids, distance) and the camera in the EXR header:
//! checked against the scene itself, loaded independently through the library.

mod common;
use common::*;
use glam::{DMat4, DVec3, DVec4};
use quatrace::film::NO_ID;
use quatrace::scene::{face_normal, Scene};
use std::path::Path;

const WIDTH: u32 = 120;
const HEIGHT: u32 = 80;

/// Renders (or rasterizes) `scene` at WIDTH × HEIGHT with `--aov distance` and reads it back.
fn image(command: &str, scene: &Path) -> Exr {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (WIDTH.to_string(), HEIGHT.to_string());
    quatrace_ok(
        dir.path(),
        &[
            command,
            scene.to_str().unwrap(),
            "-o",
            "o.exr",
            "-q",
            "--aov",
            "distance",
            "--width",
            &w,
            "--height",
            &h,
        ],
    );
    read_exr(&dir.path().join("o.exr"))
}

fn scene(path: &Path) -> Scene {
    let mut scene = Scene::load(path).unwrap();
    scene.set_resolution(WIDTH, HEIGHT);
    scene
}

/// The world-space vertices of triangle `primitive` of `instance`.
fn world_triangle(scene: &Scene, instance: u32, primitive: u32) -> [DVec3; 3] {
    let instance = &scene.instances[instance as usize];
    scene.meshes[instance.mesh]
        .triangle_vertices(primitive as usize)
        .map(|v| instance.transform.world_from_local_point(v.as_dvec3()))
}

/// A matrix stored for row vectors (Imath) as the column-vector matrix it is the transpose of.
fn column_vector_matrix(stored: [f32; 16]) -> DMat4 {
    DMat4::from_cols_array(&stored.map(f64::from))
}

#[test]
fn the_header_alone_unprojects_z_onto_the_hit_triangles() {
    for name in ["many_instances.toml", "rolled_camera.toml", "theta_20.toml"] {
        let path = scenes_dir().join(name);
        let exr = image("render", &path);
        let scene = scene(&path);
        let ndc_to_world = column_vector_matrix(exr.world_to_ndc.unwrap()).inverse();
        let (z, instance, primitive) = (
            exr.channel("Z"),
            exr.id("id.instance"),
            exr.id("id.primitive"),
        );
        let mut checked = 0;
        for j in 0..HEIGHT {
            for i in 0..WIDTH {
                let k = (j * WIDTH + i) as usize;
                if !z[k].is_finite() {
                    assert_eq!((instance[k], primitive[k]), (NO_ID, NO_ID), "{name}");
                    continue;
                }
                let ndc = DVec4::new(
                    (f64::from(i) + 0.5) / f64::from(WIDTH),
                    (f64::from(j) + 0.5) / f64::from(HEIGHT),
                    1.0 / f64::from(z[k]),
                    1.0,
                );
                let h = ndc_to_world * ndc;
                let point = h.truncate() / h.w;
                let [a, b, c] = world_triangle(&scene, instance[k], primitive[k]);
                let normal = face_normal([a, b, c]).normalize();
                let distance = (point - scene.camera.position).length();
                // The matrices are 32-bit floats: ~1e-6 relative, scaled by the conditioning.
                assert!(
                    (point - a).dot(normal).abs() <= 1e-4 * distance,
                    "{name} ({i}, {j}): {point} is {} off the triangle's plane",
                    (point - a).dot(normal)
                );
                checked += 1;
            }
        }
        assert!(checked > 500, "{name}: {checked} pixels checked");
    }
}

/// The `quatrace.camera` attribute is the scene's camera, exactly, as TOML in the scene syntax.
#[test]
fn the_header_holds_the_exact_camera_as_toml() {
    let path = scenes_dir().join("rolled_camera.toml");
    let exr = image("render", &path);
    let camera = scene(&path).camera;
    let toml = header_camera(&exr);
    assert_eq!(floats(&toml, "position"), camera.position.to_array());
    let q = camera.orientation;
    assert_eq!(
        floats(&toml, "rotation"),
        [q.vector.x, q.vector.y, q.vector.z, q.mass]
    );
    assert_eq!(
        toml["fov_y_deg"].as_float(),
        Some(camera.fov_y.to_degrees())
    );
    assert_eq!(
        toml["theta_deg"].as_float(),
        Some(camera.theta.to_degrees())
    );
    assert_eq!(toml["width"].as_integer(), Some(i64::from(WIDTH)));
    assert!(toml["depth"].as_str().unwrap().contains("planar"));
    assert!(toml["miss"].as_str().unwrap().contains("4294967295"));
    // worldToCamera's z is the planar depth: the eye maps to the origin, E + N to (0, 0, 1).
    let world_to_camera = column_vector_matrix(exr.world_to_camera.unwrap());
    let eye = world_to_camera * camera.position.extend(1.0);
    let ahead = world_to_camera * (camera.position + camera.view_normal()).extend(1.0);
    assert!(eye.truncate().length() < 1e-5, "{eye}");
    assert!((ahead.truncate() - DVec3::Z).length() < 1e-5, "{ahead}");
}

/// N is the unit, outward (by the mesh's winding) world normal of the hit triangle, distance is ‖P − E‖ with
/// P on the pixel-centre ray at planar depth Z, and both are the same on the rasterizer's image.
#[test]
fn normals_and_distances_belong_to_the_hit_triangle_in_both_paths() {
    let path = scenes_dir().join("many_instances.toml");
    let scene = scene(&path);
    let camera = &scene.camera;
    for command in ["render", "raster"] {
        let exr = image(command, &path);
        let normal = ["N.X", "N.Y", "N.Z"].map(|c| exr.channel(c));
        let (z, distance) = (exr.channel("Z"), exr.channel("distance"));
        let (instance, primitive) = (exr.id("id.instance"), exr.id("id.primitive"));
        let mut covered = 0;
        for j in 0..HEIGHT {
            for i in 0..WIDTH {
                let k = (j * WIDTH + i) as usize;
                let n = DVec3::new(
                    f64::from(normal[0][k]),
                    f64::from(normal[1][k]),
                    f64::from(normal[2][k]),
                );
                if !z[k].is_finite() {
                    assert_eq!(n, DVec3::ZERO, "{command} ({i}, {j})");
                    assert_eq!(distance[k], f32::INFINITY);
                    continue;
                }
                covered += 1;
                // A mirroring instance flips the world triangle's winding, not its outside.
                let transform = &scene.instances[instance[k] as usize].transform;
                let scale = transform.scale;
                let reflections = if transform.mirror.is_some() {
                    -1.0
                } else {
                    1.0
                };
                let handedness = (scale.x * scale.y * scale.z).signum() * reflections;
                let triangle = world_triangle(&scene, instance[k], primitive[k]);
                let expected = handedness * face_normal(triangle).normalize();
                assert!(
                    (n - expected).length() < 1e-5,
                    "{command} ({i}, {j}): {n} vs {expected}"
                );
                let direction = camera.pixel_ray_direction(i, j);
                let depth_along_ray = f64::from(z[k]) / direction.dot(camera.view_normal());
                let expected_distance = depth_along_ray * direction.length();
                assert!(
                    (f64::from(distance[k]) - expected_distance).abs() <= 1e-5 * expected_distance,
                    "{command} ({i}, {j}): distance {} vs {expected_distance}",
                    distance[k]
                );
            }
        }
        assert!(covered > 1000, "{command}: {covered} covered pixels");
    }
}

/// A mirrored (negatively scaled) sphere keeps outward normals: N points away from its centre.
#[test]
fn a_negatively_scaled_instance_keeps_outward_normals() {
    let dir = tempfile::tempdir().unwrap();
    let toml = "[camera]\nposition = [0, 0, 6]\n[[mesh]]\nname = \"s\"\nbuiltin = \"sphere\"\n\
                [[instance]]\nmesh = \"s\"\ntranslation = [-1.2, 0, 0]\nscale = [-1, 1, 1]\n\
                [[instance]]\nmesh = \"s\"\ntranslation = [1.2, 0, 0]\n";
    std::fs::write(dir.path().join("s.toml"), toml).unwrap();
    let exr = image("render", &dir.path().join("s.toml"));
    let scene = scene(&dir.path().join("s.toml"));
    let ndc_to_world = column_vector_matrix(exr.world_to_ndc.unwrap()).inverse();
    let normal = ["N.X", "N.Y", "N.Z"].map(|c| exr.channel(c));
    let (z, instance) = (exr.channel("Z"), exr.id("id.instance"));
    let mut seen = [0, 0];
    for k in (0..z.len()).filter(|&k| z[k].is_finite()) {
        let (i, j) = (k as u32 % WIDTH, k as u32 / WIDTH);
        let h = ndc_to_world
            * DVec4::new(
                (f64::from(i) + 0.5) / f64::from(WIDTH),
                (f64::from(j) + 0.5) / f64::from(HEIGHT),
                1.0 / f64::from(z[k]),
                1.0,
            );
        let centre = scene.instances[instance[k] as usize].transform.translation;
        let n = DVec3::new(
            f64::from(normal[0][k]),
            f64::from(normal[1][k]),
            f64::from(normal[2][k]),
        );
        assert!(
            n.dot(h.truncate() / h.w - centre) > 0.0,
            "instance {} at ({i}, {j})",
            instance[k]
        );
        seen[instance[k] as usize] += 1;
    }
    assert!(seen.iter().all(|&n| n > 200), "{seen:?}");
}

/// `mirror = [1, 0, 0]` (the reflection sandwich M p M in the plane ⊥ X) is the scale (−1, 1, 1):
/// the two scenes write the same bytes, normals and ids included.
#[test]
fn a_mirrored_instance_is_its_negative_scale() {
    let dir = tempfile::tempdir().unwrap();
    let scene = |placement: &str| {
        format!(
            "[camera]\nposition = [0, 1, 6]\nlook_at = [0, 0, 0]\n[[mesh]]\nname = \"t\"\nbuiltin = \"torus\"\n\
             [[instance]]\nmesh = \"t\"\naxis = [1, 2, 0]\nangle_deg = 50\n{placement}\n"
        )
    };
    let mut files = Vec::new();
    for (name, placement) in [
        ("mirrored", "scale = [1, 0.5, 1.5]\nmirror = [1, 0, 0]"),
        ("scaled", "scale = [-1, 0.5, 1.5]"),
    ] {
        std::fs::write(dir.path().join(format!("{name}.toml")), scene(placement)).unwrap();
        let out = format!("{name}.exr");
        quatrace_ok(
            dir.path(),
            &[
                "render",
                &format!("{name}.toml"),
                "-o",
                &out,
                "-q",
                "--width",
                "96",
                "--height",
                "64",
            ],
        );
        files.push(without_image_hash(
            std::fs::read(dir.path().join(out)).unwrap(),
        ));
    }
    assert_eq!(files[0], files[1]);
}
