//! glTF material factors and extensions on the Blender-made textured board
//! (`tests/gltf/textured.gltf`), edited: `KHR_texture_transform` against pre-transformed texture
//! coordinates, `KHR_materials_emissive_strength` against the factor it scales, factors out of
//! their range [0, 1] as errors naming them, and required extensions.

mod common;
use common::*;
use glam::{DMat3, DVec3};
use quatrace::scene::Scene;
use serde_json::{json, Value};
use std::fs;
use std::path::{Path, PathBuf};

fn gltf_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/gltf")
}

/// A temporary folder holding the board's buffer and texture, for edited copies of its JSON.
fn board_dir() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for file in ["textured.bin", "texture.png"] {
        fs::copy(gltf_dir().join(file), dir.path().join(file)).unwrap();
    }
    dir
}

fn board() -> Value {
    serde_json::from_slice(&fs::read(gltf_dir().join("textured.gltf")).unwrap()).unwrap()
}

/// `doc` written as `name` in `dir`: its path.
fn write(dir: &Path, name: &str, doc: &Value) -> PathBuf {
    let path = dir.join(name);
    fs::write(&path, serde_json::to_vec(doc).unwrap()).unwrap();
    path
}

/// `file` rendered at 160 × 120 by its own camera.
fn render(file: &Path) -> Exr {
    render_160x120(file, &file.with_extension("exr"))
}

/// The largest difference between the R, G and B channels of two renders.
fn colour_difference(a: &Exr, b: &Exr) -> f32 {
    ["R", "G", "B"]
        .iter()
        .flat_map(|c| {
            a.channel(c)
                .iter()
                .zip(b.channel(c))
                .map(|(x, y)| (x - y).abs())
        })
        .fold(0.0, f32::max)
}

/// `KHR_texture_transform`'s `T R S` (its specification's matrices, row-major there), by glam.
fn transform_matrix(offset: [f64; 2], rotation: f64, scale: [f64; 2]) -> DMat3 {
    let (s, c) = rotation.sin_cos();
    let t = DMat3::from_cols(DVec3::X, DVec3::Y, DVec3::new(offset[0], offset[1], 1.0));
    let r = DMat3::from_cols(DVec3::new(c, -s, 0.0), DVec3::new(s, c, 0.0), DVec3::Z);
    t * r * DMat3::from_diagonal(DVec3::new(scale[0], scale[1], 1.0))
}

#[test]
fn a_texture_transform_renders_as_the_pre_transformed_coordinates_do() {
    let (offset, rotation, scale) = ([0.25, 0.5], 0.5, [2.0, 3.0]);
    let dir = board_dir();
    let mut transformed = board();
    transformed["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["extensions"] = json!({
        "KHR_texture_transform": {"offset": offset, "rotation": rotation, "scale": scale}
    });
    transformed["extensionsUsed"] = json!(["KHR_texture_transform"]);
    let transformed = write(dir.path(), "transformed.gltf", &transformed);
    // The board's TEXCOORD_0 (4 × VEC2 at byte 96 of textured.bin) transformed here, in a copy.
    let mut bytes = fs::read(dir.path().join("textured.bin")).unwrap();
    let matrix = transform_matrix(offset, rotation, scale);
    for vertex in 0..4 {
        let at = 96 + 8 * vertex;
        let read = |at: usize| f64::from(f32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()));
        let uv = matrix * DVec3::new(read(at), read(at + 4), 1.0);
        bytes[at..at + 4].copy_from_slice(&(uv.x as f32).to_le_bytes());
        bytes[at + 4..at + 8].copy_from_slice(&(uv.y as f32).to_le_bytes());
    }
    fs::write(dir.path().join("moved.bin"), bytes).unwrap();
    let mut moved = board();
    moved["buffers"][0]["uri"] = json!("moved.bin");
    let moved = write(dir.path(), "moved.gltf", &moved);
    // The same corner coordinates (to the f32 rounding of the two computations)...
    let uvs = |file: &Path| {
        Scene::load(file).unwrap().meshes[0]
            .surface
            .corner_uvs
            .clone()
    };
    let (a, b) = (uvs(&transformed), uvs(&moved));
    for (a, b) in a.iter().flatten().zip(b.iter().flatten()) {
        assert!((*a - *b).abs().max_element() < 1e-6, "{a} vs {b}");
    }
    // ...and the same colours, unlike the untransformed board's.
    let (a, b) = (render(&transformed), render(&moved));
    assert!(
        colour_difference(&a, &b) < 1e-4,
        "{}",
        colour_difference(&a, &b)
    );
    let plain = render(&write(dir.path(), "plain.gltf", &board()));
    assert!(colour_difference(&a, &plain) > 0.1);
}

