//! Helpers for the whole-program tests: run the real binary, read back its EXR files.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The project's `scenes/` folder.
pub fn scenes_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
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

/// An EXR read back: size and each channel by name.
pub struct Exr {
    pub width: usize,
    pub height: usize,
    pub channels: BTreeMap<String, Vec<f32>>,
}

impl Exr {
    pub fn channel(&self, name: &str) -> &[f32] {
        self.channels
            .get(name)
            .unwrap_or_else(|| panic!("no channel {name}"))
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
    let channels = image
        .layer_data
        .channel_data
        .list
        .iter()
        .map(|c| {
            (
                c.name.to_string(),
                c.sample_data.values_as_f32().collect::<Vec<f32>>(),
            )
        })
        .collect();
    Exr {
        width: size.width(),
        height: size.height(),
        channels,
    }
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
