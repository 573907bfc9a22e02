//! The memory estimate that `--memory-limit` is checked against, measured: on real runs of a
//! 1M-triangle sphere at 1920×1080, it bounds the process's peak resident memory (VmHWM) from above
//! and is at most twice it (measured: 1.54× for render, 1.59× for raster).

mod common;
use common::*;
use std::fs;
use std::path::Path;

#[test]
fn the_estimate_bounds_the_measured_peak_within_a_factor_of_two() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(
        dir.path().join("s.toml"),
        "[camera]\nposition = [0, 0, 4]\n[image]\nwidth = 1920\nheight = 1080\n\
         [[mesh]]\nname = \"s\"\nbuiltin = \"sphere\"\nsegments = 1000\nbumpy = true\n\
         [[instance]]\nmesh = \"s\"\n",
    )
    .unwrap();
    for command in ["render", "raster"] {
        quatrace_ok(
            dir.path(),
            &[command, "s.toml", "-q", "-o", "s.exr", "--stats", "s.json"],
        );
        let stats = assert_stats_keys(
            &dir.path().join("s.json"),
            &["memory_estimate_mib", "peak_rss_mib", "triangles"],
        );
        assert!(stats["triangles"].as_u64().unwrap() > 990_000);
        let estimate = stats["memory_estimate_mib"].as_f64().unwrap();
        let peak = stats["peak_rss_mib"].as_f64().unwrap();
        eprintln!("{command}: estimate {estimate:.0} MiB, peak {peak:.0} MiB");
        assert!(peak > 100.0, "{command}: a real run ({peak} MiB)");
        assert!(
            peak <= estimate && estimate <= 2.0 * peak,
            "{command}: estimate {estimate:.0} MiB against a peak of {peak:.0} MiB"
        );
    }
}

/// What a process takes beyond the memory a scene asks for: the program, its libraries and the
/// worker threads' stacks (a 16 × 16 render of the default scene peaks at about 12 MiB).
const SLACK: u64 = 24 << 20;

/// `gib` GiB in bytes.
fn gib(gib: f64) -> u64 {
    (gib * (1u64 << 30) as f64) as u64
}

/// A finished run: whether it succeeded, its stderr, and its peak resident memory in bytes.
struct Measured {
    success: bool,
    stderr: String,
    peak: u64,
}

/// Runs `quatrace` with `args` in `dir`, measuring the child's own peak resident memory
/// (`ru_maxrss` from `wait4`, which reaps it).
#[allow(clippy::zombie_processes)] // wait4 reaps the child
fn measured(dir: &Path, args: &[&str]) -> Measured {
    use std::io::Read;
    use std::os::unix::process::CommandExt;
    let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_quatrace"));
    command
        .args(args)
        .current_dir(dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped());
    // A hook before exec makes the standard library fork rather than vfork, so that the child's
    // `ru_maxrss` starts from this process's current resident memory (a few MiB), not from its
    // peak (which exec would carry over into the child's).
    unsafe { command.pre_exec(|| Ok(())) };
    let mut child = command.spawn().expect("the quatrace binary runs");
    let mut stderr = String::new();
    (child.stderr.take().unwrap())
        .read_to_string(&mut stderr)
        .unwrap();
    let (mut status, mut usage) = (0, unsafe { std::mem::zeroed::<libc::rusage>() });
    let pid = child.id() as libc::pid_t;
    assert_eq!(unsafe { libc::wait4(pid, &mut status, 0, &mut usage) }, pid);
    let peak = usage.ru_maxrss as u64 * 1024;
    eprintln!("quatrace {}: peak {} MiB", args.join(" "), peak >> 20);
    Measured {
        success: libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0,
        stderr,
        peak,
    }
}

/// Asserts that `run` failed with an error naming `field` and saying `says`, within `limit`.
fn assert_refused_within(run: &Measured, limit: u64, field: &str, says: &str) {
    assert!(!run.success, "accepted: {}", run.stderr);
    assert!(run.stderr.contains(field), "{}", run.stderr);
    assert!(run.stderr.contains(says), "{}", run.stderr);
    assert_within(run, limit);
}

