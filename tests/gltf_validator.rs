//! An independent check of the glTF reader: the Khronos glTF-Validator (`gltf-validator` from the
//! npm registry, installed by .ci/run under target/npm; `tests/gltf/validate.mjs` runs it) over
//! every glTF file under tests/gltf/ (those of other tests, the quantized ones, the hostile ones of
//! tests/gltf_hostile.rs in tests/gltf/hostile/). A file it finds valid renders (exit 0), unless
//! it draws nothing (points only), which quatrace refuses saying so; a file with a validator error
//! is refused (exit 1, an error naming the file and a glTF path, no panic, no image), or renders
//! with a warning naming an object the validator names in an error.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The glTF and GLB files under `folder`, at any depth, sorted.
fn gltf_files(folder: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(folder).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files.extend(gltf_files(&path));
        } else if path.extension().is_some_and(|e| e == "gltf" || e == "glb") {
            files.push(path);
        }
    }
    files.sort();
    files
}

/// The validator's errors for `file`: each issue of severity 0 as its code and its JSON pointer's
/// segments.
fn validator_errors(file: &Path) -> Vec<(String, Vec<String>)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    assert!(
        root.join("target/npm/node_modules/gltf-validator").exists(),
        "the glTF-Validator is not installed: npm install --prefix target/npm gltf-validator \
         (.ci/run does)"
    );
    let out = Command::new("node")
        .arg(root.join("tests/gltf/validate.mjs"))
        .arg(file)
        .output()
        .expect("node runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    (report["issues"]["messages"].as_array().unwrap().iter())
        .filter(|m| m["severity"] == 0)
        .map(|m| {
            let pointer = m["pointer"].as_str().unwrap_or("");
            let segments = pointer.split('/').filter(|s| !s.is_empty());
            (
                m["code"].as_str().unwrap().to_string(),
                segments.map(str::to_string).collect(),
            )
        })
        .collect()
}

/// The segments of the glTF path that a message of quatrace's names after `file: ` (as
/// `meshes[0].primitives[1].attributes.POSITION`: `meshes`, `0`, `primitives`, …).
fn path_segments(message: &str, file: &str) -> Vec<String> {
    let after = message
        .split_once(&format!("{file}: "))
        .map_or("", |(_, a)| a);
    let path = after.split(": ").next().unwrap_or("");
    (path.split(['.', '[', ']']))
        .filter(|s| !s.is_empty())
        .map(str::to_string)
        .collect()
}

/// Whether `path` names a glTF object (a top-level array's element, or a key of `asset` or the
/// document), not merely the file.
fn is_gltf_path(path: &[String]) -> bool {
    path.len() >= 2 || path.first().is_some_and(|p| p == "scenes")
}

#[test]
fn files_the_validator_finds_valid_render_and_the_others_are_refused_or_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let files = gltf_files(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/gltf"));
    assert!(files.len() >= 30, "{} files", files.len());
    let (mut valid, mut invalid) = (0, 0);
    for file in &files {
        let errors = validator_errors(file);
        let name = file.file_name().unwrap().to_str().unwrap();
        let _ = std::fs::remove_file(d.join("x.exr"));
        let out = quatrace(d, &["render", file.to_str().unwrap(), "-o", "x.exr", "-q"]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
        let error_line = stderr.lines().find(|l| l.starts_with("error: "));
        if errors.is_empty() {
            valid += 1;
            let draws_nothing =
                error_line.is_some_and(|l| l.contains("places no triangle to draw"));
            assert!(
                out.status.success() || draws_nothing,
                "{name} is valid: {stderr}"
            );
            continue;
        }
        invalid += 1;
        if let Some(line) = error_line {
            assert_eq!(out.status.code(), Some(1), "{name}: {stderr}");
            let named = is_gltf_path(&path_segments(line, name))
                // The crate's validation names its paths inside its message.
                || line.contains("not a valid glTF 2.0 document: invalid glTF: ");
            assert!(named, "{name}: the error names no glTF path: {line}");
            assert!(!d.join("x.exr").exists(), "{name}");
        } else {
            assert!(out.status.success(), "{name}: {stderr}");
            let warned = (stderr.lines().filter(|l| l.starts_with("warning: ")))
                .map(|l| path_segments(l, name))
                .any(|ours| {
                    errors
                        .iter()
                        .any(|(_, theirs)| ours.len() >= 2 && theirs.starts_with(&ours[..2]))
                });
            assert!(
                warned,
                "{name} renders without a warning naming {errors:?}: {stderr}"
            );
        }
    }
    // Both kinds are met (the test can tell them apart).
    assert!(
        valid >= 8 && invalid >= 20,
        "{valid} valid, {invalid} invalid"
    );
}
