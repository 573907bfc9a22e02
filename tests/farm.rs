//! Render farms: parts (`--crop`, `--tile`) merged equal the whole render byte for byte; `merge`
//! refuses parts that do not make one image; `--skip-existing` redoes nothing; the `farm slurm`
//! scripts, run as Slurm runs them, and a real single-node Slurm cluster (`tests/slurm.sh`).

mod common;
use common::*;
use std::fs;
use std::path::Path;
use std::process::Command;

const SIZE: [&str; 4] = ["--width", "97", "--height", "61"];

/// Renders (or rasterizes) `scene` with `options` into `out`, and returns its bytes.
fn image(dir: &Path, command: &str, scene: &str, out: &str, options: &[&str]) -> Vec<u8> {
    let mut args = vec![command, scene, "-q", "-o", out];
    args.extend(SIZE);
    args.extend(options);
    quatrace_ok(dir, &args);
    fs::read(dir.join(out)).unwrap()
}

/// `quatrace merge` of `parts` into `out`.
fn merge(dir: &Path, parts: &[String], out: &str) -> std::process::Output {
    let mut args = vec!["merge"];
    args.extend(parts.iter().map(String::as_str));
    args.extend(["-o", out]);
    quatrace(dir, &args)
}

/// The ways a 97×61 image is split: 1, 4 and 7 bands, and 3 irregular crops (an L of two windows
/// and a column, a cross of four, and a single pixel among five).
fn splits() -> Vec<(String, Vec<Vec<String>>)> {
    let bands = |n: u32| {
        let parts = (0..n)
            .map(|k| vec!["--tile".into(), format!("{k}/{n}")])
            .collect();
        (format!("{n} bands"), parts)
    };
    let crops = |name: &str, windows: &[&str]| {
        let parts = windows
            .iter()
            .map(|w| vec!["--crop".into(), w.to_string()])
            .collect();
        (name.to_string(), parts)
    };
    vec![
        bands(1),
        bands(4),
        bands(7),
        crops(
            "an L and a column",
            &["0,0,37,61", "37,0,97,23", "37,23,97,61"],
        ),
        crops(
            "a cross",
            &["0,0,50,30", "50,0,97,30", "0,30,50,61", "50,30,97,61"],
        ),
        crops(
            "one pixel",
            &[
                "0,0,97,20",
                "0,20,40,21",
                "40,20,41,21",
                "41,20,97,21",
                "0,21,97,61",
            ],
        ),
    ]
}

#[test]
fn merged_parts_equal_the_whole_render_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = scenes_dir().join("mirrors.toml");
    let scene = scene.to_str().unwrap();
    let option_sets: [&[&str]; 3] = [
        &["--spp", "1"],
        &["--spp", "4"],
        &[
            "--layout",
            "blender",
            "--compression",
            "piz",
            "--aov",
            "distance",
            "--half",
        ],
    ];
    for command in ["render", "raster"] {
        for options in option_sets {
            let whole = image(d, command, scene, "whole.exr", options);
            for (split, windows) in splits() {
                let mut parts = Vec::new();
                for (k, window) in windows.iter().enumerate() {
                    let part = format!("part{k}.exr");
                    let mut args: Vec<&str> = options.to_vec();
                    args.extend(window.iter().map(String::as_str));
                    image(d, command, scene, &part, &args);
                    parts.push(part);
                }
                parts.reverse(); // the order of the parts does not matter
                let out = merge(d, &parts, "merged.exr");
                assert!(
                    out.status.success(),
                    "{}",
                    String::from_utf8_lossy(&out.stderr)
                );
                let merged = fs::read(d.join("merged.exr")).unwrap();
                assert!(
                    merged == whole,
                    "{command} {options:?}, {split}: merged ≠ whole"
                );
                for part in &parts {
                    fs::remove_file(d.join(part)).unwrap();
                }
            }
        }
    }
}