/// Asserts that `run` peaked within `limit` (and the [`SLACK`]).
fn assert_within(run: &Measured, limit: u64) {
    assert!(
        run.peak <= limit + SLACK,
        "peak {} MiB above the limit of {} MiB: {}",
        run.peak >> 20,
        limit >> 20,
        run.stderr
    );
}

/// A glTF document of one triangle (positions in accessor 0, at `offset` of the buffer
/// `bin`, of `bin_length` bytes), looked at from a camera in front of it.
fn triangle_gltf(bin: &str, bin_length: u64, offset: u64) -> serde_json::Value {
    serde_json::json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1]}],
        "nodes": [{"mesh": 0}, {"camera": 0, "translation": [0.3, 0.3, 1.0]}],
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.01}}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                       "min": [0.0, 0.0, -2.0], "max": [1.0, 1.0, -2.0]}],
        "bufferViews": [{"buffer": 0, "byteOffset": offset, "byteLength": 36}],
        "buffers": [{"byteLength": bin_length, "uri": bin}]
    })
}

/// The triangle's positions, little-endian `f32`s.
fn triangle_bytes() -> Vec<u8> {
    [0.0f32, 0.0, -2.0, 1.0, 0.0, -2.0, 0.0, 1.0, -2.0]
        .iter()
        .flat_map(|f| f.to_le_bytes())
        .collect()
}

/// Writes `bytes` at `offset` of a file `length` bytes long (sparse: the rest takes no disk).
fn write_sparse(path: &Path, offset: u64, bytes: &[u8], length: u64) {
    use std::io::{Seek, SeekFrom, Write};
    let mut file = fs::File::create(path).unwrap();
    file.set_len(length).unwrap();
    file.seek(SeekFrom::Start(offset)).unwrap();
    file.write_all(bytes).unwrap();
}

/// A 1-bit PNG of 8192 × 4096 black texels at `path` (1.1 MB of file, 384 MiB of linear texels);
/// returns its size.
fn write_big_png(path: &Path) -> (u32, u32) {
    let (width, height) = (8192, 4096);
    let mut encoder = png::Encoder::new(fs::File::create(path).unwrap(), width, height);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::One);
    let mut writer = encoder.write_header().unwrap();
    writer
        .write_image_data(&vec![0; (width / 8 * height) as usize])
        .unwrap();
    writer.finish().unwrap();
    (width, height)
}

#[test]
fn an_obj_texture_that_would_pass_the_limit_is_left_out_before_it_is_decoded() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_big_png(&d.join("big.png"));
    fs::write(d.join("t.mtl"), "newmtl paint\nKd 1 1 1\nmap_Kd big.png\n").unwrap();
    fs::write(
        d.join("t.obj"),
        "mtllib t.mtl\nv -1 -1 0\nv 1 -1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nusemtl paint\n\
         f 1/1 2/2 3/3\n",
    )
    .unwrap();
    let args = [
        "render",
        "t.obj",
        "-q",
        "-o",
        "t.exr",
        "--memory-limit",
        "0.1",
    ];
    let run = measured(d, &args);
    assert!(run.success, "{}", run.stderr);
    assert!(
        run.stderr.contains("big.png left out") && run.stderr.contains("memory limit"),
        "{}",
        run.stderr
    );
    assert_within(&run, gib(0.1));
    // Within a limit that holds the texels, it is decoded and used.
    let mut args = args.to_vec();
    args[6] = "1";
    let run = measured(d, &args);
    assert!(
        run.success && !run.stderr.contains("left out"),
        "{}",
        run.stderr
    );
}

