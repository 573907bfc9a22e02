//! Faults while writing: an interrupted or killed render, a full disk and a read-only directory
//! never leave a partial file under the target's name, and a previous file there survives.

mod common;
use common::*;
use std::fs;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Big enough that the EXR (10 channels × 4 bytes × 16M pixels) takes a while to write.
const LARGE: [&str; 4] = ["--width", "4000", "--height", "4000"];

/// A headlit scene (no lights: one ray per pixel), quick to trace at that size.
const SCENE: &str =
    "[camera]\nposition = [0, 0, 4]\n[[mesh]]\nname = \"s\"\nbuiltin = \"sphere\"\n\
                     [[instance]]\nmesh = \"s\"\n";

/// The hidden temporary files (`.NAME.PID.tmp`) in `dir`.
fn temporary_files(dir: &Path) -> Vec<String> {
    fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|name| name.ends_with(".tmp"))
        .collect()
}

/// Starts a large render over `dir/out.exr` (which holds `previous`), waits until its EXR is
/// being written, sends `signal`, and returns the exit code.
fn signal_during_write(dir: &Path, signal: &str) -> Option<i32> {
    fs::write(dir.join("out.exr"), "previous").unwrap();
    fs::write(dir.join("s.toml"), SCENE).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_quatrace"))
        .args(["render", "s.toml", "-o", "out.exr", "-q"])
        .args(LARGE)
        .current_dir(dir)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while temporary_files(dir).is_empty() {
        assert!(Instant::now() < deadline, "the render never began writing");
        assert!(
            child.try_wait().unwrap().is_none(),
            "the render ended early"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    let sent = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    child.wait().unwrap().code()
}

#[test]
fn an_interrupt_removes_the_unfinished_output_and_keeps_the_previous_file() {
    for signal in ["-INT", "-TERM"] {
        let dir = tempfile::tempdir().unwrap();
        let code = signal_during_write(dir.path(), signal);
        assert_eq!(code, Some(130), "{signal}");
        assert_eq!(fs::read(dir.path().join("out.exr")).unwrap(), b"previous");
        assert_eq!(
            temporary_files(dir.path()),
            Vec::<String>::new(),
            "{signal}"
        );
    }
}

#[test]
fn a_killed_render_leaves_the_previous_file_intact() {
    let dir = tempfile::tempdir().unwrap();
    let code = signal_during_write(dir.path(), "-KILL");
    assert_eq!(code, None, "killed by the signal");
    assert_eq!(fs::read(dir.path().join("out.exr")).unwrap(), b"previous");
    // Only the hidden temporary file can remain (nothing runs after SIGKILL); the next render
    // replaces the target with a complete image.
    assert_eq!(temporary_files(dir.path()).len(), 1);
    quatrace_ok(
        dir.path(),
        &[
            "render", "s.toml", "-o", "out.exr", "-q", "--width", "64", "--height", "48",
        ],
    );
    let exr = read_exr(&dir.path().join("out.exr"));
    assert_eq!((exr.width, exr.height), (64, 48));
}

/// Runs `quatrace render -o DIR/out.exr` in a private mount namespace where DIR is a fresh tmpfs
/// mounted with `options`, after putting `previous` there; returns the exit code, stderr and
/// what DIR holds afterwards (names and contents).
fn render_onto_tmpfs(options: &str) -> (Option<i32>, String, String) {
    let dir = tempfile::tempdir().unwrap();
    let mount = dir.path().join("mnt");
    fs::create_dir(&mount).unwrap();
    let script = format!(
        "mount -t tmpfs -o size=256k tmpfs mnt && echo previous > mnt/out.exr && \
         mount -o remount,{options} mnt && \
         {quatrace} render -o mnt/out.exr -q --width 300 --height 200 --spp 1; code=$?; \
         ls -a mnt; cat mnt/out.exr; exit $code",
        quatrace = env!("CARGO_BIN_EXE_quatrace"),
    );
    let out = Command::new("unshare")
        .args(["--map-root-user", "--mount", "sh", "-c", &script])
        .current_dir(dir.path())
        .output()
        .expect("unshare runs");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

#[test]
fn a_full_disk_is_a_clear_error_and_leaves_nothing_half_written() {
    // 256 KiB cannot hold the 1.2 MB EXR.
    let (code, stderr, listing) = render_onto_tmpfs("rw");
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("cannot write mnt/out.exr") && stderr.matches("No space left").count() == 1,
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(listing, ".\n..\nout.exr\nprevious\n", "{stderr}");
}

#[test]
fn a_read_only_directory_is_a_clear_error() {
    let (code, stderr, listing) = render_onto_tmpfs("ro");
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("cannot write mnt/out.exr") && stderr.contains("Read-only file system"),
        "{stderr}"
    );
    assert_eq!(listing, ".\n..\nout.exr\nprevious\n", "{stderr}");
}