#[test]
fn a_crop_holds_its_window_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = scenes_dir().join("many_instances.toml");
    let scene = scene.to_str().unwrap();
    image(d, "render", scene, "whole.exr", &[]);
    image(d, "render", scene, "crop.exr", &["--crop", "10,5,60,40"]);
    let (whole, crop) = (
        read_exr(&d.join("whole.exr")),
        read_exr(&d.join("crop.exr")),
    );
    assert_eq!((crop.width, crop.height), (50, 35));
    let camera = header_camera(&crop);
    assert_eq!(camera["window"].as_array().unwrap().len(), 4);
    assert_eq!(camera["window"][0].as_integer(), Some(10));
    assert_eq!(camera["window"][3].as_integer(), Some(40));
    assert_eq!(camera["image_hash"], header_camera(&whole)["image_hash"]);
    let bits = |exr: &common::Exr| {
        let floats = exr
            .channels
            .iter()
            .map(|(n, v)| (n.clone(), v.iter().map(|x| x.to_bits()).collect()));
        floats
            .chain(exr.ids.clone())
            .collect::<Vec<(String, Vec<u32>)>>()
    };
    for ((name, values), (_, whole_values)) in bits(&crop).iter().zip(&bits(&whole)) {
        for j in 0..35 {
            for i in 0..50 {
                let (a, b) = (values[j * 50 + i], whole_values[(j + 5) * 97 + i + 10]);
                assert_eq!(a, b, "{name} at ({i}, {j}) of the crop");
            }
        }
    }
    // OpenEXR's own reader sees the windows.
    let out = Command::new("exrheader")
        .arg(d.join("crop.exr"))
        .output()
        .expect("exrheader (apt-get install openexr) runs");
    let header = String::from_utf8_lossy(&out.stdout);
    assert!(
        header.contains("dataWindow (type box2i): (10 5) - (59 39)"),
        "{header}"
    );
    assert!(
        header.contains("displayWindow (type box2i): (0 0) - (96 60)"),
        "{header}"
    );
}

/// Asserts that `quatrace args` exits with `code`, says `says` on stderr and leaves no `out`.
fn refused(dir: &Path, args: &[&str], code: i32, says: &str, out: &str) {
    let output = quatrace(dir, args);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(code), "{args:?}: {stderr}");
    assert!(stderr.contains(says), "{args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!dir.join(out).exists(), "{args:?} left {out}");
}

#[test]
fn merge_refuses_parts_that_do_not_make_one_image() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = scenes_dir().join("many_instances.toml");
    let scene = scene.to_str().unwrap();
    let other = scenes_dir().join("orbit.toml");
    for k in 0..3 {
        image(
            d,
            "render",
            scene,
            &format!("b{k}.exr"),
            &["--tile", &format!("{k}/3")],
        );
    }
    image(d, "render", scene, "top.exr", &["--crop", "0,0,97,30"]);
    image(
        d,
        "render",
        other.to_str().unwrap(),
        "o1.exr",
        &["--tile", "1/3"],
    );
    image(
        d,
        "render",
        scene,
        "z1.exr",
        &["--tile", "1/3", "--channels", "Z"],
    );
    fs::write(d.join("fake.exr"), b"not an exr").unwrap();
    fn merge<'a>(parts: &[&'a str]) -> Vec<&'a str> {
        [&["merge"], parts, &["-o", "m.exr"]].concat()
    }
    refused(
        d,
        &merge(&["b0.exr", "b1.exr", "b2.exr", "top.exr"]),
        2,
        "overlap",
        "m.exr",
    );
    refused(d, &merge(&["b0.exr", "b2.exr"]), 2, "gap", "m.exr");
    refused(d, &merge(&["b1.exr"]), 2, "gap", "m.exr");
    refused(
        d,
        &merge(&["b0.exr", "o1.exr", "b2.exr"]),
        2,
        "different images",
        "m.exr",
    );
    refused(
        d,
        &merge(&["b0.exr", "z1.exr", "b2.exr"]),
        2,
        "b0.exr and z1.exr",
        "m.exr",
    );
    refused(
        d,
        &merge(&["b0.exr", "b1.exr", "fake.exr"]),
        2,
        "fake.exr",
        "m.exr",
    );
    refused(
        d,
        &merge(&["b0.exr", "b1.exr", "gone.exr"]),
        2,
        "gone.exr",
        "m.exr",
    );
    let before = fs::read(d.join("b1.exr")).unwrap();
    let onto_a_part = ["merge", "b0.exr", "b1.exr", "b2.exr", "-o", "b1.exr"];
    let output = quatrace(d, &onto_a_part);
    assert_eq!(output.status.code(), Some(2));
    assert_eq!(
        fs::read(d.join("b1.exr")).unwrap(),
        before,
        "a part was replaced"
    );
}