#[test]
fn a_texture_is_refused_from_its_header_when_decoding_it_would_pass_the_limit() {
    let dir = tempfile::tempdir().unwrap();
    let mut bin = triangle_bytes();
    bin.extend(
        [0.0f32, 0.0, 1.0, 0.0, 0.0, 1.0]
            .iter()
            .flat_map(|f| f.to_le_bytes()),
    );
    fs::write(dir.path().join("t.bin"), &bin).unwrap();
    let (width, height) = write_big_png(&dir.path().join("big.png"));
    let mut doc = triangle_gltf("t.bin", bin.len() as u64, 0);
    let uvs = serde_json::json!({"buffer": 0, "byteOffset": 36, "byteLength": 24});
    doc["bufferViews"].as_array_mut().unwrap().push(uvs);
    let uvs =
        serde_json::json!({"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC2"});
    doc["accessors"].as_array_mut().unwrap().push(uvs);
    doc["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"] = 1.into();
    doc["materials"] =
        serde_json::json!([{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]);
    doc["meshes"][0]["primitives"][0]["material"] = 0.into();
    doc["textures"] = serde_json::json!([{"source": 0}]);
    doc["images"] = serde_json::json!([{"uri": "big.png"}]);
    fs::write(dir.path().join("t.gltf"), doc.to_string()).unwrap();
    let limit = gib(0.1);
    let args = [
        "render",
        "t.gltf",
        "-q",
        "-o",
        "t.exr",
        "--memory-limit",
        "0.1",
    ];
    let run = measured(dir.path(), &args);
    assert_refused_within(&run, limit, "images[0]", "decoding its 8192 × 4096 texels");
    // Within a limit that holds the texels, the file renders, and the estimate counts them.
    let mut args = args.to_vec();
    args[6] = "1";
    args.extend(["--stats", "t.json"]);
    let run = measured(dir.path(), &args);
    assert!(run.success && run.stderr.is_empty(), "{}", run.stderr);
    let stats = assert_stats_keys(&dir.path().join("t.json"), &["memory_estimate_mib"]);
    let texels_mib = (width * height * 12) as f64 / (1 << 20) as f64;
    assert!(stats["memory_estimate_mib"].as_f64().unwrap() > texels_mib);
    assert_within(&run, gib(1.0));
}

#[test]
fn only_what_the_buffer_views_cover_is_read_from_a_buffer_file() {
    let dir = tempfile::tempdir().unwrap();
    // The triangle half way into a 1 GB buffer file, and the same triangle in a file of its own.
    let (length, offset) = (1_000_000_000, 500_000_004);
    write_sparse(
        &dir.path().join("big.bin"),
        offset,
        &triangle_bytes(),
        length,
    );
    let big = triangle_gltf("big.bin", length, offset);
    fs::write(dir.path().join("big.gltf"), big.to_string()).unwrap();
    fs::write(dir.path().join("t.bin"), triangle_bytes()).unwrap();
    let small = triangle_gltf("t.bin", 36, 0);
    fs::write(dir.path().join("t.gltf"), small.to_string()).unwrap();
    let limit = "0.1";
    let run = measured(
        dir.path(),
        &[
            "render",
            "big.gltf",
            "-q",
            "-o",
            "big.exr",
            "--memory-limit",
            limit,
        ],
    );
    assert!(run.success, "{}", run.stderr);
    assert_within(&run, gib(0.1));
    quatrace_ok(dir.path(), &["render", "t.gltf", "-q", "-o", "t.exr"]);
    let (a, b) = (
        read_exr(&dir.path().join("big.exr")),
        read_exr(&dir.path().join("t.exr")),
    );
    assert_eq!(a.channels, b.channels);
    assert!(a.channel("A").contains(&1.0), "the triangle is in view");
    // A view that covers the whole buffer is refused before it is read.
    let mut whole = big;
    whole["bufferViews"][0] = serde_json::json!({"buffer": 0, "byteLength": length});
    whole["accessors"][0]["byteOffset"] = offset.into();
    fs::write(dir.path().join("whole.gltf"), whole.to_string()).unwrap();
    let args = [
        "render",
        "whole.gltf",
        "-q",
        "-o",
        "w.exr",
        "--memory-limit",
        limit,
    ];
    let run = measured(dir.path(), &args);
    assert_refused_within(&run, gib(0.1), "buffers[0]", "reading the 1000000000 bytes");
}

#[test]
fn animation_keys_are_counted_for_every_channel_before_they_are_read() {
    let dir = tempfile::tempdir().unwrap();
    // 10⁴ keys that 1000 nodes' translation channels share: 160 kB of buffer, 10⁷ keys to read.
    let (keys, nodes) = (10_000, 1000);
    let mut bin = triangle_bytes();
    bin.extend((0..keys).flat_map(|k| (k as f32 / 24.0).to_le_bytes()));
    bin.extend(
        (0..keys)
            .flat_map(|k| [k as f32 * 1e-3, 0.0, 0.0])
            .flat_map(f32::to_le_bytes),
    );
    fs::write(dir.path().join("a.bin"), &bin).unwrap();
    let mut doc = triangle_gltf("a.bin", bin.len() as u64, 0);
    doc["scenes"][0]["nodes"] = (0..=nodes).collect::<Vec<_>>().into();
    doc["nodes"] = (0..nodes)
        .map(|n| serde_json::json!({"mesh": 0, "translation": [n, 0, 0]}))
        .chain([serde_json::json!({"camera": 0, "translation": [0.3, 0.3, 1.0]})])
        .collect();
    let times = 36 + 4 * keys;
    doc["bufferViews"] = serde_json::json!([
        {"buffer": 0, "byteLength": 36},
        {"buffer": 0, "byteOffset": 36, "byteLength": 4 * keys},
        {"buffer": 0, "byteOffset": times, "byteLength": 12 * keys}
    ]);
    let accessors = doc["accessors"].as_array_mut().unwrap();
    accessors.push(
        serde_json::json!({"bufferView": 1, "componentType": 5126, "count": keys,
        "type": "SCALAR", "min": [0.0], "max": [(keys - 1) as f32 / 24.0]}),
    );
    accessors.push(
        serde_json::json!({"bufferView": 2, "componentType": 5126, "count": keys, "type": "VEC3"}),
    );
    let channels: Vec<_> = (0..nodes)
        .map(|n| serde_json::json!({"sampler": 0, "target": {"node": n, "path": "translation"}}))
        .collect();
    doc["animations"] =
        serde_json::json!([{"samplers": [{"input": 1, "output": 2}], "channels": channels}]);
    fs::write(dir.path().join("a.gltf"), doc.to_string()).unwrap();
    let args = [
        "render",
        "a.gltf",
        "-q",
        "-o",
        "a.exr",
        "--memory-limit",
        "0.1",
    ];
    let run = measured(dir.path(), &args);
    assert_refused_within(&run, gib(0.1), "animations[0].channels[", "10000 key times");
}

/// A GLB file of `json` and its binary chunk `bin`.
fn glb(json: &serde_json::Value, bin: &[u8]) -> Vec<u8> {
    let pad = |mut bytes: Vec<u8>, with: u8| {
        bytes.resize(bytes.len().next_multiple_of(4), with);
        bytes
    };
    let (json, bin) = (
        pad(json.to_string().into_bytes(), b' '),
        pad(bin.to_vec(), 0),
    );
    let length = 12 + 8 + json.len() + 8 + bin.len();
    let mut out = b"glTF".to_vec();
    for word in [2, length as u32, json.len() as u32, 0x4E4F534A] {
        out.extend(word.to_le_bytes());
    }
    out.extend(json);
    out.extend(
        [bin.len() as u32, 0x004E4942]
            .iter()
            .flat_map(|w| w.to_le_bytes()),
    );
    out.extend(bin);
    out
}

#[test]
fn each_primitive_that_reads_a_shared_accessor_counts_it_again() {
    let dir = tempfile::tempdir().unwrap();
    // 200 primitives reading one accessor of 99,999 vertices: a 1.2 MB file, 2·10⁷ vertices.
    let vertices = 99_999u32;
    let bin: Vec<u8> = (0..vertices * 3)
        .flat_map(|k| ((k * 7919 % 1000) as f32 / 1000.0).to_le_bytes())
        .collect();
    let mut doc = triangle_gltf("", 0, 0);
    doc["buffers"] = serde_json::json!([{"byteLength": bin.len()}]);
    doc["bufferViews"][0]["byteLength"] = bin.len().into();
    doc["accessors"][0]["count"] = vertices.into();
    doc["accessors"][0]["min"] = serde_json::json!([0.0, 0.0, 0.0]);
    doc["accessors"][0]["max"] = serde_json::json!([1.0, 1.0, 1.0]);
    doc["meshes"][0]["primitives"] = (0..200)
        .map(|_| serde_json::json!({"attributes": {"POSITION": 0}}))
        .collect();
    fs::write(dir.path().join("s.glb"), glb(&doc, &bin)).unwrap();
    let args = [
        "render",
        "s.glb",
        "-q",
        "-o",
        "s.exr",
        "--memory-limit",
        "0.1",
    ];
    let run = measured(dir.path(), &args);
    assert_refused_within(
        &run,
        gib(0.1),
        "meshes[0].primitives[",
        "its 99999 vertices and 33333 triangles",
    );
}

#[test]
fn a_crop_is_estimated_by_its_own_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let estimate = |size: [&str; 2], window: &[&str]| {
        let mut args = vec!["render", "-q", "-o", "c.exr", "--stats", "c.json"];
        args.extend([
            "--memory-limit",
            "1",
            "--width",
            size[0],
            "--height",
            size[1],
        ]);
        args.extend(window);
        let run = measured(dir.path(), &args);
        assert!(run.success, "{}", run.stderr);
        assert_within(&run, gib(1.0));
        let stats = assert_stats_keys(&dir.path().join("c.json"), &["memory_estimate_mib"]);
        stats["memory_estimate_mib"].as_f64().unwrap()
    };
    // 16 × 16 pixels of a 32768 × 8192 frame (whose films would take 12 GiB) are estimated as
    // a 16 × 16 frame's.
    let crop = estimate(["32768", "8192"], &["--crop", "100,200,116,216"]);
    assert_eq!(crop, estimate(["16", "16"], &[]));
    let band = estimate(["32768", "8192"], &["--tile", "4095/4096"]);
    assert_eq!(band, estimate(["32768", "2"], &[]));
}

