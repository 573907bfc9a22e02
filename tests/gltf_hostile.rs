//! Hostile glTF files, hand-made: each is refused with an error naming the file and its glTF path
//! (exit code 1, no panic, no image), or, where it is a valid file quatrace once refused (sparse
//! accessors, a URI inside the folder), renders as its dense equivalent does. The documents are
//! committed in `tests/gltf/hostile/` (`the_hostile_documents_are_committed`), seeds of the
//! `gltf_scene` fuzz target's corpus (docs/robustness.md) and checked by tests/gltf_validator.rs.

mod common;
use common::*;
use serde_json::{json, Value};
use std::fs;
use std::path::Path;

/// The triangle's corners, little-endian `f32`s: (0, 0, −2), (1, 0, −2), (0, 1, −2).
const CORNERS: [f32; 9] = [0.0, 0.0, -2.0, 1.0, 0.0, -2.0, 0.0, 1.0, -2.0];

fn le_bytes(floats: &[f32]) -> Vec<u8> {
    floats.iter().flat_map(|f| f.to_le_bytes()).collect()
}

fn data_uri(bytes: &[u8]) -> String {
    format!(
        "data:application/octet-stream;base64,{}",
        base64::encode(bytes)
    )
}

/// One triangle (accessor 0, buffer view 0 of buffer 0, embedded) seen by a camera in front of it,
/// changed by `patch`.
fn triangle(patch: impl FnOnce(&mut Value)) -> Value {
    let mut doc = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1]}],
        "nodes": [{"mesh": 0}, {"camera": 0, "translation": [0.3, 0.3, 1.0]}],
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.01}}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                       "min": [0.0, 0.0, -2.0], "max": [1.0, 1.0, -2.0]}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "buffers": [{"byteLength": 36, "uri": data_uri(&le_bytes(&CORNERS))}]
    });
    patch(&mut doc);
    doc
}

/// Appends `accessor` to the document's accessors, returning its index.
fn push(doc: &mut Value, key: &str, item: Value) -> usize {
    let items = doc[key].as_array_mut().unwrap();
    items.push(item);
    items.len() - 1
}

/// The triangle given an attribute `semantic` read from its positions' view, as an accessor of
/// `type_`, `component` and `count`.
fn with_attribute(semantic: &str, type_: &str, component: u32, count: u32) -> Value {
    triangle(|d| {
        let a = push(
            d,
            "accessors",
            json!({"bufferView": 0, "componentType": component, "count": count, "type": type_}),
        );
        d["meshes"][0]["primitives"][0]["attributes"][semantic] = a.into();
    })
}

