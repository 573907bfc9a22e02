//! The EXR for real pipelines: only the channels asked for, under each compositor's names, with the
//! miss value, compression and half floats chosen — and every value written is bit for bit that of
//! a full plain render.

mod common;
use common::*;
use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

/// Every channel, by its plain name, and its name in the blender and nuke layouts (as docs/exr.md
/// documents them).
const NAMES: [(&str, &str, &str); 11] = [
    ("R", "ViewLayer.Combined.R", "R"),
    ("G", "ViewLayer.Combined.G", "G"),
    ("B", "ViewLayer.Combined.B", "B"),
    ("A", "ViewLayer.Combined.A", "A"),
    ("Z", "ViewLayer.Depth.Z", "depth.Z"),
    ("N.X", "ViewLayer.Normal.X", "N.X"),
    ("N.Y", "ViewLayer.Normal.Y", "N.Y"),
    ("N.Z", "ViewLayer.Normal.Z", "N.Z"),
    ("id.instance", "ViewLayer.InstanceID.X", "id.instance"),
    ("id.primitive", "ViewLayer.PrimitiveID.X", "id.primitive"),
    ("distance", "ViewLayer.Distance.Z", "distance"),
];

/// The name of plain channel `plain` in `layout`.
fn named(plain: &str, layout: &str) -> &'static str {
    let (_, blender, nuke) = NAMES.iter().find(|n| n.0 == plain).unwrap();
    match layout {
        "blender" => blender,
        "nuke" => nuke,
        _ => NAMES.iter().find(|n| n.0 == plain).unwrap().0,
    }
}

/// Each channel's values as bits (floats through `to_bits`, ids as they are), by name.
fn bits(exr: &Exr) -> BTreeMap<String, Vec<u32>> {
    let floats = exr
        .channels
        .iter()
        .map(|(name, values)| (name.clone(), values.iter().map(|v| v.to_bits()).collect()));
    floats.chain(exr.ids.clone()).collect()
}

/// Renders with `method` (`render` or `raster`) and `extra` flags at 40×24 into `name`, and reads
/// the file back.
fn image(dir: &Path, method: &str, scene: &str, name: &str, extra: &[&str]) -> Exr {
    let mut args = vec![method, "-q", "-o", name, "--width", "40", "--height", "24"];
    if !scene.is_empty() {
        args.insert(1, scene);
    }
    args.extend_from_slice(extra);
    quatrace_ok(dir, &args);
    read_exr(&dir.join(name))
}

/// The path of `scenes/NAME`.
fn scene_file(name: &str) -> String {
    scenes_dir().join(name).to_string_lossy().into_owned()
}

/// The lit built-in default scene (lights, mirrors, textures, 4 samples: the tracer's colour path)
/// and an unlit one of many instances.
fn scenes() -> [String; 2] {
    [String::new(), scene_file("many_instances.toml")]
}