/// A scene of a built-in sphere of `segments`, placed by `instances` (TOML `[[instance]]` tables).
fn sphere_scene(segments: u32, instances: &str) -> String {
    format!(
        "[camera]\nposition = [0, 0, 40]\n[image]\nwidth = 64\nheight = 48\n\
         [[mesh]]\nname = \"s\"\nbuiltin = \"sphere\"\nsegments = {segments}\n{instances}"
    )
}

#[test]
fn an_inversion_is_refused_before_it_makes_more_than_the_limit_leaves_room_for() {
    let dir = tempfile::tempdir().unwrap();
    let inverted = |tolerance: &str| {
        format!(
            "[[instance]]\nmesh = \"s\"\n\
             inversion = {{ center = [0, 0, 1.5], radius = 1.0, tolerance = {tolerance} }}\n"
        )
    };
    // 2.1M triangles that need no subdivision, and 2 that need millions.
    fs::write(
        dir.path().join("s.toml"),
        sphere_scene(1448, &inverted("10.0")),
    )
    .unwrap();
    let plane = "[camera]\nposition = [0, 3, 6]\nlook_at = [0, 0, 0]\n\
                 [[mesh]]\nname = \"s\"\nbuiltin = \"plane\"\n";
    fs::write(
        dir.path().join("p.toml"),
        format!("{plane}{}", inverted("3e-6")),
    )
    .unwrap();
    for scene in ["s.toml", "p.toml"] {
        let args = [
            "render",
            scene,
            "-q",
            "-o",
            "s.exr",
            "--memory-limit",
            "0.1",
        ];
        let run = measured(dir.path(), &args);
        let says = "triangles that the memory limit of 0.10 GiB leaves room for";
        assert_refused_within(&run, gib(0.1), "instance[0].inversion.tolerance", says);
    }
}

