//! Helpers for the whole-program tests: run the real binary, read back its EXR files.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The project's `scenes/` folder.
pub fn scenes_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
}

/// Every scene file (`*.toml`) in `scenes/`, sorted.
pub fn scene_files() -> Vec<PathBuf> {
    let mut scenes: Vec<PathBuf> = std::fs::read_dir(scenes_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    scenes.sort();
    scenes
}

/// Runs `quatrace` with `args` in `dir`.
pub fn quatrace(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_quatrace"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("the quatrace binary runs")
}

/// Runs `quatrace` and asserts success, returning its stderr.
pub fn quatrace_ok(dir: &Path, args: &[&str]) -> String {
    let out = quatrace(dir, args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "quatrace {args:?} failed: {stderr}");
    stderr
}

/// An EXR read back: size, each float channel by name, each 32-bit uint channel by name, and the
/// header's camera attributes.
pub struct Exr {
    pub width: usize,
    pub height: usize,
    pub channels: BTreeMap<String, Vec<f32>>,
    pub ids: BTreeMap<String, Vec<u32>>,
    /// Each channel's sample type: `f16`, `f32` or `u32`.
    pub types: BTreeMap<String, &'static str>,
    /// The compression named in the header.
    pub compression: String,
    /// `worldToNDC` (row-vector layout, as stored).
    pub world_to_ndc: Option<[f32; 16]>,
    /// `worldToCamera` (row-vector layout, as stored).
    pub world_to_camera: Option<[f32; 16]>,
    /// The `quatrace.camera` text attribute.
    pub quatrace_camera: Option<String>,
}

impl Exr {
    pub fn channel(&self, name: &str) -> &[f32] {
        self.channels
            .get(name)
            .unwrap_or_else(|| panic!("no channel {name}"))
    }

    pub fn id(&self, name: &str) -> &[u32] {
        self.ids
            .get(name)
            .unwrap_or_else(|| panic!("no id channel {name}"))
    }

    /// Every channel name, in the file's (alphabetical) order.
    pub fn names(&self) -> Vec<&str> {
        let mut names: Vec<&str> = self
            .channels
            .keys()
            .chain(self.ids.keys())
            .map(String::as_str)
            .collect();
        names.sort();
        names
    }
}

pub fn read_exr(path: &Path) -> Exr {
    use exr::prelude::*;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .expect("a readable EXR");
    let size = image.layer_data.size;
    let (mut channels, mut ids, mut types) = (BTreeMap::new(), BTreeMap::new(), BTreeMap::new());
    for c in &image.layer_data.channel_data.list {
        let name = c.name.to_string();
        let kind = match &c.sample_data {
            FlatSamples::F16(_) => "f16",
            FlatSamples::F32(_) => "f32",
            FlatSamples::U32(_) => "u32",
        };
        types.insert(name.clone(), kind);
        match &c.sample_data {
            FlatSamples::U32(values) => {
                ids.insert(name, values.clone());
            }
            samples => {
                channels.insert(name, samples.values_as_f32().collect());
            }
        }
    }
    let attributes = &image.layer_data.attributes;
    let quatrace_camera = attributes
        .other
        .get(&Text::from("quatrace.camera"))
        .map(|value| match value {
            exr::meta::attribute::AttributeValue::Text(text) => text.to_string(),
            other => panic!("quatrace.camera is {other:?}"),
        });
    Exr {
        width: size.width(),
        height: size.height(),
        channels,
        ids,
        types,
        compression: format!("{:?}", image.layer_data.encoding.compression),
        world_to_ndc: attributes.world_to_normalized_device,
        world_to_camera: attributes.world_to_camera,
        quatrace_camera,
    }
}

/// The `quatrace.camera` header attribute parsed as TOML.
pub fn header_camera(exr: &Exr) -> toml::Table {
    let text = exr
        .quatrace_camera
        .as_ref()
        .expect("a quatrace.camera attribute");
    text.parse().expect("the attribute is TOML")
}

/// The array of floats under `key` in a TOML table.
pub fn floats(table: &toml::Table, key: &str) -> Vec<f64> {
    table[key]
        .as_array()
        .unwrap_or_else(|| panic!("{key} is an array"))
        .iter()
        .map(|v| v.as_float().expect("a float"))
        .collect()
}

/// Reads a JSON file written by `--stats` and asserts that each of `keys` holds a number.
pub fn assert_stats_keys(path: &Path, keys: &[&str]) -> serde_json::Value {
    let stats: serde_json::Value =
        serde_json::from_slice(&std::fs::read(path).expect("the stats file is written")).unwrap();
    for key in keys {
        assert!(
            stats.get(key).is_some_and(|v| v.is_number()),
            "key {key} in {stats}"
        );
    }
    stats
}

/// An EXR's bytes with the 64 hex digits of its header's `image_hash` blanked: that hash tells
/// apart scene files and options that make the same pixels (a byte-order mark, a layout), so that
/// such files can be compared otherwise byte for byte.
pub fn without_image_hash(mut bytes: Vec<u8>) -> Vec<u8> {
    let key = b"image_hash = \"";
    let start = bytes
        .windows(key.len())
        .position(|w| w == key)
        .expect("a quatrace EXR header has an image_hash")
        + key.len();
    bytes[start..start + 64].fill(b'0');
    bytes
}

/// A TOML `[camera]` and `[image]` of `scene`'s camera numbers, at `width × height`.
pub fn camera_toml(scene: &quatrace::scene::Scene, width: u32, height: u32) -> String {
    let c = &scene.camera;
    let q = c.orientation.to_xyzw();
    format!(
        "[camera]\nposition = [{:?}, {:?}, {:?}]\nrotation = [{:?}, {:?}, {:?}, {:?}]\n\
         fov_y_deg = {:?}\n[image]\nwidth = {width}\nheight = {height}\n",
        c.position.x,
        c.position.y,
        c.position.z,
        q[0],
        q[1],
        q[2],
        q[3],
        c.fov_y.to_degrees(),
    )
}

/// `file` (a scene) rendered at 160 × 120 by its own camera into `out`, read back.
pub fn render_160x120(file: &Path, out: &Path) -> Exr {
    let dir = file.parent().unwrap();
    let (file, out) = (file.to_str().unwrap(), out.to_str().unwrap());
    let args = [
        "render", file, "-o", out, "--width", "160", "--height", "120", "-q",
    ];
    quatrace_ok(dir, &args);
    read_exr(Path::new(out))
}