/// The hostile documents: a name, the document, and what the error must say (its glTF path).
fn hostile_documents() -> Vec<(&'static str, Value, &'static str)> {
    let sparse = |count: usize, indices: &[u8]| {
        sparse_triangle(Some(&CORNERS), indices, 5121, count, &CORNERS[..3 * count])
    };
    let outside = |uri: &str| {
        let uri = uri.to_string();
        triangle(move |d| d["buffers"][0]["uri"] = uri.into())
    };
    vec![
        (
            "short TEXCOORD_0",
            with_attribute("TEXCOORD_0", "VEC2", 5126, 2),
            "meshes[0].primitives[0].attributes.TEXCOORD_0: accessor 1 has 2 elements, but \
             POSITION has 3",
        ),
        (
            "a count wrapping the byte arithmetic",
            triangle(|d| d["accessors"][0]["count"] = (1u64 << 62 | 4).into()),
            "accessors[0]: its 4611686018427387908 elements of 12 bytes",
        ),
        (
            "a stride shorter than an element",
            triangle(|d| d["bufferViews"][0]["byteStride"] = 4.into()),
            "bufferViews[0].byteStride: is 4, less than the 12 bytes",
        ),
        (
            "an image view wrapping its buffer's end",
            triangle(|d| {
                push(
                    d,
                    "bufferViews",
                    json!({"buffer": 0, "byteOffset": u64::MAX, "byteLength": 1}),
                );
                d["images"] = json!([{"bufferView": 1, "mimeType": "image/png"}]);
                d["textures"] = json!([{"source": 0}]);
                d["materials"] = json!([{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]);
                d["meshes"][0]["primitives"][0]["material"] = 0.into();
            }),
            "bufferViews[1]: its 1 bytes from byte 18446744073709551615 run past the end",
        ),
        (
            "sparse indices not increasing",
            sparse(3, &[0, 2, 1]),
            "accessors[0].sparse.indices: index 2 is 1; sparse indices must be strictly increasing",
        ),
        (
            "a sparse index past the count",
            sparse(2, &[0, 3]),
            "accessors[0].sparse.indices: index 1 is 3",
        ),
        (
            "more substitutions than elements",
            sparse_triangle(None, &[0, 1, 2, 3], 5121, 4, &[0.0; 12]),
            "accessors[0].sparse.count: is 4; it must be from 1 to the accessor's count, 3",
        ),
        (
            "sparse values past their view",
            sparse(3, &[0, 1, 2]).pipe(|d| d["bufferViews"][2]["byteLength"] = 24.into()),
            "accessors[0].sparse.values: its 3 elements of 12 bytes from byte 0 do not fit",
        ),
        (
            "JOINTS_0 of floats",
            with_attribute("JOINTS_0", "VEC4", 5126, 3),
            "attributes.JOINTS_0: accessor 1 must be [Vec4] of U8, U16",
        ),
        (
            "WEIGHTS_0 of plain bytes",
            with_attribute("WEIGHTS_0", "VEC4", 5121, 3),
            "attributes.WEIGHTS_0: accessor 1 must be [Vec4] of F32 or normalized U8, U16",
        ),
        (
            "NORMAL of plain shorts",
            with_attribute("NORMAL", "VEC3", 5122, 3),
            "attributes.NORMAL: accessor 1 must be [Vec3] of F32 or normalized I8, I16",
        ),
        (
            "a morph target of VEC2",
            triangle(|d| {
                let a = push(
                    d,
                    "accessors",
                    json!({"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC2"}),
                );
                d["meshes"][0]["primitives"][0]["targets"] = json!([{"POSITION": a}]);
            }),
            "meshes[0].primitives[0].targets[0].POSITION: accessor 1 must be [Vec3]",
        ),
        (
            "a morph target of fewer elements",
            triangle(|d| {
                let a = push(
                    d,
                    "accessors",
                    json!({"bufferView": 0, "componentType": 5126, "count": 2, "type": "VEC3"}),
                );
                d["meshes"][0]["primitives"][0]["targets"] = json!([{"NORMAL": a}]);
            }),
            "targets[0].NORMAL: accessor 1 has 2 elements, but POSITION has 3",
        ),
        (
            "fewer inverse bind matrices than joints",
            triangle(|d| {
                let a = push(
                    d,
                    "accessors",
                    json!({"bufferView": 0, "componentType": 5126, "count": 0, "type": "MAT4"}),
                );
                d["skins"] = json!([{"joints": [0, 1], "inverseBindMatrices": a}]);
            }),
            "skins[0].inverseBindMatrices: has 0 matrices for 2 joints",
        ),
        (
            "a joint that is no node",
            triangle(|d| d["skins"] = json!([{"joints": [0, 7]}])),
            "skins[0].joints[1]: node 7 does not exist (the file has 2)",
        ),
        (
            "weights for a mesh without morph targets",
            triangle(|d| {
                d["accessors"].as_array_mut().unwrap().push(
                    json!({"bufferView": 0, "componentType": 5126, "count": 9, "type": "SCALAR"}),
                );
                d["animations"] = json!([{
                    "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
                    "samplers": [{"input": 1, "output": 1}]}]);
            }),
            "animations[0].channels[0].target.node: animates the morph target weights of node 0",
        ),
        (
            "weights not one per target and key",
            triangle(|d| {
                let times = push(
                    d,
                    "accessors",
                    json!({"bufferView": 0, "componentType": 5126, "count": 4, "type": "SCALAR",
                           "min": [0.0], "max": [1.0]}),
                );
                let weights = push(
                    d,
                    "accessors",
                    json!({"bufferView": 0, "componentType": 5126, "count": 7, "type": "SCALAR"}),
                );
                d["meshes"][0]["primitives"][0]["targets"] = json!([{"POSITION": 0}, {"POSITION": 0}]);
                d["animations"] = json!([{
                    "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
                    "samplers": [{"input": times, "output": weights}]}]);
            }),
            "animations[0].channels[0].sampler.output: has 7 weights; 4 keys of 2 morph targets take 8",
        ),
        (
            "glTF 1.0",
            triangle(|d| d["asset"]["version"] = "1.0".into()),
            "asset.version: is \"1.0\"; quatrace reads glTF 2.x files",
        ),
        (
            "a later minimum version",
            triangle(|d| d["asset"]["minVersion"] = "2.1".into()),
            "asset.minVersion: is \"2.1\"",
        ),
        (
            "points only",
            triangle(|d| {
                let points = json!({"attributes": {"POSITION": 0}, "mode": 0});
                d["meshes"][0]["primitives"] = json!([points, points]);
            }),
            "scenes: the default scene places no triangle to draw: its 2 primitives are Points",
        ),
        (
            "a mesh without primitives",
            triangle(|d| d["meshes"][0]["primitives"] = json!([])),
            "the file has 1 meshes and no primitives",
        ),
        (
            "no indices",
            triangle(|d| {
                let a = push(
                    d,
                    "accessors",
                    json!({"bufferView": 0, "componentType": 5125, "count": 0, "type": "SCALAR"}),
                );
                d["meshes"][0]["primitives"][0]["indices"] = a.into();
            }),
            "accessors[1].count: is 0",
        ),
        (
            "two indices",
            triangle(|d| {
                let a = push(
                    d,
                    "accessors",
                    json!({"bufferView": 0, "componentType": 5121, "count": 2, "type": "SCALAR"}),
                );
                d["meshes"][0]["primitives"][0]["indices"] = a.into();
            }),
            "its 1 primitives are Triangles",
        ),
        (
            "a URI climbing out",
            outside("../../../etc/passwd"),
            "buffers[0].uri: the buffer 0 of the glTF's URI \"../../../etc/passwd\" climbs out",
        ),
        (
            "a percent-encoded URI climbing out",
            outside("sub/%2E%2E/%2e%2e/etc/passwd"),
            "buffers[0].uri: the buffer 0 of the glTF's URI \"sub/%2E%2E/%2e%2e/etc/passwd\" climbs out",
        ),
        (
            "an absolute URI",
            outside("/etc/passwd"),
            "buffers[0].uri: the buffer 0 of the glTF's URI \"/etc/passwd\" is an absolute path",
        ),
        (
            "an image URI climbing out",
            triangle(|d| {
                d["images"] = json!([{"uri": "../texture.png"}]);
                d["textures"] = json!([{"source": 0}]);
                d["materials"] = json!([{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]);
                d["meshes"][0]["primitives"][0]["material"] = 0.into();
            }),
            "images[0].uri: the image 0 of the glTF's URI \"../texture.png\" climbs out",
        ),
    ]
}

/// `patch` applied to a value, in a chain.
trait Pipe: Sized {
    fn pipe(mut self, patch: impl FnOnce(&mut Self)) -> Self {
        patch(&mut self);
        self
    }
}
impl Pipe for Value {}

/// Asserts that rendering `scene` in `dir` is refused, naming `file` and saying `says`.
fn assert_refused(dir: &Path, args: &[&str], file: &str, says: &str) {
    let _ = fs::remove_file(dir.join("x.exr"));
    let out = quatrace(dir, &[args, &["-o", "x.exr", "-q"]].concat());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
    assert!(
        stderr.contains(&format!("{file}: ")) && stderr.contains(says),
        "{args:?}: '{says}' in {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    assert!(!dir.join("x.exr").exists(), "{args:?}");
}

#[test]
fn hostile_documents_are_refused_naming_their_gltf_path() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (name, doc, says) in hostile_documents() {
        fs::write(d.join("bad.gltf"), doc.to_string()).unwrap();
        assert_refused(d, &["render", "bad.gltf"], "bad.gltf", says);
        // As a TOML scene's mesh, baked: the same error, after the TOML's field.
        fs::write(
            d.join("bad.toml"),
            "[[mesh]]\nname = \"m\"\npath = \"bad.gltf\"\n[[instance]]\nmesh = \"m\"\n",
        )
        .unwrap();
        assert_refused(d, &["raster", "bad.toml"], "bad.gltf", says);
        let _ = name;
    }
}

/// The red channel of `scene` rendered (32 × 24) in `dir`, with `extra` arguments.
fn red(dir: &Path, scene: &str, extra: &[&str]) -> Vec<f32> {
    let args = [
        "render", scene, "-o", "r.exr", "-q", "--width", "32", "--height", "24",
    ];
    quatrace_ok(dir, &[&args[..], extra].concat());
    read_exr(&dir.join("r.exr")).channel("R").to_vec()
}

/// The triangle with accessor 0 sparse: its base `base` (none: no buffer view, zeros), `count`
/// substitutions at the little-endian `indices` bytes (of component type `index_type`) by
/// `values`.
fn sparse_triangle(
    base: Option<&[f32]>,
    indices: &[u8],
    index_type: u32,
    count: usize,
    values: &[f32],
) -> Value {
    triangle(|d| {
        let mut bytes = le_bytes(base.unwrap_or(&CORNERS));
        let (indices_at, values_at) =
            (bytes.len(), bytes.len() + indices.len().next_multiple_of(4));
        bytes.extend(indices);
        bytes.resize(values_at, 0);
        bytes.extend(le_bytes(values));
        d["buffers"][0] = json!({"byteLength": bytes.len(), "uri": data_uri(&bytes)});
        d["bufferViews"] = json!([
            {"buffer": 0, "byteLength": 36},
            {"buffer": 0, "byteOffset": indices_at, "byteLength": indices.len()},
            {"buffer": 0, "byteOffset": values_at, "byteLength": 4 * values.len()}
        ]);
        let accessor = &mut d["accessors"][0];
        accessor["sparse"] = json!({"count": count,
            "indices": {"bufferView": 1, "componentType": index_type},
            "values": {"bufferView": 2}});
        if base.is_none() {
            accessor.as_object_mut().unwrap().remove("bufferView");
        }
    })
}

/// The triangle textured with tests/gltf/texture.png (clamped to its edges), its texture
/// coordinates `bytes` (little-endian, two `component`s a corner, at `stride`), `normalized` or
/// not; integer ones declare KHR_mesh_quantization.
fn textured_triangle(component: u32, normalized: bool, bytes: &[u8], stride: usize) -> Value {
    triangle(|d| {
        let png = fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/gltf/texture.png"));
        d["images"] =
            json!([{"uri": format!("data:image/png;base64,{}", base64::encode(png.unwrap()))}]);
        d["samplers"] = json!([{"wrapS": 33071, "wrapT": 33071}]);
        d["textures"] = json!([{"source": 0, "sampler": 0}]);
        d["materials"] = json!([{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]);
        let b = push(
            d,
            "buffers",
            json!({"byteLength": bytes.len(), "uri": data_uri(bytes)}),
        );
        let view = json!({"buffer": b, "byteLength": bytes.len(), "byteStride": stride});
        let v = push(d, "bufferViews", view);
        let accessor = json!({"bufferView": v, "componentType": component, "count": 3,
                              "type": "VEC2", "normalized": normalized});
        let a = push(d, "accessors", accessor);
        let primitive = &mut d["meshes"][0]["primitives"][0];
        primitive["material"] = 0.into();
        primitive["attributes"]["TEXCOORD_0"] = a.into();
        if component != 5126 {
            d["extensionsUsed"] = json!(["KHR_mesh_quantization"]);
            d["extensionsRequired"] = json!(["KHR_mesh_quantization"]);
        }
    })
}

/// Valid documents quatrace once refused, each with its plain equivalent: sparse accessors (the
/// triangle's corners substituted into zeros, indices as shorts; corners 0 and 2 over a base
/// where they are wrong, indices as bytes) and KHR_mesh_quantization's texture coordinates (each
/// integer type, normalised or not, against the floats they dequantise to; and once without the
/// extension declared).
fn equivalent_documents() -> Vec<(String, Value, Value)> {
    let wrong = [9.0, 9.0, 9.0, 1.0, 0.0, -2.0, 9.0, -9.0, 9.0];
    let corners_0_and_2 = [&CORNERS[..3], &CORNERS[6..]].concat();
    let dense = triangle(|_| {});
    let mut documents = vec![
        (
            "sparse_over_zeros".to_string(),
            sparse_triangle(None, &[0, 0, 1, 0, 2, 0], 5123, 3, &CORNERS),
            dense.clone(),
        ),
        (
            "sparse_over_a_base".to_string(),
            sparse_triangle(Some(&wrong), &[0, 2], 5121, 2, &corners_0_and_2),
            dense,
        ),
    ];
    // Component type, normalised, the bytes of an integer `k`, and the float it dequantises to
    // (glTF 2.0 §3.11: a third of the range, normalised; plain integers are themselves, and
    // clamped to the edge, so that a misread shows). Corners (0, 0), (k, 0), (0, k).
    let encodings: [(u32, bool, &[u8], f32); 6] = [
        (5121, true, &[85], 85.0 / 255.0),
        (5123, true, &[0x55, 0x55], 21845.0 / 65535.0),
        (5120, true, &[42], 42.0 / 127.0),
        (5122, true, &[0xaa, 0x2a], 10922.0 / 32767.0),
        (5121, false, &[1], 1.0),
        (5122, false, &[1, 0], 1.0),
    ];
    for (component, normalized, k, float) in encodings {
        let zero = vec![0; k.len()];
        // Each corner's two components, padded to 4 bytes (the specification's alignment).
        let corner = |u: &[u8], v: &[u8]| [u, v, &vec![0; 4 - 2 * k.len()]].concat();
        let bytes = [corner(&zero, &zero), corner(k, &zero), corner(&zero, k)].concat();
        let floats = le_bytes(&[0.0, 0.0, float, 0.0, 0.0, float]);
        let plain = if normalized { "normalized" } else { "plain" };
        documents.push((
            format!("texcoords_{component}_{plain}"),
            textured_triangle(component, normalized, &bytes, 4),
            textured_triangle(5126, false, &floats, 8),
        ));
    }
    // Quantized texture coordinates in a file that does not declare the extension: read all the
    // same, with a warning (tests/gltf_validator.rs checks that it names what the validator does).
    let (_, quantized, floats) = documents.last().unwrap().clone();
    let undeclared = quantized.pipe(|d| {
        let d = d.as_object_mut().unwrap();
        d.remove("extensionsUsed");
        d.remove("extensionsRequired");
    });
    documents.push(("texcoords_undeclared".to_string(), undeclared, floats));
    documents
}

/// Each of [`equivalent_documents`] renders exactly as its plain equivalent does (and each of
/// those shows something, so the test can tell).
#[test]
fn sparse_and_quantized_documents_render_as_their_plain_equivalents() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (name, doc, plain) in equivalent_documents() {
        fs::write(d.join("plain.gltf"), plain.to_string()).unwrap();
        let expected = red(d, "plain.gltf", &[]);
        assert!(
            expected.iter().filter(|&&r| r > 0.0).count() > 20,
            "{name} shows"
        );
        fs::write(d.join("doc.gltf"), doc.to_string()).unwrap();
        assert_eq!(red(d, "doc.gltf", &[]), expected, "{name}");
    }
    // A sparse base alone is another triangle, and the texture varies over the triangle (the
    // last plain document).
    let textured = red(d, "plain.gltf", &[]);
    let mut shades: Vec<u32> = textured.iter().map(|r| (r * 100.0) as u32).collect();
    shades.sort();
    shades.dedup();
    assert!(shades.len() > 3, "{} shades", shades.len());
    let wrong = [9.0, 9.0, 9.0, 1.0, 0.0, -2.0, 9.0, -9.0, 9.0];
    let base = triangle(|d| d["buffers"][0]["uri"] = data_uri(&le_bytes(&wrong)).into());
    fs::write(d.join("base.gltf"), base.to_string()).unwrap();
    fs::write(d.join("dense.gltf"), triangle(|_| {}).to_string()).unwrap();
    assert_ne!(red(d, "base.gltf", &[]), red(d, "dense.gltf", &[]));
}

/// A buffer outside the scene's folder is read with `--allow-outside-uris` (or the TOML's
/// `[gltf] allow_outside_uris = true`), and the image is the one its copy inside makes.
#[test]
fn outside_uris_are_read_when_allowed() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    fs::create_dir(d.join("scene")).unwrap();
    fs::write(d.join("t.bin"), le_bytes(&CORNERS)).unwrap();
    let doc = triangle(|d| d["buffers"][0]["uri"] = "../t.bin".into());
    fs::write(d.join("scene/t.gltf"), doc.to_string()).unwrap();
    let inside = triangle(|d| d["buffers"][0]["uri"] = "t.bin".into());
    fs::write(d.join("inside.gltf"), inside.to_string()).unwrap();
    let expected = red(d, "inside.gltf", &[]);
    assert_refused(d, &["render", "scene/t.gltf"], "t.gltf", "climbs out");
    assert_eq!(red(d, "scene/t.gltf", &["--allow-outside-uris"]), expected);
    let toml = |allow: &str| format!("[gltf]\npath = \"scene/t.gltf\"\n{allow}");
    fs::write(d.join("t.toml"), toml("")).unwrap();
    assert_refused(d, &["render", "t.toml"], "t.gltf", "climbs out");
    fs::write(d.join("t.toml"), toml("allow_outside_uris = true\n")).unwrap();
    assert_eq!(red(d, "t.toml", &[]), expected);
    // A TOML [[mesh]]'s glTF file: refused, or read with the flag.
    let mesh = "[[mesh]]\nname = \"m\"\npath = \"scene/t.gltf\"\n[[instance]]\nmesh = \"m\"\n";
    fs::write(d.join("m.toml"), mesh).unwrap();
    assert_refused(d, &["render", "m.toml"], "t.gltf", "climbs out");
    red(d, "m.toml", &["--allow-outside-uris"]);
}

/// A TOML `[gltf]` file may place nothing (its camera looking at the TOML's meshes), though the
/// same file alone, drawing nothing, is refused.
#[test]
fn a_gltf_shot_may_place_nothing_for_the_tomls_meshes() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let camera_only = triangle(|d| d["scenes"][0]["nodes"] = json!([1]));
    fs::write(d.join("camera.gltf"), camera_only.to_string()).unwrap();
    fs::write(d.join("tri.gltf"), triangle(|_| {}).to_string()).unwrap();
    assert_refused(
        d,
        &["render", "camera.gltf"],
        "camera.gltf",
        "none of its nodes places a mesh",
    );
    let toml = "[gltf]\npath = \"camera.gltf\"\n[[mesh]]\nname = \"m\"\npath = \"tri.gltf\"\n\
                [[instance]]\nmesh = \"m\"\n";
    fs::write(d.join("t.toml"), toml).unwrap();
    // The file's camera is the triangle file's own: the same image.
    assert_eq!(red(d, "t.toml", &[]), red(d, "tri.gltf", &[]));
}