#[test]
fn instances_with_the_same_inversion_of_a_mesh_share_one_inverted_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let instance = |k: usize| {
        format!(
            "[[instance]]\nmesh = \"s\"\ntranslation = [{}, {}, 0]\n\
             inversion = {{ center = [0, 0, 1.5], radius = 1.0, tolerance = 1e-4 }}\n",
            k % 20,
            k / 20
        )
    };
    let stats = |instances: usize| {
        let all: String = (0..instances).map(instance).collect();
        fs::write(dir.path().join("s.toml"), sphere_scene(32, &all)).unwrap();
        let args = ["render", "s.toml", "-q", "-o", "s.exr", "--stats", "s.json"];
        quatrace_ok(dir.path(), &args);
        let keys = ["mesh_triangles", "triangles"];
        let stats = assert_stats_keys(&dir.path().join("s.json"), &keys);
        keys.map(|key| stats[key].as_u64().unwrap())
    };
    let [sphere_and_inverted, inverted] = stats(1);
    assert!(
        inverted > 10_000,
        "{inverted} triangles: the sphere is subdivided"
    );
    assert_eq!(stats(200), [sphere_and_inverted, 200 * inverted]);
}

#[test]
fn keys_in_an_inline_array_load_within_ten_times_their_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let scene = "[[mesh]]\nname = \"c\"\nbuiltin = \"cube\"\n[[instance]]\nmesh = \"c\"\n\
                 [camera]\nposition = [0, 0, 5]\n";
    // 10⁵ keys of the camera, or of the instance (5.5 MB each).
    for (object, position) in [
        ("[camera]\n", "position"),
        ("[[instance]]\n", "translation"),
    ] {
        let mut text = scene.replacen(object, &format!("{object}keyframes = [\n"), 1);
        let keys: String = (0..100_000)
            .map(|k| {
                let z = 5.0 + k as f64 * 1e-5;
                format!("  {{ frame = {k}, {position} = [0.0, 0.0, {z:.6}] }},\n")
            })
            .collect();
        text = text.replacen("keyframes = [\n", &format!("keyframes = [\n{keys}]\n"), 1);
        fs::write(dir.path().join("k.toml"), &text).unwrap();
        let args = [
            "render", "k.toml", "-q", "-o", "k.exr", "--width", "32", "--height", "24",
        ];
        let run = measured(dir.path(), &args);
        assert!(run.success, "{}", run.stderr);
        assert_within(&run, 10 * text.len() as u64);
    }
}

