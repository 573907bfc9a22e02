//! The project's proof of correctness: on every scene in `scenes/`, the ray tracer (inverse
//! sandwich) and the rasterizer (forward sandwich) agree within the default tolerances — relative
//! depth error ≤ 1e-5 over pixels both cover, and at most 1e-4 of the image covered by only one.

mod common;
use common::*;
use std::fs;

fn check(scene: &str, extra: &[&str]) -> (Option<i32>, serde_json::Value, String) {
    let dir = tempfile::tempdir().unwrap();
    let mut args = vec!["depth-check", scene, "--json", "r.json", "-q"];
    args.extend_from_slice(extra);
    let out = quatrace(dir.path(), &args);
    let report = fs::read(dir.path().join("r.json")).expect("the JSON report is written");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    (
        out.status.code(),
        serde_json::from_slice(&report).unwrap(),
        stdout,
    )
}

/// The two paths' depth maps of `scene`, each written by its own command and compared here: the
/// pixels both cover, each alone covers, and the largest relative depth error over the first.
fn compare_exrs(scene: &str) -> (u64, u64, u64, f64, usize) {
    let dir = tempfile::tempdir().unwrap();
    let [ray, raster] = ["render", "raster"].map(|command| {
        quatrace_ok(
            dir.path(),
            &[command, scene, "-q", "-o", "d.exr", "--channels", "A,Z"],
        );
        read_exr(&dir.path().join("d.exr"))
    });
    let (mut both, mut ray_only, mut raster_only, mut max_rel) = (0, 0, 0, 0.0f64);
    let pixels = ray.channel("A").iter().zip(raster.channel("A"));
    let depths = ray.channel("Z").iter().zip(raster.channel("Z"));
    for ((&a_ray, &a_raster), (&z_ray, &z_raster)) in pixels.zip(depths) {
        match (a_ray == 1.0, a_raster == 1.0) {
            (true, true) => {
                both += 1;
                let (z_ray, z_raster) = (f64::from(z_ray), f64::from(z_raster));
                max_rel = max_rel.max((z_ray - z_raster).abs() / z_ray.max(z_raster));
            }
            (true, false) => ray_only += 1,
            (false, true) => raster_only += 1,
            (false, false) => assert_eq!((z_ray, z_raster), (f32::INFINITY, f32::INFINITY)),
        }
    }
    (both, ray_only, raster_only, max_rel, ray.channel("A").len())
}

#[test]
fn every_scene_passes_the_depth_check_with_default_tolerances() {
    let scenes = scene_files();
    assert!(scenes.len() >= 16, "{} scenes", scenes.len());
    for path in scenes {
        let (code, report, stdout) = check(path.to_str().unwrap(), &[]);
        let name = path.file_name().unwrap().to_string_lossy();
        eprintln!(
            "{name}: both {} ray-only {} raster-only {} max-rel {:.3e} mean-rel {:.3e} max-abs {:.3e}",
            report["both"], report["ray_only"], report["raster_only"], report["max_rel_error"].as_f64().unwrap(),
            report["mean_rel_error"].as_f64().unwrap(), report["max_abs_error"].as_f64().unwrap()
        );
        assert_eq!(code, Some(0), "{name}:\n{stdout}");
        assert_eq!(report["pass"], true);
        assert!(
            report["max_rel_error"].as_f64().unwrap() <= 1e-5,
            "{name}: {report}"
        );
        assert!(
            report["mismatch_fraction"].as_f64().unwrap() <= 1e-4,
            "{name}: {report}"
        );
        assert!(
            report["both"].as_u64().unwrap() > 0,
            "{name}: nothing to compare"
        );
        // The verdict again, from the two EXR files themselves.
        let (both, ray_only, raster_only, max_rel, pixels) = compare_exrs(path.to_str().unwrap());
        assert_eq!(
            [both, ray_only, raster_only],
            ["both", "ray_only", "raster_only"].map(|k| report[k].as_u64().unwrap()),
            "{name}"
        );
        assert!(max_rel <= 1e-5, "{name}: max relative error {max_rel:e}");
        assert!(
            ((ray_only + raster_only) as f64) <= 1e-4 * pixels as f64,
            "{name}"
        );
        let reported = report["max_rel_error"].as_f64().unwrap();
        assert!(
            (max_rel - reported).abs() <= 1e-12 * reported,
            "{name}: {max_rel:e} vs {reported:e}"
        );
    }
}

/// The check can fail: with zero tolerances, the one-ulp depth differences of the rolled-camera
/// scene (measured: max 1.0e-7 at a single pixel, from rounding f64 depths to f32 on either side of
/// a tie) make it report a disagreement with exit code 3, naming the worst pixel.
#[test]
fn a_disagreement_exits_with_3() {
    let scene = scenes_dir().join("rolled_camera.toml");
    let (code, report, stdout) = check(
        scene.to_str().unwrap(),
        &["--rel-tol", "0", "--coverage-tol", "0"],
    );
    assert!(report["max_rel_error"].as_f64().unwrap() > 0.0, "{report}");
    assert_eq!(code, Some(3), "{stdout}");
    assert_eq!(report["pass"], false);
    assert!(report["worst_pixel"].is_array());
    assert!(
        stdout.contains("DISAGREE") && stdout.contains("worst pixel"),
        "{stdout}"
    );
}

#[test]
fn diff_exr_and_heatmap_are_written() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes_dir().join("eye_plane.toml");
    quatrace_ok(
        dir.path(),
        &[
            "depth-check",
            scene.to_str().unwrap(),
            "--diff",
            "d.exr",
            "--heatmap",
            "h.png",
            "-q",
            "--width",
            "64",
            "--height",
            "40",
        ],
    );
    let diff = read_exr(&dir.path().join("d.exr"));
    let names: Vec<&str> = diff.channels.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        ["diff.Z", "raster.A", "raster.Z", "ray.A", "ray.Z", "rel"]
    );
    assert_eq!(diff.channel("ray.A"), diff.channel("raster.A"));
    let png = fs::read(dir.path().join("h.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}
