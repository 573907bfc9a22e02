//! The x86-64-v3 kernels (AVX2, chosen at run time) and the baseline ones forced with
//! `QUATRACE_KERNEL=baseline` write byte-identical files: on every scene in `scenes/`, for the ray
//! tracer and the rasterizer, with every channel.

mod common;
use common::scene_files;
use std::path::Path;
use std::process::Command;

/// Runs `quatrace METHOD SCENE` with every channel at 160×90 under `kernel` (None: the detected
/// one); returns the EXR's bytes and the kernel `--stats` reports.
fn render(dir: &Path, method: &str, scene: &Path, kernel: Option<&str>) -> (Vec<u8>, String) {
    let name = format!(
        "{}-{method}-{}",
        scene.file_stem().unwrap().to_string_lossy(),
        kernel.unwrap_or("detected")
    );
    let (exr, stats) = (
        dir.join(format!("{name}.exr")),
        dir.join(format!("{name}.json")),
    );
    let mut command = Command::new(env!("CARGO_BIN_EXE_quatrace"));
    command.args([
        method,
        &scene.to_string_lossy(),
        "--width",
        "160",
        "--height",
        "90",
        "--channels",
        "R,G,B,A,Z,N,id,distance",
        "--quiet",
        "-o",
    ]);
    command
        .arg(&exr)
        .arg("--stats")
        .arg(&stats)
        .env_remove("QUATRACE_KERNEL");
    if let Some(kernel) = kernel {
        command.env("QUATRACE_KERNEL", kernel);
    }
    let out = command.output().unwrap();
    assert!(
        out.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stats: serde_json::Value = serde_json::from_slice(&std::fs::read(stats).unwrap()).unwrap();
    (
        std::fs::read(exr).unwrap(),
        stats["kernel"].as_str().unwrap().to_string(),
    )
}

#[cfg(target_arch = "x86_64")]
fn cpu_has_x86_v3() -> bool {
    ["avx2", "fma", "bmi1", "bmi2", "lzcnt", "movbe", "sse4.2"]
        .iter()
        .all(|f| match *f {
            "avx2" => is_x86_feature_detected!("avx2"),
            "fma" => is_x86_feature_detected!("fma"),
            "bmi1" => is_x86_feature_detected!("bmi1"),
            "bmi2" => is_x86_feature_detected!("bmi2"),
            "lzcnt" => is_x86_feature_detected!("lzcnt"),
            "movbe" => is_x86_feature_detected!("movbe"),
            _ => is_x86_feature_detected!("sse4.2"),
        })
}

/// The kernel a run on this CPU should report.
fn expected_kernel() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    if cpu_has_x86_v3() {
        return "x86-64-v3";
    }
    "baseline"
}

#[test]
fn both_kernels_write_identical_files_on_every_scene() {
    let dir = tempfile::tempdir().unwrap();
    let scenes = scene_files();
    assert!(scenes.len() >= 10, "{} scenes", scenes.len());
    let expected = expected_kernel();
    for scene in &scenes {
        for method in ["render", "raster"] {
            let (detected, kernel) = render(dir.path(), method, scene, None);
            assert_eq!(kernel, expected, "{}", scene.display());
            let (baseline, kernel) = render(dir.path(), method, scene, Some("baseline"));
            assert_eq!(kernel, "baseline");
            assert!(
                detected == baseline,
                "{method} {}: the kernels' files differ",
                scene.display()
            );
        }
    }
}

/// A value of `QUATRACE_KERNEL` other than `baseline` is not silently taken for one: the run warns
/// and uses the kernel the CPU supports.
#[test]
fn an_unknown_kernel_name_is_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_quatrace"))
        .args([
            "render", "--width", "32", "--height", "18", "--quiet", "-o", "k.exr",
        ])
        .args(["--stats", "k.json"])
        .env("QUATRACE_KERNEL", "scalar")
        .current_dir(dir.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("QUATRACE_KERNEL=scalar is ignored"),
        "{stderr}"
    );
    let stats: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("k.json")).unwrap()).unwrap();
    let expected = expected_kernel();
    assert_eq!(stats["kernel"], expected);
}
