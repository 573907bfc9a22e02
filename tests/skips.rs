//! `--skip-existing` (render and merge) checks what it keeps: a damaged file is redone, a FIFO is
//! never opened to look, every output asked for is left in place; `merge` refuses special parts,
//! unusable outputs and parts whose headers disagree.

mod common;
use common::*;
use std::fs;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const SCENE: &str = "[camera]\nposition = [0, 0, 3]\n[image]\nwidth = 24\nheight = 16\n\
                     [[mesh]]\nname = \"s\"\nbuiltin = \"sphere\"\n[[instance]]\nmesh = \"s\"\n";

fn project() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("s.toml"), SCENE).unwrap();
    dir
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Flips one bit of the last byte of `path` (an uncompressed EXR's last pixel sample), keeping
/// the file readable.
fn flip_last_byte(path: &Path) {
    let mut bytes = fs::read(path).unwrap();
    *bytes.last_mut().unwrap() ^= 0x10;
    fs::write(path, bytes).unwrap();
}

/// Runs quatrace with `args` in `dir`, killed if it takes over 60 s (a hang is a failure).
fn quatrace_within_a_minute(dir: &Path, args: &[&str]) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_quatrace"))
        .args(args)
        .current_dir(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            child.kill().unwrap();
            panic!("quatrace {args:?} hung");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.wait_with_output().unwrap()
}

/// A FIFO at `path`, with a thread reading it to the end (returning what it read).
fn fifo_with_reader(path: &Path) -> std::thread::JoinHandle<Vec<u8>> {
    let made = Command::new("mkfifo").arg(path).status().unwrap();
    assert!(made.success());
    let path = path.to_path_buf();
    std::thread::spawn(move || fs::read(path).unwrap())
}

/// Renders the scene's two bands into `dir/p0.exr` and `dir/p1.exr`, with `options`.
fn render_two_parts(dir: &Path, options: &[&str]) {
    for k in 0..2 {
        let (tile, out) = (format!("{k}/2"), format!("p{k}.exr"));
        let mut args = vec!["render", "s.toml", "-q", "--tile", &tile, "-o", &out];
        args.extend(options);
        quatrace_ok(dir, &args);
    }
}

#[test]
fn a_damaged_exr_is_rendered_again_not_kept() {
    let dir = project();
    let d = dir.path();
    let render = [
        "render",
        "s.toml",
        "-o",
        "x.exr",
        "--compression",
        "none",
        "--skip-existing",
    ];
    quatrace_ok(d, &render);
    let good = fs::read(d.join("x.exr")).unwrap();
    let kept = quatrace_ok(d, &render);
    assert!(kept.contains("skipped"), "{kept}");
    flip_last_byte(&d.join("x.exr"));
    let redone = quatrace_ok(d, &render);
    assert!(
        redone.contains("damaged") && !redone.contains("skipped"),
        "{redone}"
    );
    assert_eq!(
        fs::read(d.join("x.exr")).unwrap(),
        good,
        "rendered again, whole"
    );
}

#[test]
fn merge_refuses_a_damaged_part_and_redoes_a_damaged_whole() {
    let dir = project();
    let d = dir.path();
    render_two_parts(d, &["--compression", "none"]);
    quatrace_ok(d, &["merge", "p0.exr", "p1.exr", "-o", "whole.exr"]);
    let whole = fs::read(d.join("whole.exr")).unwrap();
    let merge = [
        "merge",
        "p0.exr",
        "p1.exr",
        "-o",
        "whole.exr",
        "--skip-existing",
    ];
    assert!(quatrace_ok(d, &merge).contains("skipped"));
    flip_last_byte(&d.join("whole.exr"));
    let redone = quatrace_ok(d, &merge);
    assert!(
        redone.contains("damaged") && redone.contains("merged 2 parts"),
        "{redone}"
    );
    assert_eq!(fs::read(d.join("whole.exr")).unwrap(), whole);

    flip_last_byte(&d.join("p1.exr"));
    let out = quatrace(d, &["merge", "p0.exr", "p1.exr", "-o", "other.exr"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("p1.exr: damaged"), "{}", stderr(&out));
    assert!(!d.join("other.exr").exists());
}

#[cfg(unix)]
#[test]
fn fifos_are_never_opened_to_check_a_skip() {
    let dir = project();
    let d = dir.path();
    // A render into a FIFO with --skip-existing writes the image to the reader.
    let reader = fifo_with_reader(&d.join("pipe.exr"));
    let out = quatrace_within_a_minute(
        d,
        &[
            "render",
            "s.toml",
            "-q",
            "-o",
            "pipe.exr",
            "--skip-existing",
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let streamed = reader.join().unwrap();
    assert!(
        streamed.starts_with(&[0x76, 0x2f, 0x31, 0x01]),
        "an EXR came through"
    );

    render_two_parts(d, &[]);
    // merge --skip-existing into a FIFO: merged and written to the reader.
    let reader = fifo_with_reader(&d.join("whole.exr"));
    let merge = [
        "merge",
        "p0.exr",
        "p1.exr",
        "-o",
        "whole.exr",
        "--skip-existing",
    ];
    let out = quatrace_within_a_minute(d, &merge);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(reader
        .join()
        .unwrap()
        .starts_with(&[0x76, 0x2f, 0x31, 0x01]));

    // A FIFO among the parts is refused at once, never opened (no reader is attached here).
    let made = Command::new("mkfifo")
        .arg(d.join("p2.exr"))
        .status()
        .unwrap();
    assert!(made.success());
    let out = quatrace_within_a_minute(d, &["merge", "p0.exr", "p2.exr", "-o", "w.exr"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("p2.exr: the part is a FIFO, not a regular file"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn a_skip_leaves_every_asked_output_in_place() {
    let dir = project();
    let d = dir.path();
    quatrace_ok(d, &["render", "s.toml", "-q", "-o", "x.exr"]);
    let exr = fs::read(d.join("x.exr")).unwrap();
    let with_sidecars = [
        "render",
        "s.toml",
        "-o",
        "x.exr",
        "--skip-existing",
        "--png",
        "x.png",
        "--depth-png",
        "z.png",
        "--stats",
        "x.json",
    ];
    let first = quatrace_ok(d, &with_sidecars);
    assert!(!first.contains("skipped"), "{first}");
    assert!(first.contains("x.png is not there"), "{first}");
    for sidecar in ["x.png", "z.png", "x.json"] {
        assert!(d.join(sidecar).is_file(), "{sidecar} written");
    }
    assert_eq!(fs::read(d.join("x.exr")).unwrap(), exr);
    // Now that all are there, the frame is skipped; one missing again, it is rendered again.
    assert!(quatrace_ok(d, &with_sidecars).contains("skipped"));
    fs::remove_file(d.join("x.json")).unwrap();
    let again = quatrace_ok(d, &with_sidecars);
    assert!(
        again.contains("x.json is not there") && d.join("x.json").is_file(),
        "{again}"
    );
}

#[test]
fn merge_outputs_that_cannot_be_written_are_usage_errors() {
    let dir = project();
    let d = dir.path();
    render_two_parts(d, &[]);
    fs::create_dir(d.join("dir")).unwrap();
    fs::write(d.join("file"), "x").unwrap();
    for (out, says) in [
        ("dir", "is a directory"),
        ("file/x.exr", "is not a directory"),
    ] {
        let result = quatrace(d, &["merge", "p0.exr", "p1.exr", "-o", out]);
        assert_eq!(
            result.status.code(),
            Some(2),
            "-o {out}: {}",
            stderr(&result)
        );
        assert!(
            stderr(&result).contains(says),
            "-o {out}: {}",
            stderr(&result)
        );
    }
    assert_eq!(fs::read(d.join("file")).unwrap(), b"x");
}

/// Rewrites the `quatrace.camera` header of the EXR at `path` with `edit`, keeping its pixels.
fn edit_camera_text(path: &Path, edit: impl Fn(&str) -> String) {
    use exr::meta::attribute::{AttributeValue, Text};
    use exr::prelude::*;
    let mut image = read_all_data_from_file(path).unwrap();
    let layer = &mut image.layer_data[0];
    let key = Text::from("quatrace.camera");
    let Some(AttributeValue::Text(text)) = layer.attributes.other.get(&key) else {
        panic!("no quatrace.camera in {}", path.display());
    };
    let edited = edit(&text.to_string());
    layer
        .attributes
        .other
        .insert(key, AttributeValue::Text(Text::from(edited.as_str())));
    image.write().to_file(path).unwrap();
}

#[test]
fn merge_refuses_parts_whose_cameras_differ() {
    let dir = project();
    let d = dir.path();
    render_two_parts(d, &[]);
    // Same image_hash, same pixels (their checksum still holds), another field of view.
    edit_camera_text(&d.join("p1.exr"), |text| {
        let edited = text.replace("fov_y_deg = ", "fov_y_deg = 1");
        assert_ne!(edited, text);
        edited
    });
    let out = quatrace(d, &["merge", "p0.exr", "p1.exr", "-o", "w.exr"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("different cameras or options"),
        "{}",
        stderr(&out)
    );
    assert!(!d.join("w.exr").exists());
}