#[test]
fn each_channel_list_writes_exactly_those_channels_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let lists: [(&str, &[&str]); 6] = [
        ("Z", &["Z"]),
        ("R,G,B,A", &["R", "G", "B", "A"]),
        (
            "Z,N,id",
            &["Z", "N.X", "N.Y", "N.Z", "id.instance", "id.primitive"],
        ),
        ("distance,A", &["A", "distance"]),
        ("N.Y, id.primitive", &["N.Y", "id.primitive"]),
        ("G", &["G"]),
    ];
    for method in ["render", "raster"] {
        for scene in scenes() {
            let full = bits(&image(
                d,
                method,
                &scene,
                "full.exr",
                &["--aov", "distance"],
            ));
            assert_eq!(full.len(), 11);
            for layout in ["plain", "blender", "nuke"] {
                for (list, expected) in lists {
                    let flags = ["--channels", list, "--layout", layout];
                    let part = bits(&image(d, method, &scene, "part.exr", &flags));
                    let mut names: Vec<&str> = expected.iter().map(|c| named(c, layout)).collect();
                    names.sort();
                    let written: Vec<&str> = part.keys().map(String::as_str).collect();
                    let what = format!("{method} {scene:?} --channels {list} --layout {layout}");
                    assert_eq!(written, names, "{what}");
                    for channel in expected {
                        assert!(
                            part[named(channel, layout)] == full[*channel],
                            "{what}: {channel} differs from the full render"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn a_layout_renames_and_changes_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = &scene_file("rolled_camera.toml");
    let flags = ["--aov", "distance"];
    let plain = image(d, "render", scene, "plain.exr", &flags);
    let plain_camera = header_camera(&plain);
    assert_eq!(plain_camera["layout"].as_str(), Some("plain"));
    for layout in ["blender", "nuke"] {
        let exr = image(
            d,
            "render",
            scene,
            "l.exr",
            &["--layout", layout, "--aov", "distance"],
        );
        let (values, plain_values) = (bits(&exr), bits(&plain));
        for (plain_name, ..) in NAMES {
            let name = named(plain_name, layout);
            assert!(values[name] == plain_values[plain_name], "{layout}: {name}");
            assert_eq!(exr.types[name], plain.types[plain_name], "{layout}: {name}");
        }
        assert_eq!(exr.world_to_ndc, plain.world_to_ndc);
        assert_eq!(exr.world_to_camera, plain.world_to_camera);
        // The header differs in the layout's name only (and so in the image hash, and in the
        // pixel checksum, which covers the channels' names).
        let mut camera = header_camera(&exr);
        assert_eq!(camera["layout"].as_str(), Some(layout));
        camera.insert("layout".into(), "plain".into());
        for key in ["image_hash", "pixels_blake3"] {
            camera.insert(key.into(), plain_camera[key].clone());
        }
        assert_eq!(camera, plain_camera, "{layout}");
    }
}

#[test]
fn misses_hold_the_chosen_value_and_a_still_tells() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = &scene_file("many_instances.toml");
    let base = image(d, "render", scene, "inf.exr", &["--aov", "distance"]);
    let misses = base.channel("A").iter().filter(|&&a| a == 0.0).count();
    assert!(
        misses > 0 && misses < base.channel("A").len(),
        "some pixels miss"
    );
    for (flag, value) in [
        ("1e10", 1e10f32),
        ("0", 0.0),
        ("-1", -1.0),
        ("-inf", f32::NEG_INFINITY),
    ] {
        for method in ["render", "raster"] {
            let exr = image(
                d,
                method,
                scene,
                "m.exr",
                &["--aov", "distance", "--miss-value", flag],
            );
            let reference = if method == "render" {
                base.channels.clone()
            } else {
                image(d, method, scene, "r.exr", &["--aov", "distance"]).channels
            };
            let a = exr.channel("A");
            for channel in ["Z", "distance"] {
                for (k, (&v, &inf)) in exr
                    .channel(channel)
                    .iter()
                    .zip(&reference[channel])
                    .enumerate()
                {
                    let expected = if a[k] == 0.0 { value } else { inf };
                    assert_eq!(
                        v.to_bits(),
                        expected.to_bits(),
                        "{method} {flag} {channel}[{k}]"
                    );
                }
            }
            assert_eq!(exr.channel("A"), &reference["A"][..]);
            let camera = header_camera(&exr);
            assert_eq!(
                camera["miss_value"].as_float(),
                Some(f64::from(value)),
                "{flag}"
            );
            let miss = camera["miss"].as_str().unwrap();
            assert!(
                miss.contains(&format!("Z = distance = {value:?}")),
                "{miss}"
            );
        }
    }
    assert_eq!(
        header_camera(&base)["miss_value"].as_float(),
        Some(f64::INFINITY)
    );
}

#[test]
fn every_compression_keeps_every_value_and_the_bytes_are_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = &scene_file("many_instances.toml");
    let none = image(d, "render", scene, "none.exr", &["--compression", "none"]);
    assert_eq!(none.compression, "Uncompressed");
    assert_eq!(
        image(d, "render", scene, "default.exr", &[]).compression,
        "RLE"
    );
    let none_size = fs::metadata(d.join("none.exr")).unwrap().len();
    for (name, in_header) in [
        ("rle", "RLE"),
        ("zip", "ZIP16"),
        ("zips", "ZIP1"),
        ("piz", "PIZ"),
    ] {
        let file = format!("{name}.exr");
        let exr = image(d, "render", scene, &file, &["--compression", name]);
        assert_eq!(exr.compression, in_header);
        assert!(bits(&exr) == bits(&none), "{name} changed a value");
        let size = fs::metadata(d.join(&file)).unwrap().len();
        assert!(
            size < none_size,
            "{name}: {size} bytes, uncompressed {none_size}"
        );
        // The same bytes from one thread and from several.
        for threads in ["1", "3"] {
            let again = format!("{name}-{threads}.exr");
            image(
                d,
                "render",
                scene,
                &again,
                &["--compression", name, "--threads", threads],
            );
            assert!(
                fs::read(d.join(&again)).unwrap() == fs::read(d.join(&file)).unwrap(),
                "{name} at {threads} threads"
            );
        }
    }
}

#[test]
fn half_stores_colour_and_normals_only() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = &scene_file("rolled_camera.toml");
    let flags = ["--aov", "distance", "--layout", "blender"];
    let full = image(d, "render", scene, "full.exr", &flags);
    let half = image(
        d,
        "render",
        scene,
        "half.exr",
        &[&flags[..], &["--half"]].concat(),
    );
    for (plain, blender, _) in NAMES {
        let expected = match plain {
            "R" | "G" | "B" | "A" | "N.X" | "N.Y" | "N.Z" => "f16",
            "id.instance" | "id.primitive" => "u32",
            _ => "f32",
        };
        assert_eq!(half.types[blender], expected, "{plain}");
        if expected == "f16" {
            // Each half is the f32 value rounded to the nearest half.
            let rounded: Vec<f32> = full.channels[blender]
                .iter()
                .map(|&v| exr::prelude::f16::from_f32(v).to_f32())
                .collect();
            assert_eq!(half.channels[blender], rounded, "{plain}");
        } else {
            assert!(bits(&half)[blender] == bits(&full)[blender], "{plain}");
        }
    }
}

#[test]
fn depth_only_writes_no_preview_and_default_outputs_follow_the_channels() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    quatrace_ok(
        d,
        &[
            "render",
            "-q",
            "--width",
            "32",
            "--height",
            "20",
            "--channels",
            "Z",
        ],
    );
    assert!(d.join("out/render.exr").is_file());
    assert!(
        !d.join("out/render.png").exists(),
        "no colour, no default preview"
    );
    let exr = read_exr(&d.join("out/render.exr"));
    assert_eq!(exr.names(), ["Z"]);
    // An explicit preview is honoured: its colour is computed, but only Z is stored.
    quatrace_ok(
        d,
        &[
            "raster",
            "-q",
            "--width",
            "32",
            "--height",
            "20",
            "--channels",
            "Z",
            "-o",
            "z.exr",
            "--png",
            "z.png",
        ],
    );
    assert_eq!(read_exr(&d.join("z.exr")).names(), ["Z"]);
    assert_eq!(&fs::read(d.join("z.png")).unwrap()[1..4], b"PNG");
}
