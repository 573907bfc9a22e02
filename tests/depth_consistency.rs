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

#[test]
fn every_scene_passes_the_depth_check_with_default_tolerances() {
    let mut scenes: Vec<_> = fs::read_dir(scenes_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    scenes.sort();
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
