//! No output replaces a file the run reads (the scene, an OBJ, an MTL, a texture), however it is
//! spelled or linked, and no two outputs name one file: each clash is exit 2 naming both paths, and
//! every file is left byte for byte as it was.

mod common;
use common::*;
use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

/// A scene whose mesh `t.obj` names `m.mtl`, which names `tex.png`, and a `sub/` folder.
fn project(dir: &Path) {
    fs::write(
        dir.join("s.toml"),
        "[camera]\nposition = [0, 0, 3]\n[image]\nwidth = 8\nheight = 6\n\
         [[mesh]]\nname = \"t\"\npath = \"t.obj\"\n[[instance]]\nmesh = \"t\"\n",
    )
    .unwrap();
    fs::write(
        dir.join("t.obj"),
        "mtllib m.mtl\nv -1 -1 0\nv 1 -1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nusemtl paint\n\
         f 1/1 2/2 3/3\n",
    )
    .unwrap();
    fs::write(
        dir.join("m.mtl"),
        "newmtl paint\nKd 1 1 1\nmap_Kd tex.png\n",
    )
    .unwrap();
    fs::copy(scenes_dir().join("meshes/checker.png"), dir.join("tex.png")).unwrap();
    fs::create_dir(dir.join("sub")).unwrap();
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut files = BTreeMap::new();
    for entry in fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if path.is_dir() {
            for (inner, bytes) in snapshot(&path) {
                files.insert(format!("{name}/{inner}"), bytes);
            }
        } else {
            files.insert(name, fs::read(&path).unwrap_or_default());
        }
    }
    files
}

/// Runs `args` in `dir`, expects exit 2 with every one of `named` in the message, and nothing
/// written or changed.
fn assert_refused(dir: &Path, args: &[&str], named: &[&str]) {
    let before = snapshot(dir);
    let out = quatrace(dir, args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    for name in named {
        assert!(stderr.contains(name), "{args:?}: '{name}' in {stderr}");
    }
    assert_eq!(snapshot(dir), before, "{args:?} changed the files");
}

/// The input files, what each is called in the message, and the ways an output can name each one.
const INPUTS: [(&str, &str); 4] = [
    ("s.toml", "the scene"),
    ("t.obj", "the OBJ of mesh 't'"),
    ("m.mtl", "an MTL of mesh 't'"),
    ("tex.png", "a texture of mesh 't'"),
];

/// Each output flag of each command, with the arguments that go with it.
const OUTPUT_FLAGS: [(&str, &str); 8] = [
    ("render", "-o"),
    ("render", "--png"),
    ("render", "--depth-png"),
    ("render", "--stats"),
    ("raster", "-o"),
    ("depth-check", "--diff"),
    ("depth-check", "--heatmap"),
    ("depth-check", "--json"),
];

#[test]
fn no_output_replaces_an_input_however_it_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    project(d);
    for (input, role) in INPUTS {
        let hard = format!("hard-{input}");
        fs::hard_link(d.join(input), d.join(&hard)).unwrap();
        let soft = format!("soft-{input}");
        std::os::unix::fs::symlink(d.join(input), d.join(&soft)).unwrap();
        let dotted = format!("./sub/../{input}");
        // A directory that does not exist yet would be made, and `..` leads back to the input.
        let through_new = format!("new/../{input}");
        for spelling in [input, &dotted, &through_new, &hard, &soft] {
            for (command, flag) in OUTPUT_FLAGS {
                let mut args = vec![command, "s.toml", "-q", flag, spelling];
                if flag != "-o" && command != "depth-check" {
                    args.extend(["-o", "o.exr"]);
                }
                assert_refused(d, &args, &[flag, spelling, input, role]);
            }
        }
    }
}

#[test]
fn a_bare_obj_and_the_default_outputs_are_guarded_too() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    project(d);
    assert_refused(
        d,
        &["render", "t.obj", "-o", "t.obj"],
        &["the scene (an OBJ)"],
    );
    assert_refused(d, &["render", "t.obj", "-o", "m.mtl"], &["an MTL"]);
    assert_refused(
        d,
        &[
            "bench", "--scene", "s.toml", "--width", "8", "--height", "6", "--json", "t.obj",
        ],
        &["--json t.obj", "the OBJ of mesh 't'"],
    );
    // Without -o, the outputs are out/render.exr and out/render.png.
    fs::create_dir(d.join("out")).unwrap();
    fs::rename(d.join("tex.png"), d.join("out/render.png")).unwrap();
    fs::write(
        d.join("m.mtl"),
        "newmtl paint\nKd 1 1 1\nmap_Kd out/render.png\n",
    )
    .unwrap();
    assert_refused(
        d,
        &["render", "s.toml"],
        &["--png out/render.png", "a texture"],
    );
}

