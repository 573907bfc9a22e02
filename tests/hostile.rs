//! Inputs as a careless or hostile user gives them: byte-order marks, numbers too big for the
//! 32-bit pixels, meshes with nothing to draw, special files.

mod common;
use common::*;
use std::fs;
use std::path::Path;

const BOM: &str = "\u{feff}";

/// Renders `scene` in `dir` to `out` and returns the EXR's bytes.
fn render_bytes(dir: &Path, scene: &str, out: &str) -> Vec<u8> {
    quatrace_ok(
        dir,
        &[
            "render", scene, "-q", "-o", out, "--width", "48", "--height", "32",
        ],
    );
    without_image_hash(fs::read(dir.join(out)).unwrap())
}

/// A UTF-8 byte-order mark before an OBJ (plain, or with materials), an MTL or a TOML scene is not
/// part of the first line: each renders byte for byte as the same file without it.
#[test]
fn a_byte_order_mark_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let plain = "v -1 -1 -3\nv 1 -1 -3\nv 0 1 -3\nv 0 0 -2\nf 1 2 3\nf 1 2 4\n";
    let with_materials = format!("mtllib m.mtl\nusemtl red\n{plain}");
    let mtl = "newmtl red\nKd 0.9 0.1 0.1\n";
    for (name, obj) in [("plain", plain.to_string()), ("lit", with_materials)] {
        fs::write(d.join("m.mtl"), mtl).unwrap();
        fs::write(d.join(format!("{name}.obj")), &obj).unwrap();
        fs::write(d.join(format!("{name}-bom.obj")), format!("{BOM}{obj}")).unwrap();
        let without = render_bytes(d, &format!("{name}.obj"), "a.exr");
        let with = render_bytes(d, &format!("{name}-bom.obj"), "b.exr");
        assert!(with == without, "{name}: the BOM changed the render");
        let exr = read_exr(&d.join("b.exr"));
        assert!(exr.channel("A").contains(&1.0), "{name} draws");
        if name == "lit" {
            fs::write(d.join("m.mtl"), format!("{BOM}{mtl}")).unwrap();
            let mtl_bom = render_bytes(d, "lit.obj", "c.exr");
            assert!(
                mtl_bom == without,
                "a BOM before the MTL changed the render"
            );
        }
    }
    let scene = "[camera]\nposition = [0, 0, 4]\n[[mesh]]\nname = \"m\"\npath = \"plain.obj\"\n\
                 [[instance]]\nmesh = \"m\"\n";
    fs::write(d.join("s.toml"), scene).unwrap();
    fs::write(d.join("s-bom.toml"), format!("{BOM}{scene}")).unwrap();
    assert!(render_bytes(d, "s.toml", "a.exr") == render_bytes(d, "s-bom.toml", "b.exr"));
}

/// The strongest light accepted, a hair off a surface, saturates the pixels at the largest f32:
/// never +inf or NaN (before, `intensity = 1e300` passed validation and made +inf pixels).
#[test]
fn the_strongest_light_a_hair_off_a_surface_gives_finite_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = "[camera]\nposition = [0, 0, 5]\n[[mesh]]\nname = \"c\"\nbuiltin = \"cube\"\n\
                 color = [1e15, 1e15, 1e15]\n[[instance]]\nmesh = \"c\"\n\
                 [[light]]\ntype = \"point\"\nposition = [0, 0, 1.000000001]\nintensity = 1e30\n\
                 [[light]]\ntype = \"directional\"\ndirection = [0, 0, -1]\nintensity = 1e30\n";
    fs::write(d.join("s.toml"), scene).unwrap();
    quatrace_ok(
        d,
        &[
            "render", "s.toml", "-q", "-o", "o.exr", "--width", "24", "--height", "16",
        ],
    );
    let exr = read_exr(&d.join("o.exr"));
    for channel in ["R", "G", "B"] {
        let values = exr.channel(channel);
        assert!(
            values.iter().all(|v| v.is_finite()),
            "{channel}: {values:?}"
        );
        assert!(values.contains(&f32::MAX), "{channel} saturates");
    }
}

