//! Fuzzes the OBJ-to-mesh path (the parallel plain reader, tobj and the checks), as a bare `.obj`
//! framed by the automatic camera, then renders what it accepts.
#![no_main]

mod exercise;
use libfuzzer_sys::fuzz_target;
use std::io::Write;

fuzz_target!(|data: &[u8]| {
    let mut file = tempfile::Builder::new().suffix(".obj").tempfile().unwrap();
    file.write_all(data).unwrap();
    if let Ok(scene) = quatrace::scene::Scene::load(file.path()) {
        exercise::exercise(scene);
    }
});