#[test]
fn bad_windows_are_usage_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = scenes_dir().join("many_instances.toml");
    let scene = scene.to_str().unwrap();
    let render = |flags: &[&'static str]| -> Vec<&str> {
        [&["render", scene, "-o", "x.exr"], &SIZE[..], flags].concat()
    };
    refused(
        d,
        &render(&["--crop", "0,0,98,10"]),
        2,
        "not inside the 97×61 image",
        "x.exr",
    );
    refused(d, &render(&["--crop", "5,5,5,10"]), 2, "empty", "x.exr");
    refused(d, &render(&["--crop", "1,2,3"]), 2, "X0,Y0,X1,Y1", "x.exr");
    refused(d, &render(&["--tile", "3/3"]), 2, "below N", "x.exr");
    refused(d, &render(&["--tile", "0/0"]), 2, "at least 1", "x.exr");
    refused(d, &render(&["--tile", "0/62"]), 2, "only 61 rows", "x.exr");
    refused(
        d,
        &render(&["--tile", "0/2", "--crop", "0,0,2,2"]),
        2,
        "cannot be used",
        "x.exr",
    );
}

/// Modification time and inode: whether a file was rewritten.
fn stamp(path: &Path) -> (std::time::SystemTime, u64) {
    use std::os::unix::fs::MetadataExt;
    let meta = fs::metadata(path).unwrap();
    (meta.modified().unwrap(), meta.ino())
}

#[test]
fn skip_existing_redoes_only_what_is_not_this_image() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = scenes_dir().join("many_instances.toml");
    let scene = scene.to_str().unwrap();
    let part = |extra: &[&str]| {
        let args = [
            &["render", scene, "-o", "p.exr", "--tile", "1/2"],
            &SIZE[..],
            extra,
        ]
        .concat();
        quatrace_ok(d, &args)
    };
    part(&[]);
    let first = stamp(&d.join("p.exr"));
    let said = part(&["--skip-existing"]);
    assert!(said.contains("skipped"), "{said}");
    assert_eq!(
        stamp(&d.join("p.exr")),
        first,
        "a complete part was rendered again"
    );
    // Another option that changes pixels, another window, or a damaged file: rendered again.
    for (extra, why) in [
        (
            &["--skip-existing", "--miss-value", "0"][..],
            "another image",
        ),
        (
            &["--skip-existing", "--miss-value", "0", "--tile", "0/2"][..],
            "another window",
        ),
    ] {
        let said = quatrace_ok(
            d,
            &[&["render", scene, "-o", "p.exr"], &SIZE[..], extra].concat(),
        );
        assert!(!said.contains("skipped"), "{why}: {said}");
    }
    let bytes = fs::read(d.join("p.exr")).unwrap();
    fs::write(d.join("p.exr"), &bytes[..bytes.len() / 2]).unwrap();
    let args = [
        &[
            "render",
            scene,
            "-o",
            "p.exr",
            "--skip-existing",
            "--miss-value",
            "0",
        ],
        &SIZE[..],
        &["--tile", "0/2"],
    ]
    .concat();
    let said = quatrace_ok(d, &args);
    assert!(said.contains("rendering it again"), "{said}");
    assert_eq!(
        fs::read(d.join("p.exr")).unwrap(),
        bytes,
        "the truncated part was redone"
    );
}