#[test]
fn a_texture_transform_chooses_the_coordinate_set_it_names() {
    let dir = board_dir();
    let mut doc = board();
    doc["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["extensions"] =
        json!({"KHR_texture_transform": {"texCoord": 1}});
    let file = write(dir.path(), "set1.gltf", &doc);
    let stderr = quatrace_ok(
        dir.path(),
        &[
            "render",
            file.to_str().unwrap(),
            "-o",
            "set1.exr",
            "--width",
            "16",
            "--height",
            "12",
        ],
    );
    assert!(
        stderr.contains("TEXCOORD_1, which the primitive does not have"),
        "{stderr}"
    );
}

/// The board with its material's emission `factor` times `strength`, a black base colour, and a
/// light (emission is shaded only in lit scenes), which the black board does not reflect.
fn emissive_board(dir: &Path, name: &str, factor: [f32; 3], strength: f32) -> PathBuf {
    let mut doc = board();
    doc["extensions"] = json!({"KHR_lights_punctual": {"lights": [{"type": "directional"}]}});
    doc["nodes"][1]["extensions"] = json!({"KHR_lights_punctual": {"light": 0}});
    let material = &mut doc["materials"][0];
    material["pbrMetallicRoughness"] = json!({"baseColorFactor": [0, 0, 0, 1]});
    material["emissiveFactor"] = json!(factor);
    material["extensions"] = json!({
        "KHR_materials_emissive_strength": {"emissiveStrength": strength}
    });
    write(dir, name, &doc)
}

#[test]
fn emissive_strength_scales_the_emission_exactly() {
    let dir = board_dir();
    let factor = [0.5, 0.25, 0.125];
    let one = emissive_board(dir.path(), "one.gltf", factor, 1.0);
    let eight = emissive_board(dir.path(), "eight.gltf", factor, 8.0);
    let emission = |file: &Path| Scene::load(file).unwrap().meshes[0].surface.materials[0].emission;
    assert_eq!(emission(&one).to_array(), factor);
    assert_eq!(emission(&eight).to_array(), [4.0, 2.0, 1.0]);
    let (a, b) = (render(&one), render(&eight));
    for c in ["R", "G", "B"] {
        let lit = a.channel(c).iter().filter(|x| **x > 0.0).count();
        assert!(lit > 1000, "{c}: {lit} lit pixels");
        for (x, y) in a.channel(c).iter().zip(b.channel(c)) {
            assert_eq!(8.0 * x, *y, "{c}");
        }
    }
}

#[test]
fn factors_out_of_their_range_are_errors_naming_them() {
    let dir = board_dir();
    let cases: [(&str, Value, &str); 6] = [
        (
            "baseColorFactor",
            json!([1e39, 0, 0, 1]),
            "materials[0].pbrMetallicRoughness.baseColorFactor",
        ),
        (
            "baseColorFactor",
            json!([-5, 0, 0, 1]),
            "materials[0].pbrMetallicRoughness.baseColorFactor",
        ),
        (
            "metallicFactor",
            json!(1.5),
            "materials[0].pbrMetallicRoughness.metallicFactor",
        ),
        (
            "roughnessFactor",
            json!(-0.5),
            "materials[0].pbrMetallicRoughness.roughnessFactor",
        ),
        (
            "emissiveFactor",
            json!([0, 2, 0]),
            "materials[0].emissiveFactor",
        ),
        (
            "emissiveStrength",
            json!(-1),
            "materials[0].extensions.KHR_materials_emissive_strength.emissiveStrength",
        ),
    ];
    for (k, (key, value, at)) in cases.into_iter().enumerate() {
        let mut doc = board();
        let material = &mut doc["materials"][0];
        match key {
            "emissiveFactor" => material[key] = value,
            "emissiveStrength" => {
                material["extensions"] = json!({"KHR_materials_emissive_strength": {key: value}})
            }
            _ => material["pbrMetallicRoughness"][key] = value,
        }
        let file = write(dir.path(), &format!("bad{k}.gltf"), &doc);
        let out = quatrace(
            dir.path(),
            &["render", file.to_str().unwrap(), "-o", "bad.exr"],
        );
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{key}: {stderr}");
        assert!(
            stderr.contains(at) && stderr.contains("not"),
            "{key}: {stderr}"
        );
    }
    // f32 noise above 1 is clamped, not refused.
    let mut doc = board();
    doc["materials"][0]["pbrMetallicRoughness"]["baseColorFactor"] = json!([1.0000001, 1, 1, 1]);
    let file = write(dir.path(), "noise.gltf", &doc);
    let diffuse = Scene::load(&file).unwrap().meshes[0].surface.materials[0].diffuse;
    assert_eq!(diffuse.to_array(), [1.0; 3]);
}

#[test]
fn a_required_extension_quatrace_does_not_read_is_an_error_naming_it() {
    let dir = board_dir();
    let mut doc = board();
    doc["extensionsUsed"] = json!(["KHR_texture_transform", "KHR_materials_volume"]);
    doc["extensionsRequired"] = json!(["KHR_texture_transform", "KHR_materials_volume"]);
    let file = write(dir.path(), "required.gltf", &doc);
    let out = quatrace(
        dir.path(),
        &["render", file.to_str().unwrap(), "-o", "r.exr"],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("extensionsRequired[1]") && stderr.contains("KHR_materials_volume"),
        "{stderr}"
    );
}