#[test]
fn each_node_is_placed_once_and_a_deep_hierarchy_costs_no_memory_per_level() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("t.bin"), triangle_bytes()).unwrap();
    let write = |name: &str, nodes: String, roots: Vec<usize>| {
        let mut doc = triangle_gltf("t.bin", 36, 0);
        doc["nodes"] = serde_json::json!([]);
        doc["scenes"][0]["nodes"] = roots.into();
        doc.as_object_mut().unwrap().remove("cameras");
        let text = doc
            .to_string()
            .replacen("\"nodes\":[]", &format!("\"nodes\":[{nodes}]"), 1);
        fs::write(dir.path().join(name), text).unwrap();
    };
    // 20 nodes each naming the next twice: 2²⁰ paths to the last in 1 kB (refused at the first
    // node listed twice, nodes[1]).
    let twice: String = (1..=20)
        .map(|n| format!("{{\"children\":[{n},{n}]}},"))
        .collect();
    write("twice.gltf", twice + "{\"mesh\":0}", vec![0]);
    let args = [
        "render",
        "twice.gltf",
        "-q",
        "-o",
        "n.exr",
        "--memory-limit",
        "0.1",
    ];
    let run = measured(dir.path(), &args);
    assert_refused_within(&run, gib(0.1), "nodes[1]", "is reached a second time");
    // 100 chains of 1000 nodes, each with the mesh a step along its parent's: 10⁵ instances 1 to
    // 1000 nodes deep, in 6 MB (written as text: this process stays small).
    let chains: Vec<String> = (0..100_000)
        .map(|n| {
            let translation = match n % 1000 {
                0 => format!("[0,{},0]", n / 500),
                _ => "[1.5,0,0]".to_string(),
            };
            let children = match n % 1000 {
                999 => String::new(),
                _ => format!(",\"children\":[{}]", n + 1),
            };
            format!("{{\"mesh\":0,\"translation\":{translation}{children}}}")
        })
        .collect();
    write(
        "chains.gltf",
        chains.join(","),
        (0..100).map(|c| c * 1000).collect(),
    );
    drop(chains);
    let args = [
        "render",
        "chains.gltf",
        "-q",
        "-o",
        "n.exr",
        "--memory-limit",
        "0.1",
    ];
    let args = [&args[..], &["--stats", "n.json"]].concat();
    let run = measured(dir.path(), &args);
    assert!(run.success, "{}", run.stderr);
    assert_within(&run, gib(0.1));
    let stats = assert_stats_keys(&dir.path().join("n.json"), &["instances"]);
    assert_eq!(stats["instances"], 100_000);
}
