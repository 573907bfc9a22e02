//! The inversion modifier on whole scenes: a plane at distance h from the centre Q becomes the
//! sphere of diameter r²/h through Q, and its rendered depth is that sphere's to within the
//! tessellation tolerance; both paths agree on the inverted scenes.

mod common;
use common::*;
use glam::DVec3;
use indicatif::ProgressBar;
use quatrace::accel::{Accel, BvhQuality};
use quatrace::film::{Channel, ChannelSet};
use quatrace::scene::Scene;

/// The square [-1, 1]² (y = 0) inverted about Q = (0, 0.25, 0) with r = 0.5, within `tolerance`.
fn plane_scene(tolerance: f64) -> String {
    format!(
        "[camera]\nposition = [0.3, 0.9, 2.2]\nlook_at = [0.0, -0.25, 0.0]\nfov_y_deg = 35.0\n\
         [image]\nwidth = 240\nheight = 180\n\
         [[mesh]]\nname = \"square\"\nbuiltin = \"plane\"\n\
         [[instance]]\nmesh = \"square\"\n\
         inversion = {{ center = [0.0, 0.25, 0.0], radius = 0.5, tolerance = {tolerance:?} }}\n"
    )
}

/// The first hit of the ray `e + t·d` on the sphere, if any.
fn sphere_hit(e: DVec3, d: DVec3, center: DVec3, radius: f64) -> Option<DVec3> {
    let (a, oc) = (d.length_squared(), e - center);
    let (b, c) = (oc.dot(d), oc.length_squared() - radius * radius);
    let discriminant = b * b - a * c;
    (discriminant >= 0.0).then(|| e + d * ((-b - discriminant.sqrt()) / a))
}

#[test]
fn an_inverted_plane_renders_as_the_sphere_through_the_centre() {
    let (q, r, h) = (DVec3::new(0.0, 0.25, 0.0), 0.5, 0.25);
    let (center, radius) = (q - DVec3::Y * (r * r / (2.0 * h)), r * r / (2.0 * h));
    for tolerance in [1e-2, 1e-3, 1e-4] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("plane.toml");
        std::fs::write(&path, plane_scene(tolerance)).unwrap();
        let scene = Scene::load(&path).unwrap();
        let accel = Accel::build(&scene, BvhQuality::Fast.settings());
        let depths = ChannelSet::of(&[Channel::A, Channel::Z]);
        let film = quatrace::render::render(&scene, &accel, &ProgressBar::hidden(), depths);
        let camera = &scene.camera;
        let (mut compared, mut worst) = (0, 0.0f64);
        for j in 0..camera.height {
            for i in 0..camera.width {
                let d = camera.pixel_ray_direction(i, j);
                let z = film.z[(j * camera.width + i) as usize];
                let exact = sphere_hit(camera.position, d, center, radius);
                let Some(p) = exact else {
                    // The chords lie inside the sphere: a ray that misses it misses them.
                    assert_eq!(z, f32::INFINITY, "pixel ({i}, {j}) hit outside the sphere");
                    continue;
                };
                let cosine = ((p - center).normalize().dot(-d.normalize())).abs();
                // The hole at Q is the image of the plane beyond the square; grazing rays may
                // pass between chord and arc.
                if p.distance(q) < 0.3 || cosine < 0.3 {
                    continue;
                }
                assert!(z.is_finite(), "pixel ({i}, {j}) missed the inverted plane");
                let exact_z = (p - camera.position).dot(camera.view_normal());
                let error = (f64::from(z) - exact_z).abs() * cosine;
                worst = worst.max(error);
                // The surface lies within the tolerance of the sphere, measured along its normal
                // (a face's middle strays a little more than its edges: 2×).
                assert!(
                    error <= 2.0 * tolerance,
                    "ε {tolerance}: ({i}, {j}) off by {error}"
                );
                compared += 1;
            }
        }
        assert!(compared > 5000, "only {compared} pixels compared");
        println!("tolerance {tolerance}: worst normal error {worst:.2e} over {compared} pixels");
    }
}

#[test]
fn both_paths_agree_on_inverted_meshes() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("plane.toml"), plane_scene(1e-3)).unwrap();
    let inversion = scenes_dir().join("inversion.toml");
    for scene in [dir.path().join("plane.toml"), inversion] {
        let said = quatrace_ok(
            dir.path(),
            &[
                "depth-check",
                scene.to_str().unwrap(),
                "--width",
                "320",
                "--height",
                "180",
            ],
        );
        assert!(!said.contains("panicked"), "{said}");
    }
}
