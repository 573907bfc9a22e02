//! `farm slurm` against hostile input: it never writes over a file the scene reads; no control
//! character and no unsafe `#SBATCH` value reaches a script; its scripts, run by bash, and its
//! printed submit line run exactly the commands meant whatever the names; and a job whose tasks
//! would fail is refused before anything is written.

mod common;
use common::*;
use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Writes a 16×8 TOML scene `scene` in `dir` whose one mesh is the OBJ at `mesh` (relative to
/// `dir`, its folders made), and returns the scene's path.
fn tiny_scene(dir: &Path, scene: &str, mesh: &str) -> PathBuf {
    let obj = dir.join(mesh);
    fs::create_dir_all(obj.parent().unwrap()).unwrap();
    fs::write(&obj, "v -1 -1 0\nv 1 -1 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let path = dir.join(scene);
    let text = format!(
        "[image]\nwidth = 16\nheight = 8\n\n[camera]\nposition = [0.0, 0.0, 4.0]\n\
         look_at = [0.0, 0.0, 0.0]\n\n[[mesh]]\nname = \"m\"\npath = \"{mesh}\"\n\n\
         [[instance]]\nmesh = \"m\"\n"
    );
    fs::write(&path, text).unwrap();
    path
}

/// Every file and folder under `root` (relative to it), with each file's bytes.
fn snapshot(root: &Path) -> BTreeMap<PathBuf, Option<Vec<u8>>> {
    let mut found = BTreeMap::new();
    let mut folders = vec![root.to_path_buf()];
    while let Some(folder) = folders.pop() {
        for entry in fs::read_dir(&folder).unwrap() {
            let path = entry.unwrap().path();
            let relative = path.strip_prefix(root).unwrap().to_path_buf();
            if fs::symlink_metadata(&path).unwrap().is_dir() {
                folders.push(path);
                found.insert(relative, None);
            } else {
                found.insert(relative, Some(fs::read(&path).unwrap()));
            }
        }
    }
    found
}

/// The paths under `root` (relative to it).
fn tree(root: &Path) -> BTreeSet<PathBuf> {
    snapshot(root).into_keys().collect()
}

/// `quatrace farm slurm SCENE --frames 0..1 --tiles 2 -o OUT` followed by `more`, in `dir`.
fn farm(dir: &Path, scene: &Path, out: &str, more: &[&str]) -> Output {
    let scene = scene.to_str().unwrap();
    let mut args = vec![
        "farm", "slurm", scene, "--frames", "0..1", "--tiles", "2", "-o", out,
    ];
    args.extend(more);
    quatrace(dir, &args)
}

/// Asserts that `output` is exit 2 saying each of `says`, and that `dir` is as `before`.
fn refused(
    output: &Output,
    says: &[&str],
    dir: &Path,
    before: &BTreeMap<PathBuf, Option<Vec<u8>>>,
) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{says:?}: {stderr}");
    for said in says {
        assert!(stderr.contains(said), "not {said:?}: {stderr}");
    }
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        snapshot(dir) == *before,
        "{says:?}: something was written ({stderr})"
    );
}

#[test]
fn farm_slurm_never_writes_over_a_file_the_scene_reads() {
    // The scene's file name, its OBJ's path (both in DIR), -o, and which of the farm's files the
    // OBJ or the scene is.
    let cases = [
        (
            "shot.render.sbatch",
            "m.obj",
            "shot.exr",
            "-o (the array job's script)",
            "the scene",
        ),
        (
            "s.toml",
            "shot.merge.sbatch",
            "shot.exr",
            "-o (the merge job's script)",
            "the OBJ",
        ),
        (
            "s.toml",
            "shot_0001.exr",
            "shot.exr",
            "-o (frame 1)",
            "the OBJ",
        ),
        (
            "s.toml",
            "shot_0000.exr",
            "new/../shot.exr",
            "-o (frame 0)",
            "the OBJ",
        ),
        (
            "s.toml",
            "parts/shot_t001_0000.exr",
            "shot.exr",
            "-o (band 1 of frame 0)",
            "the OBJ",
        ),
        (
            "s.toml",
            "logs",
            "shot.exr",
            "-o (the log folder)",
            "the OBJ",
        ),
        (
            "s.toml",
            "parts",
            "shot.exr",
            "-o (the parts folder)",
            "the OBJ",
        ),
    ];
    for (scene, mesh, out, file, role) in cases {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let scene = tiny_scene(d, scene, mesh);
        let before = snapshot(d);
        let output = farm(d, &scene, out, &[]);
        refused(&output, &[file, role, "that this run reads"], d, &before);
    }
}

