//! Fuzzes the TOML scene parser (meshes are built-ins, or OBJ paths that do not exist), then
//! renders what it accepts.
#![no_main]

mod exercise;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(scene) = quatrace::scene::Scene::from_toml(text, Path::new("fuzz.toml"), Path::new("/nonexistent")) {
        exercise::exercise(scene);
    }
});
