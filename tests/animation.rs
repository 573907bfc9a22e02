//! Key-frame animation through the CLI: `--frames A..B` writes one numbered file per frame,
//! `--frame N` poses the scene at N, and the poses are the keys' linear and slerp interpolation.

mod common;
use common::*;
use std::fs;

const SIZE: [&str; 4] = ["--width", "96", "--height", "54"];

/// The `position` and `rotation` of the camera in an EXR's `quatrace.camera` header.
fn camera_pose(path: &std::path::Path) -> (Vec<f64>, Vec<f64>) {
    let camera = header_camera(&read_exr(path));
    (floats(&camera, "position"), floats(&camera, "rotation"))
}

#[test]
fn frames_render_numbered_files_and_frame_n_matches_them() {
    // As the issue writes it, in a directory without `out/`, which is made.
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes_dir().join("orbit.toml");
    let scene = scene.to_str().unwrap();
    let mut args = vec![
        "render",
        scene,
        "-o",
        "out/anim.exr",
        "--png",
        "out/anim.png",
        "-q",
    ];
    args.extend(SIZE);
    args.extend(["--frames", "0..3"]);
    quatrace_ok(dir.path(), &args);
    let frames: Vec<Vec<u8>> = (0..=3)
        .map(|f| {
            assert!(dir.path().join(format!("out/anim_{f:04}.png")).is_file());
            fs::read(dir.path().join(format!("out/anim_{f:04}.exr"))).unwrap()
        })
        .collect();
    assert!(!dir.path().join("out/anim.exr").exists());
    for pair in frames.windows(2) {
        assert_ne!(pair[0], pair[1], "the camera moves from frame to frame");
    }
    let mut args = vec!["render", scene, "-o", "two.exr", "-q", "--frame", "2"];
    args.extend(SIZE);
    quatrace_ok(dir.path(), &args);
    assert_eq!(fs::read(dir.path().join("two.exr")).unwrap(), frames[2]);

    // Frame 2 is a key; frame 1 lies halfway between the keys at 0 and 2: the position is their
    // mean and the rotation the slerp midpoint, i.e. the normalised sum of the two unit keys.
    let (key0, q0) = camera_pose(&dir.path().join("out/anim_0000.exr"));
    let (key2, q2) = camera_pose(&dir.path().join("out/anim_0002.exr"));
    let (mid, q1) = camera_pose(&dir.path().join("out/anim_0001.exr"));
    assert_eq!(key2, [4.25, 3.2, 7.361216]);
    for k in 0..3 {
        assert!(
            (mid[k] - (key0[k] + key2[k]) / 2.0).abs() < 1e-15,
            "{mid:?}"
        );
    }
    let sum: Vec<f64> = q0.iter().zip(&q2).map(|(a, b)| a + b).collect();
    let norm = sum.iter().map(|c| c * c).sum::<f64>().sqrt();
    for k in 0..4 {
        assert!((q1[k] - sum[k] / norm).abs() < 1e-12, "{q1:?}");
    }
}

#[test]
fn outside_the_keys_the_nearest_key_holds() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes_dir().join("orbit.toml");
    let scene = scene.to_str().unwrap();
    for (frame, out) in [
        ("24", "last.exr"),
        ("90", "after.exr"),
        ("0", "first.exr"),
        ("-7", "before.exr"),
    ] {
        let mut args = vec!["render", scene, "-o", out, "-q", "--frame", frame];
        args.extend(SIZE);
        quatrace_ok(dir.path(), &args);
    }
    let read = |name: &str| fs::read(dir.path().join(name)).unwrap();
    assert_eq!(read("last.exr"), read("after.exr"));
    assert_eq!(read("first.exr"), read("before.exr"));
    // A still scene is the same at every frame.
    let still = scenes_dir().join("many_instances.toml");
    for (frame, out) in [("0", "s0.exr"), ("5", "s5.exr")] {
        let mut args = vec![
            "render",
            still.to_str().unwrap(),
            "-o",
            out,
            "-q",
            "--frame",
            frame,
        ];
        args.extend(SIZE);
        quatrace_ok(dir.path(), &args);
    }
    assert_eq!(read("s0.exr"), read("s5.exr"));
}