#[test]
fn no_control_character_reaches_a_script() {
    for c in ['\n', '\r', '\t', '\u{1b}', '\u{7f}'] {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let scene = tiny_scene(d, "s.toml", "m.obj");
        let odd_scene = tiny_scene(d, &format!("s{c}x.toml"), "m.obj");
        let before = snapshot(d);
        let (name, folder) = (format!("a{c}b.exr"), format!("a{c}b/shot.exr"));
        let (partition, time, camera) = (format!("p{c}x"), format!("1:00{c}"), format!("a{c}b"));
        let cases: [(&Path, &str, Vec<&str>, &str); 6] = [
            (&scene, &name, vec![], "-o"),
            (&scene, &folder, vec![], "-o"),
            (&odd_scene, "shot.exr", vec![], "the scene"),
            (
                &scene,
                "shot.exr",
                vec!["--partition", &partition],
                "--partition",
            ),
            (&scene, "shot.exr", vec!["--time", &time], "--time"),
            (
                &scene,
                "shot.exr",
                vec!["--", "--camera", &camera],
                "the render options after --",
            ),
        ];
        for (scene, out, more, option) in cases {
            let output = farm(d, scene, out, &more);
            refused(&output, &[option, "control character"], d, &before);
        }
    }
}

#[test]
fn sbatch_lines_hold_only_letters_digits_and_plain_marks() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = tiny_scene(d, "s.toml", "m.obj");
    let before = snapshot(d);
    let cases = [
        ("--partition", "two words"),
        ("--partition", "gpu#x"),
        ("--partition", "$(touch pwned)"),
        ("--partition", "'quoted'"),
        ("--partition", ""),
        ("--time", "1:00 --x"),
        ("--time", "1:00\\"),
        ("--time", "é"),
    ];
    for (option, value) in cases {
        let output = farm(d, &scene, "shot.exr", &[option, value]);
        refused(&output, &[option, "letters, digits"], d, &before);
    }
    // Slurm reads a log path holding a backslash as one without %A and %a.
    let output = farm(d, &scene, "back\\slash/shot.exr", &[]);
    refused(&output, &["-o", "backslash"], d, &before);
}

/// Names with every character that means something to a shell or to Slurm's file names.
const CORPUS: [&str; 15] = [
    "plain",
    "two words",
    "it's \"quoted\"",
    "$(touch pwned)",
    "`touch pwned`",
    "a;touch pwned;b",
    "a&&touch pwned",
    "a|tee pwned",
    "été ☃ 🎬",
    "%A_%a 100%",
    "-dash",
    "*?[x]{a,b}",
    "~tilde",
    "#hash !bang",
    "x=y $HOME ${PATH}",
];

/// Runs `script` with bash in `dir`, as Slurm runs it (`SLURM_ARRAY_TASK_ID` for a task).
fn run_script(dir: &Path, script: &Path, task: Option<u64>) {
    let mut command = Command::new("bash");
    command.arg(script).current_dir(dir);
    if let Some(task) = task {
        command.env("SLURM_ARRAY_TASK_ID", task.to_string());
    }
    let out = command.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{}: {stderr}", script.display());
}

/// A fake `sbatch` in `bin` that appends its arguments to `calls` (each ended by a NUL, each call
/// by a newline) and prints job id 42.
fn fake_sbatch(bin: &Path, calls: &Path) {
    fs::create_dir_all(bin).unwrap();
    let sbatch = bin.join("sbatch");
    let text = format!(
        "#!/bin/bash\nprintf '%s\\0' \"$@\" >> '{}'\necho >> '{}'\necho 42\n",
        calls.display(),
        calls.display()
    );
    fs::write(&sbatch, text).unwrap();
    use std::os::unix::fs::PermissionsExt;
    fs::set_permissions(&sbatch, fs::Permissions::from_mode(0o755)).unwrap();
}

/// The calls recorded by [`fake_sbatch`], each as its arguments, `--parsable` left out.
fn sbatch_calls(calls: &Path) -> Vec<Vec<String>> {
    let text = fs::read_to_string(calls).unwrap();
    let mut recorded = Vec::new();
    for call in text.split_terminator('\n') {
        let words = call.split_terminator('\0').map(String::from);
        recorded.push(words.filter(|w| w != "--parsable").collect());
    }
    recorded
}

