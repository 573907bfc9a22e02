//! The EXR files open in OpenEXR's own tools (`exrheader`) and in OpenImageIO (`iinfo`), with the
//! documented channels. `.ci/run` installs both (Debian: openexr, openimageio-tools); elsewhere the
//! test says loudly that it was skipped, and under CI a missing tool is a failure.

mod common;
use common::*;
use std::process::Command;

fn tool_output(tool: &str, args: &[&str]) -> Option<String> {
    match Command::new(tool).args(args).output() {
        Ok(out) => {
            assert!(
                out.status.success(),
                "{tool} {args:?} failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            Some(String::from_utf8_lossy(&out.stdout).into_owned())
        }
        Err(_) if std::env::var_os("CI").is_some() => {
            panic!("{tool} is not installed (CI must install it)")
        }
        Err(_) => {
            eprintln!(
                "SKIPPED: {tool} is not installed (apt-get install openexr openimageio-tools)"
            );
            None
        }
    }
}

#[test]
fn openexr_and_openimageio_read_the_output() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes_dir().join("obj_mesh.toml");
    quatrace_ok(
        dir.path(),
        &[
            "render",
            scene.to_str().unwrap(),
            "-o",
            "o.exr",
            "-q",
            "--width",
            "33",
            "--height",
            "17",
        ],
    );
    let path = dir.path().join("o.exr");
    let path = path.to_str().unwrap();
    if let Some(header) = tool_output("exrheader", &[path]) {
        for channel in ["A", "B", "G", "R", "Z", "N.X", "N.Y", "N.Z"] {
            assert!(
                header.contains(&format!("    {channel}, 32-bit floating-point")),
                "{header}"
            );
        }
        for channel in ["id.instance", "id.primitive"] {
            assert!(
                header.contains(&format!("    {channel}, 32-bit unsigned integer")),
                "{header}"
            );
        }
        for attribute in [
            "worldToCamera (type m44f)",
            "worldToNDC (type m44f)",
            "quatrace.camera (type string)",
        ] {
            assert!(header.contains(attribute), "{attribute} in {header}");
        }
        assert!(
            header.contains("dataWindow (type box2i): (0 0) - (32 16)"),
            "{header}"
        );
    }
    if let Some(info) = tool_output("iinfo", &["-v", path]) {
        let types = "float/float/float/float/float/float/float/float/uint/uint";
        assert!(
            info.contains(&format!("33 x   17, 10 channel, {types} openexr")),
            "{info}"
        );
        assert!(
            info.contains(
                "channel list: R (float), G (float), B (float), A (float), Z (float), N.X (float), \
                 N.Y (float), N.Z (float), id.instance (uint), id.primitive (uint)"
            ),
            "{info}"
        );
        assert!(info.contains("worldToNDC: "), "{info}");
    }
}