/// Runs one of the farm's scripts with bash as Slurm would (`SLURM_ARRAY_TASK_ID` for a task).
fn run_script(script: &Path, task: Option<u32>) {
    let mut command = Command::new("bash");
    command.arg(script);
    if let Some(task) = task {
        command.env("SLURM_ARRAY_TASK_ID", task.to_string());
    }
    let out = command.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_farm_scripts_make_the_frames_render_frames_makes() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = scenes_dir().join("orbit.toml");
    let scene = scene.to_str().unwrap();
    let farm = d.join("farm").join("shot.exr");
    let options = ["--width", "64", "--height", "40", "--spp", "2"];
    let args = [
        &[
            "farm", "slurm", scene, "--frames", "-1..1", "--tiles", "3", "-o",
        ],
        &[farm.to_str().unwrap(), "--"][..],
        &options[..],
    ]
    .concat();
    let out = quatrace(d, &args);
    let said = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(said.contains("job array (9 tasks)"), "{said}{stderr}");
    for task in 0..9 {
        run_script(&d.join("farm/shot.render.sbatch"), Some(task));
    }
    run_script(&d.join("farm/shot.merge.sbatch"), None);
    let whole = [
        &[
            "render",
            scene,
            "--frames",
            "-1..1",
            "-q",
            "-o",
            "whole/shot.exr",
        ],
        &options[..],
    ]
    .concat();
    quatrace_ok(d, &whole);
    for frame in ["-001", "0000", "0001"] {
        let merged = fs::read(d.join(format!("farm/shot_{frame}.exr"))).unwrap();
        let rendered = fs::read(d.join(format!("whole/shot_{frame}.exr"))).unwrap();
        assert!(merged == rendered, "frame {frame}");
    }
}

#[test]
fn submitting_without_slurm_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = scenes_dir().join("orbit.toml");
    let output = Command::new(env!("CARGO_BIN_EXE_quatrace"))
        .args([
            "farm",
            "slurm",
            scene.to_str().unwrap(),
            "--frames",
            "0..1",
            "-o",
            "f/s.exr",
        ])
        .arg("--submit")
        .current_dir(d)
        .env("PATH", "")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("Slurm") && stderr.contains("sbatch"),
        "{stderr}"
    );
    assert!(
        !d.join("f").exists(),
        "scripts were written for a submission that cannot happen"
    );
    let mut args = vec!["farm", "slurm", scene.to_str().unwrap(), "--frames", "0..1"];
    args.extend(["-o", "f/s.exr", "--", "--frames", "0..3"]);
    refused(
        d,
        &args,
        2,
        "'--frames <A..B>' cannot be used multiple times",
        "f",
    );
    fs::write(d.join("file"), "").unwrap();
    let mut args = vec!["farm", "slurm", scene.to_str().unwrap(), "--frames", "0..1"];
    args.extend(["-o", "file/farm/s.exr"]);
    refused(d, &args, 2, "is not a directory", "file/farm");
}

/// A real single-node Slurm cluster, started and stopped by `tests/slurm.sh` (root, Debian's
/// slurm-wlm and munge: `.ci/run` installs them).
#[test]
fn a_real_slurm_cluster_renders_the_farm_job() {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/slurm.sh");
    let out = Command::new("bash")
        .arg(script)
        .env("QUATRACE", env!("CARGO_BIN_EXE_quatrace"))
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(
        out.status.success(),
        "tests/slurm.sh failed:\n{stdout}\n{stderr}"
    );
    assert!(
        stdout.contains("equal render --frames byte for byte"),
        "{stdout}"
    );
    assert!(
        stdout.contains("a resubmission rewrote nothing"),
        "{stdout}"
    );
    println!("{stdout}");
}