/// Runs quatrace in `dir`, failing the test (instead of hanging it) if it takes over 30 s.
fn quatrace_within_30s(dir: &Path, args: &[&str]) -> std::process::Output {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_quatrace"))
        .args(args)
        .current_dir(dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed().as_secs() > 30 {
            child.kill().unwrap();
            panic!("quatrace {args:?} blocked");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

fn make_fifo(path: &Path) {
    let made = std::process::Command::new("mkfifo")
        .arg(path)
        .status()
        .unwrap();
    assert!(made.success(), "mkfifo {}", path.display());
}

fn file_type(path: &Path) -> fs::FileType {
    fs::metadata(path).unwrap().file_type()
}

/// `-o` onto a character device (a `mknod` twin of /dev/null, never the real one) or a FIFO
/// writes to it directly and leaves it what it was: the rename of an atomic write would have
/// replaced it with a regular file. Several outputs may share the device.
#[test]
fn character_devices_and_fifos_are_written_to_not_replaced() {
    use std::os::unix::fs::FileTypeExt;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let null = d.join("null");
    let made = std::process::Command::new("mknod")
        .args([null.to_str().unwrap(), "c", "1", "3"])
        .status()
        .unwrap();
    assert!(made.success(), "mknod needs root (CI runs as root)");
    let args = ["render", "-q", "--width", "16", "--height", "8"];
    let out = quatrace_within_30s(d, &[&args[..], &["-o", "null", "--png", "null"]].concat());
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        file_type(&null).is_char_device(),
        "still a character device"
    );
    let fifo = d.join("pipe");
    make_fifo(&fifo);
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || fs::read(fifo).unwrap())
    };
    let out = quatrace_within_30s(d, &[&args[..], &["-o", "pipe"]].concat());
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = reader.join().unwrap();
    assert_eq!(
        &bytes[..4],
        &[0x76, 0x2f, 0x31, 0x01],
        "an EXR came through the FIFO"
    );
    assert!(file_type(&fifo).is_fifo(), "still a FIFO");
    let names: Vec<_> = fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 2, "no temporary file left: {names:?}");
    // A socket is neither: refused, untouched.
    let socket = d.join("socket");
    let _listener = std::os::unix::net::UnixListener::bind(&socket).unwrap();
    let out = quatrace_within_30s(d, &[&args[..], &["-o", "socket"]].concat());
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a regular file"));
    assert!(file_type(&socket).is_socket());
}

/// A FIFO as the scene, an OBJ, an MTL or a texture is refused at once (reading it would block
/// forever without a writer), and a symlink loop is called what it is.
#[test]
fn special_files_as_inputs_are_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    make_fifo(&d.join("fifo.toml"));
    make_fifo(&d.join("fifo.obj"));
    std::os::unix::fs::symlink("loop.obj", d.join("loop.obj")).unwrap();
    let mesh = |path: &str| {
        format!("[[mesh]]\nname = \"m\"\npath = \"{path}\"\n[[instance]]\nmesh = \"m\"\n")
    };
    fs::write(d.join("fifo_obj.toml"), mesh("fifo.obj")).unwrap();
    fs::write(d.join("loop_obj.toml"), mesh("loop.obj")).unwrap();
    let errors = [
        (
            "fifo.toml",
            "cannot read the scene: it is a FIFO, not a regular file",
        ),
        ("fifo.obj", "is a FIFO, not a regular file"),
        ("fifo_obj.toml", "mesh[0].path: the OBJ fifo.obj is a FIFO"),
        (
            "loop_obj.toml",
            "mesh[0].path: the OBJ loop.obj cannot be opened",
        ),
        ("loop.obj", "symbolic links"),
    ];
    for (scene, expected) in errors {
        let out = quatrace_within_30s(d, &["render", scene, "-q", "-o", "o.exr"]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{scene}: {stderr}");
        assert!(
            stderr.contains(expected),
            "{scene}: '{expected}' in {stderr}"
        );
    }
    // A FIFO as MTL or as map_Kd texture: a warning, and the mesh is drawn without it.
    make_fifo(&d.join("fifo.mtl"));
    make_fifo(&d.join("fifo.png"));
    let triangle = "v -1 -1 -3\nv 1 -1 -3\nv 0 1 -3\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n";
    fs::write(d.join("a.obj"), format!("mtllib fifo.mtl\n{triangle}")).unwrap();
    fs::write(d.join("t.mtl"), "newmtl t\nmap_Kd fifo.png\n").unwrap();
    fs::write(
        d.join("b.obj"),
        format!("mtllib t.mtl\nusemtl t\n{triangle}"),
    )
    .unwrap();
    for (obj, expected) in [
        ("a.obj", "fifo.mtl: the MTL is a FIFO"),
        ("b.obj", "fifo.png left out (it is a FIFO"),
    ] {
        let out = quatrace_within_30s(d, &["render", obj, "-q", "-o", "o.exr"]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{obj}: {stderr}");
        assert!(stderr.contains(expected), "{obj}: '{expected}' in {stderr}");
    }
}
