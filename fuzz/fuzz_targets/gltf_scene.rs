//! Fuzzes the glTF reader (JSON or GLB, with the checks made before the `gltf` crate reads
//! anything), then renders what it accepts.
#![no_main]

mod exercise;
use libfuzzer_sys::fuzz_target;
use std::io::Write;

fuzz_target!(|data: &[u8]| {
    let suffix = if data.starts_with(b"glTF") { ".glb" } else { ".gltf" };
    let mut file = tempfile::Builder::new().suffix(suffix).tempfile().unwrap();
    file.write_all(data).unwrap();
    if let Ok(scene) = quatrace::scene::Scene::load(file.path()) {
        exercise::exercise(scene);
    }
});