/// The quatrace binary, linked (or copied) to `path`: the scripts name the binary they were
/// written by.
fn binary_at(path: &Path) -> PathBuf {
    fs::create_dir_all(path.parent().unwrap()).unwrap();
    let built = Path::new(env!("CARGO_BIN_EXE_quatrace"));
    if fs::hard_link(built, path).is_err() {
        fs::copy(built, path).unwrap();
    }
    path.to_path_buf()
}

#[test]
fn the_scripts_and_the_submit_line_run_exactly_their_commands_whatever_the_names() {
    for name in CORPUS {
        let work = tempfile::tempdir().unwrap();
        let (root, aside) = (work.path().join("root"), work.path().join("aside"));
        let folder = root.join(name);
        let binary = binary_at(&folder.join("bin").join(name));
        let scene = tiny_scene(&folder, &format!("{name}.toml"), "m.obj");
        let dir = folder.join(format!("out {name}"));
        let out = dir.join(format!("{name}.exr"));
        let farm = Command::new(&binary)
            .args(["farm", "slurm"])
            .arg(&scene)
            .args(["--frames", "0..1", "--tiles", "2", "-o"])
            .arg(&out)
            .current_dir(&root)
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&farm.stdout);
        assert!(
            farm.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&farm.stderr)
        );

        // Each task writes its part and nothing else; the merge job, the two frames.
        let relative = |path: PathBuf| path.strip_prefix(&root).unwrap().to_path_buf();
        let render = dir.join(format!("{name}.render.sbatch"));
        for task in 0..4 {
            let before = tree(&root);
            run_script(&root, &render, Some(task));
            let part = format!("{name}_t{:03}_{:04}.exr", task % 2, task / 2);
            let new: Vec<_> = tree(&root).difference(&before).cloned().collect();
            assert_eq!(
                new,
                [relative(dir.join("parts").join(part))],
                "{name}: task {task}"
            );
        }
        let before = tree(&root);
        run_script(&root, &dir.join(format!("{name}.merge.sbatch")), None);
        let frames = ["0000", "0001"].map(|f| dir.join(format!("{name}_{f}.exr")));
        let new: Vec<_> = tree(&root).difference(&before).cloned().collect();
        assert_eq!(new, frames.clone().map(relative), "{name}: the merge job");
        let whole = aside.join("whole.exr");
        let rendered = Command::new(&binary)
            .arg("render")
            .arg(&scene)
            .args(["--frames", "0..1", "-q", "-o"])
            .arg(&whole)
            .output()
            .unwrap();
        assert!(rendered.status.success());
        for (frame, f) in frames.iter().zip(["0000", "0001"]) {
            let whole = fs::read(aside.join(format!("whole_{f}.exr"))).unwrap();
            assert!(fs::read(frame).unwrap() == whole, "{name}: frame {f}");
        }

        // The printed submit line, pasted into bash, runs sbatch with these very words, and so
        // does --submit; neither runs anything else.
        let (bin, calls) = (aside.join("bin"), aside.join("calls"));
        fake_sbatch(&bin, &calls);
        let line = said
            .lines()
            .find_map(|l| l.strip_prefix("submit with: "))
            .unwrap();
        let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap());
        let before = snapshot(&root);
        let pasted = Command::new("bash")
            .args(["-c", line])
            .current_dir(&root)
            .env("PATH", &path)
            .output()
            .unwrap();
        assert!(pasted.status.success(), "{name}: {line}");
        assert!(
            snapshot(&root) == before,
            "{name}: the submit line wrote files: {line}"
        );
        let escaped = |path: PathBuf| path.to_str().unwrap().replace('%', "%%");
        let logs = escaped(dir.join("logs").join(name));
        let expected = vec![
            vec![
                format!("--output={logs}_%A_%a.log"),
                render.display().to_string(),
            ],
            vec![
                "--dependency=afterok:42".to_string(),
                "--kill-on-invalid-dep=yes".to_string(),
                format!("--output={logs}_merge_%j.log"),
                dir.join(format!("{name}.merge.sbatch"))
                    .display()
                    .to_string(),
            ],
        ];
        assert_eq!(sbatch_calls(&calls), expected, "{name}: {line}");
        fs::remove_file(&calls).unwrap();
        let submitted = Command::new(&binary)
            .args(["farm", "slurm"])
            .arg(&scene)
            .args(["--frames", "0..1", "--tiles", "2", "--submit", "-o"])
            .arg(&out)
            .current_dir(&root)
            .env("PATH", &path)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&submitted.stdout);
        assert!(
            stdout.contains("array job 42, merge job 42"),
            "{name}: {stdout}"
        );
        assert!(snapshot(&root) == before, "{name}: --submit changed files");
        assert_eq!(sbatch_calls(&calls), expected, "{name}: --submit");
    }
}