#[test]
fn every_numbered_frame_is_guarded() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    project(d);
    fs::rename(d.join("tex.png"), d.join("shot_0002.png")).unwrap();
    fs::write(d.join("m.mtl"), "newmtl paint\nmap_Kd shot_0002.png\n").unwrap();
    assert_refused(
        d,
        &[
            "render", "s.toml", "--frames", "0..3", "-o", "a.exr", "--png", "shot.png",
        ],
        &["--png (frame 2) shot_0002.png", "a texture"],
    );
}

#[test]
fn two_outputs_naming_one_file_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    project(d);
    fs::write(d.join("old.exr"), "previous").unwrap();
    fs::hard_link(d.join("old.exr"), d.join("link.exr")).unwrap();
    let cases: [&[&str]; 5] = [
        &["render", "s.toml", "-o", "a.exr", "--png", "a.exr"],
        &[
            "render",
            "s.toml",
            "-o",
            "a.exr",
            "--png",
            "p.png",
            "--depth-png",
            "sub/../p.png",
        ],
        &["render", "s.toml", "-o", "old.exr", "--stats", "link.exr"],
        &[
            "raster", "s.toml", "-o", "a.exr", "--frames", "0..2", "--stats", "a.exr",
        ],
        &[
            "depth-check",
            "s.toml",
            "--diff",
            "d.exr",
            "--json",
            "./d.exr",
        ],
    ];
    for args in cases {
        assert_refused(d, args, &["are the same file"]);
    }
    // Distinct names pass, and the scene still renders.
    quatrace_ok(
        d,
        &["render", "s.toml", "-q", "-o", "a.exr", "--png", "p.png"],
    );
    assert!(d.join("a.exr").is_file() && d.join("p.png").is_file());
}

/// Runs `quatrace ARGS` in `dir` as PID 1 of a new PID namespace (`unshare -pf --mount-proc`),
/// with `TMPDIR` set to `tmp`, so that every name the old `.NAME.PID.tmp` scheme would have used is
/// known in advance.
fn quatrace_as_pid_1(dir: &Path, tmp: &Path, args: &[&str]) -> std::process::Output {
    let out = std::process::Command::new("unshare")
        .args(["-pf", "--mount-proc", env!("CARGO_BIN_EXE_quatrace")])
        .args(args)
        .env("TMPDIR", tmp)
        .current_dir(dir)
        .output()
        .expect("unshare runs");
    out
}

#[cfg(unix)]
#[test]
fn links_planted_at_temporary_names_are_never_written_through() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    project(d);
    let tmp = d.join("tmp");
    fs::create_dir(&tmp).unwrap();
    // Under the old scheme the run (PID 1 here; other PIDs for good measure) would stage its
    // outputs at `.NAME.PID.tmp` beside them, and a stream's in the temporary directory, following
    // any symlink found there: plant one at every such name, pointing at an input.
    for pid in 1..=64 {
        for name in ["x.exr", "x.png", "x.json"] {
            std::os::unix::fs::symlink(d.join("s.toml"), d.join(format!(".{name}.{pid}.tmp")))
                .unwrap();
        }
        std::os::unix::fs::symlink(d.join("t.obj"), tmp.join(format!(".null.{pid}.tmp"))).unwrap();
    }
    let before = snapshot(d);
    let runs: [&[&str]; 2] = [
        &[
            "render", "s.toml", "-q", "-o", "x.exr", "--png", "x.png", "--stats", "x.json",
        ],
        &["render", "s.toml", "-q", "-o", "/dev/null"],
    ];
    for args in runs {
        let out = quatrace_as_pid_1(d, &tmp, args);
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let after = snapshot(d);
    for (name, bytes) in &before {
        assert_eq!(after.get(name), Some(bytes), "{name} changed");
    }
    assert_eq!(
        read_exr(&d.join("x.exr")).width,
        8,
        "the EXR is still written"
    );
    assert!(fs::read(d.join("x.png")).unwrap().starts_with(b"\x89PNG"));
    assert_stats_keys(&d.join("x.json"), &["triangles"]);
    let left: Vec<_> = fs::read_dir(&tmp).unwrap().collect();
    assert_eq!(
        left.len(),
        64,
        "the stream's staging file left nothing in TMPDIR"
    );
}