/// Every hostile document, and every one of [`equivalent_documents`], is committed in
/// `tests/gltf/hostile/` as the test writes it (run with `QUATRACE_WRITE_HOSTILE=1` to refresh
/// them).
#[test]
fn the_hostile_documents_are_committed() {
    let folder = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/gltf/hostile");
    let write = std::env::var_os("QUATRACE_WRITE_HOSTILE").is_some();
    let hostile = (hostile_documents().into_iter()).map(|(name, doc, _)| (name.to_string(), doc));
    let equivalent = (equivalent_documents().into_iter()).map(|(name, doc, _)| (name, doc));
    for (name, doc) in hostile.chain(equivalent) {
        let name = name.replace(|c: char| !c.is_ascii_alphanumeric(), "_");
        let file = folder.join(format!("{name}.gltf"));
        if write {
            fs::create_dir_all(&folder).unwrap();
            fs::write(&file, doc.to_string()).unwrap();
        }
        let committed = fs::read_to_string(&file).unwrap_or_default();
        assert_eq!(
            committed,
            doc.to_string(),
            "{} is not the test's",
            file.display()
        );
    }
}

/// A KHR_mesh_quantization file made by gltfpack (`tests/gltf/make_quantized.sh`: positions as
/// 14-bit unsigned shorts, normals as normalised bytes) renders the depths of its original within
/// the quantisation's error, derived so:
///
/// - gltfpack maps the mesh's bounding box onto integers 0‥2¹⁴−1 on one grid for every axis, of
///   step `s` (the dequantising node's scale, read from the file: `s = L / (2¹⁴ − 1)` for the
///   box's longest side `L`), rounding to the nearest, so each vertex moves by at most `s / 2` per
///   axis (checked here vertex by vertex, plus the f32 rounding of either position,
///   `2⁻²⁴ |p|`), at most `ε = √3 · s / 2` in all;
/// - a pixel whose centre ray hits a triangle at parameter `t` (unit direction `w`, geometric
///   normal `n`), with its neighbours on the same triangle (so the moved triangle, whose edges
///   move by far less than a pixel, is hit too, at barycentrics `b'`), hits the moved one at `t'`
///   with `(t' − t)(n·w) = n·Σ b'ᵢ δᵢ`, so `|t' − t| ≤ ε / |n·w|`, and the planar depth
///   `d = t (w·F)` moves by at most `ε (w·F) / |n·w|` (`w·F = Z / distance`), plus the f32
///   rounding of the two depths and of the intersections' arithmetic, bounded by `2⁻²⁰ d`.
///
/// (docs/scenes.md quotes the bound.)
#[test]
fn a_quantized_file_renders_its_originals_depths_within_the_quantization_error() {
    use glam::DVec3;
    use quatrace::scene::Scene;
    let gltf = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/gltf");
    let (original, quantized) = (gltf.join("single.gltf"), gltf.join("single_quantized.glb"));
    let scenes = [&original, &quantized].map(|p| Scene::load(p).unwrap());
    let world = |scene: &Scene| -> Vec<DVec3> {
        let instance = &scene.instances[0];
        (scene.meshes[instance.mesh].positions.iter())
            .map(|p| instance.transform.world_from_local_point(p.as_dvec3()))
            .collect()
    };
    let [before, after] = [&scenes[0], &scenes[1]].map(world);
    let step = scenes[1].instances[0].transform.scale;
    assert!(
        step.x == step.y && step.y == step.z && step.x < 2e-4,
        "{step}"
    );
    let step = step.x;
    // Every vertex has its quantised copy within half a step per axis (and the f32 roundings).
    for p in &before {
        let rounding = 2.0 * f64::from(f32::EPSILON) / 2.0 * p.abs().max_element().max(1.0);
        let nearest = (after.iter())
            .map(|q| (*q - *p).abs().max_element())
            .fold(f64::INFINITY, f64::min);
        assert!(
            nearest <= step / 2.0 + rounding,
            "{p}: {nearest} > {}",
            step / 2.0
        );
    }
    let epsilon = 3f64.sqrt() * step / 2.0;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let render = |scene: &Path, out: &str| {
        let args = ["render", scene.to_str().unwrap(), "-o", out, "-q"];
        quatrace_ok(
            d,
            &[&args[..], &["--channels", "Z,distance,id.primitive"]].concat(),
        );
        read_exr(&d.join(out))
    };
    let (a, b) = (render(&original, "a.exr"), render(&quantized, "b.exr"));
    let (width, height) = (a.width, a.height);
    assert_eq!((width, height), (b.width, b.height));
    let camera = &scenes[0].camera;
    let mesh = &scenes[0].meshes[scenes[0].instances[0].mesh];
    let (ids, za, zb) = (a.id("id.primitive"), a.channel("Z"), b.channel("Z"));
    let interior = |x: usize, y: usize| {
        let k = y * width + x;
        (x > 0 && y > 0 && x + 1 < width && y + 1 < height)
            && (y - 1..=y + 1).all(|j| {
                (x - 1..=x + 1)
                    .all(|i| ids[j * width + i] == ids[k] && zb[j * width + i].is_finite())
            })
    };
    let (mut checked, mut largest_share) = (0, 0.0f64);
    for y in 0..height {
        for x in 0..width {
            let k = y * width + x;
            if !za[k].is_finite() || !interior(x, y) {
                continue;
            }
            let corners = mesh.triangles[ids[k] as usize].map(|v| before[v as usize]);
            let n = (corners[1] - corners[0])
                .cross(corners[2] - corners[0])
                .normalize();
            let w = camera.pixel_ray_direction(x as u32, y as u32).normalize();
            let (depth, forward) = (
                f64::from(za[k]),
                f64::from(za[k] / a.channel("distance")[k]),
            );
            let bound = epsilon * forward / n.dot(w).abs() + depth / f64::from(1u32 << 20);
            let error = (f64::from(zb[k]) - depth).abs();
            assert!(error <= bound, "pixel ({x}, {y}): {error} > {bound}");
            largest_share = largest_share.max(error / bound);
            checked += 1;
        }
    }
    assert!(checked > width * height / 10, "{checked} interior pixels");
    eprintln!("{checked} pixels; the largest error is {largest_share:.3} of its bound");
}