#[test]
fn a_job_whose_tasks_would_fail_is_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = tiny_scene(d, "s.toml", "m.obj");
    let cases: [(&[&str], &str); 14] = [
        (
            &["--", "--quiet"],
            "'--quiet' cannot be used multiple times",
        ),
        (&["--", "-q"], "'--quiet' cannot be used multiple times"),
        (
            &["--", "--skip-existing"],
            "'--skip-existing' cannot be used multiple times",
        ),
        (
            &["--cpus-per-task", "2", "--", "--threads", "2"],
            "'--threads <THREADS>' cannot be used multiple times",
        ),
        (
            &["--", "--frames", "0..3"],
            "'--frames <A..B>' cannot be used multiple times",
        ),
        (
            &["--", "-o", "x.exr"],
            "'--output <OUT.exr>' cannot be used multiple times",
        ),
        (&["--", "--frame", "2"], "'--frame <N>'"),
        (
            &["--", "--crop", "0,0,4,4"],
            "'--tile <K/N>' cannot be used with '--crop <X0,Y0,X1,Y1>'",
        ),
        (&["--", "--bogus"], "unexpected argument '--bogus'"),
        (&["--", "--png", "p.png"], "may not include --png"),
        (&["--", "--stats", "s.json"], "may not include --stats"),
        (
            &["--", "--channels", "Z", "--half"],
            "--half: none of the channels",
        ),
        (
            &["--tiles", "9"],
            "--tiles 9: the 16×8 image has only 8 rows",
        ),
        (
            &["--tiles", "5", "--", "--height", "4"],
            "--tiles 5: the 16×4 image has only 4 rows",
        ),
    ];
    let before = snapshot(d);
    for (more, says) in cases {
        let scene = scene.to_str().unwrap();
        let mut args = vec![
            "farm",
            "slurm",
            scene,
            "--frames",
            "0..1",
            "-o",
            "f/shot.exr",
        ];
        if !more.contains(&"--tiles") {
            args.extend(["--tiles", "2"]);
        }
        args.extend(more);
        refused(&quatrace(d, &args), &[says], d, &before);
    }
    // A scene that does not parse, and one that names a mesh file that is missing.
    fs::write(d.join("bad.toml"), "[image]\nwidth = \"wide\"\n").unwrap();
    fs::write(
        d.join("gone.toml"),
        "[[mesh]]\nname = \"m\"\npath = \"gone.obj\"\n",
    )
    .unwrap();
    let before = snapshot(d);
    for (scene, says) in [("bad.toml", "line 2, column 9"), ("gone.toml", "gone.obj")] {
        let output = farm(d, &d.join(scene), "f/shot.exr", &[]);
        refused(&output, &[scene, says], d, &before);
    }
}

#[test]
fn a_path_that_is_not_utf8_is_refused() {
    use std::os::unix::ffi::OsStrExt;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = tiny_scene(d, "s.toml", "m.obj");
    let odd = d.join(std::ffi::OsStr::from_bytes(b"odd\xff"));
    fs::create_dir(&odd).unwrap();
    let odd_scene = odd.join("s.toml");
    fs::copy(&scene, &odd_scene).unwrap();
    fs::copy(d.join("m.obj"), odd.join("m.obj")).unwrap();
    let before = snapshot(d);
    for (scene, out, says) in [
        (&scene, odd.join("shot.exr"), "-o"),
        (&odd_scene, d.join("shot.exr"), "the scene"),
    ] {
        let output = Command::new(env!("CARGO_BIN_EXE_quatrace"))
            .args(["farm", "slurm"])
            .arg(scene)
            .args(["--frames", "0..1", "-o"])
            .arg(&out)
            .current_dir(d)
            .output()
            .unwrap();
        refused(&output, &[says, "not UTF-8"], d, &before);
    }
}
