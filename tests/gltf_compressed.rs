//! Compressed glTF geometry, made by the real tools from the Blender-made test files
//! (`tests/gltf/make_compressed.sh`: gltfpack for `EXT_meshopt_compression`, gltf-pipeline for
//! `KHR_draco_mesh_compression`), against the uncompressed originals.
//!
//! **Lossless (meshopt without quantization or filters, `-noq`).** The vertex and index codecs
//! are exact, so the decoded triangles are the original ones: the same multiset of triangles, bit
//! for bit (gltfpack reorders vertices and triangles, so their order is not compared, and writes
//! −0 as +0), and the same depth map.
//!
//! **Lossy (Draco's quantization, `b` bits).** Draco quantizes each attribute over its range `L`,
//! the largest of its per-axis extents (`q = ⌊(v − min)·(2ᵇ − 1)/L + ½⌋`, decoded as
//! `min + q·L/(2ᵇ − 1)`), so every coordinate is off by at most `δ = L/(2ᵇ − 1)/2`, plus the
//! rounding of the f32 arithmetic (a few ulps of the coordinate): each original vertex has a
//! decoded one within `δ` on every axis, and each decoded one an original one. Every surface point
//! (a convex combination of its triangle's corners) then moves by at most `e = δ√3`; where the
//! surface is locally flat at that scale (not at a silhouette), the plane moves by at most `e`
//! along its normal `n`, so a ray of unit direction `d` meets it at most `e / |n·d|` further or
//! nearer, and the planar depth (the ray parameter times `d·N_view ≤ 1`) changes by at most
//! `e / |n·d|`, taking the smaller `|n·d|` of the two renders. Draco reorders vertices and
//! triangles, so depth maps are compared, not triangle ids.

mod common;
use common::*;
use glam::DVec3;
use quatrace::scene::Scene;
use std::path::{Path, PathBuf};

fn gltf_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/gltf")
}

fn load(name: &str) -> Scene {
    Scene::load(&gltf_dir().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Mesh `m`'s triangles, each starting at its smallest corner (its winding kept), as the bits
/// of their coordinates (−0 as +0: gltfpack writes it so), sorted.
fn triangles(scene: &Scene, m: usize) -> Vec<[[u32; 3]; 3]> {
    let mesh = &scene.meshes[m];
    let mut out: Vec<[[u32; 3]; 3]> = (mesh.triangles.iter())
        .map(|t| {
            let corners = t.map(|v| {
                mesh.positions[v as usize]
                    .to_array()
                    .map(|c| (c + 0.0).to_bits())
            });
            let first = (0..3).min_by_key(|&k| corners[k]).unwrap();
            [0, 1, 2].map(|k| corners[(first + k) % 3])
        })
        .collect();
    out.sort();
    out
}

/// gltfpack keeps the torus's node (it is animated) but bakes the cube's static one into its
/// vertices (in f32, which rounds), so the torus (mesh 1 of both) is the one compared there.
#[test]
fn meshopt_without_quantization_decodes_the_very_triangles_of_the_original() {
    for (original, compressed, m) in [
        ("single.gltf", "single_meshopt_noq.glb", 0),
        ("hierarchy.glb", "hierarchy_meshopt_noq.glb", 1),
    ] {
        let (a, b) = (
            triangles(&load(original), m),
            triangles(&load(compressed), m),
        );
        assert!(a.len() > 500);
        assert!(a == b, "{compressed}: its {} triangles differ", b.len());
    }
}

/// Streams in a buffer file beside the scene are read with the views that name them (only those
/// are read from a buffer file): the same triangles as from the GLB.
#[test]
fn streams_in_a_buffer_file_decode_as_in_a_glb() {
    for (separate, glb) in [
        ("single_meshopt_noq_separate.gltf", "single_meshopt_noq.glb"),
        ("single_draco_separate.gltf", "single_draco.glb"),
    ] {
        let (a, b) = (triangles(&load(separate), 0), triangles(&load(glb), 0));
        assert!(a.len() > 500 && a == b, "{separate}");
    }
}

/// The largest per-axis extent of `positions` (Draco's quantization range).
fn range(positions: &[glam::Vec3]) -> f64 {
    let (lo, hi) = positions.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(p.as_dvec3()), hi.max(p.as_dvec3())),
    );
    (hi - lo).max_element()
}

/// The largest, over `from`, of the per-axis (Chebyshev) distance to the nearest of `to`.
fn farthest_nearest(from: &[glam::Vec3], to: &[glam::Vec3]) -> f64 {
    let chebyshev =
        |a: glam::Vec3, b: glam::Vec3| (a.as_dvec3() - b.as_dvec3()).abs().max_element();
    (from.iter())
        .map(|&p| {
            to.iter()
                .map(|&q| chebyshev(p, q))
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max)
}

/// The per-axis error bound `δ = L/(2ᵇ − 1)/2` of `b`-bit quantization over range `L`, plus four
/// f32 ulps of the largest coordinate (the decoder's arithmetic).
fn quantization_bound(positions: &[glam::Vec3], bits: u32) -> f64 {
    let largest = positions
        .iter()
        .map(|p| p.abs().max_element())
        .fold(0.0, f32::max);
    range(positions) / f64::from((1u32 << bits) - 1) / 2.0 + 4.0 * f64::from(f32::EPSILON * largest)
}

#[test]
fn draco_vertices_lie_within_the_quantization_bound_of_the_originals() {
    for (stem, bits) in [("draco", 11), ("draco_p16", 16), ("draco_sequential", 11)] {
        for original in ["single.gltf", "hierarchy.glb"] {
            let name = format!("{}_{stem}.glb", original.split('.').next().unwrap());
            let (a, b) = (load(original), load(&name));
            assert_eq!(a.meshes.len(), b.meshes.len());
            let mut worst = 0.0f64;
            for (mesh, decoded) in a.meshes.iter().zip(&b.meshes) {
                let bound = quantization_bound(&mesh.positions, bits);
                let off = farthest_nearest(&mesh.positions, &decoded.positions);
                let back = farthest_nearest(&decoded.positions, &mesh.positions);
                assert!(
                    off <= bound && back <= bound,
                    "{name}: {off}, {back} > δ = {bound}"
                );
                assert_eq!(mesh.triangles.len(), decoded.triangles.len(), "{name}");
                worst = worst.max(off / bound);
            }
            // The bound is met with little room (the cube's corners, on the grid, are exact).
            assert!(
                worst > 0.5,
                "{name}: at most {worst} δ off: not {bits}-bit quantized?"
            );
        }
    }
}

/// `file` rendered at 160 × 120 by its own camera: its EXR.
fn render(file: &str) -> Exr {
    let out = std::env::temp_dir().join(format!(
        "quatrace-compressed-{}-{file}.exr",
        std::process::id()
    ));
    let exr = render_160x120(&gltf_dir().join(file), &out);
    std::fs::remove_file(&out).unwrap();
    exr
}

/// Whether pixel `k` and its 8 neighbours all hit something in `z`.
fn inside(z: &[f32], width: usize, k: usize) -> bool {
    let (i, j) = ((k % width) as isize, (k / width) as isize);
    let height = (z.len() / width) as isize;
    (-1..=1).all(|dj| {
        (-1..=1).all(|di| {
            let (x, y) = (i + di, j + dj);
            x >= 0
                && y >= 0
                && x < width as isize
                && y < height
                && z[(y * width as isize + x) as usize].is_finite()
        })
    })
}

/// Asserts that `compressed` renders depths within `e / |n·d|` of `original`'s at every pixel
/// whose 3 × 3 neighbourhood hits in both renders (not at a silhouette), with `n` the normal
/// of either render and `d` the unit ray direction; returns the largest `|ΔZ|·|n·d| / e`.
fn assert_depths_within(original: &str, compressed: &str, e: f64) -> f64 {
    let camera = load(original).camera.with_resolution(160, 120);
    let (original, decoded) = (render(original), render(compressed));
    let (za, zb) = (original.channel("Z"), decoded.channel("Z"));
    let normal = |exr: &Exr, k: usize| {
        DVec3::new(
            exr.channel("N.X")[k].into(),
            exr.channel("N.Y")[k].into(),
            exr.channel("N.Z")[k].into(),
        )
    };
    let (mut compared, mut worst) = (0, 0.0f64);
    for k in (0..za.len()).filter(|&k| inside(za, 160, k) && inside(zb, 160, k)) {
        let d = camera
            .pixel_ray_direction((k % 160) as u32, (k / 160) as u32)
            .normalize();
        let cos = normal(&original, k)
            .dot(d)
            .abs()
            .min(normal(&decoded, k).dot(d).abs());
        let difference = (f64::from(za[k]) - f64::from(zb[k])).abs();
        assert!(
            difference <= e / cos,
            "{compressed}: pixel {k}: |ΔZ| = {difference} > e/|n·d| = {}",
            e / cos
        );
        compared += 1;
        worst = worst.max(difference * cos / e);
    }
    assert!(
        compared > 2000,
        "{compressed}: only {compared} pixels inside"
    );
    worst
}

#[test]
fn draco_depths_agree_with_the_originals_within_the_quantization_bound() {
    let scene = load("single.gltf");
    let e = quantization_bound(&scene.meshes[0].positions, 11) * 3f64.sqrt();
    let worst = assert_depths_within("single.gltf", "single_draco.glb", e);
    // The depths do differ (the file is quantized), by a good part of the bound.
    assert!(worst > 0.05, "the largest |ΔZ|·|n·d|/e is {worst}");
}

/// gltfpack's quantization (`-c`: 14-bit positions; `-cc` more compression, with filters): the
/// integer positions `q` are placed by the node's scale `s` (`p ≈ t + s q`, `q` rounded), so each
/// coordinate is off by at most `s/2`, and depths by at most `(s/2)√3 / |n·d|` as for Draco.
#[test]
fn quantized_meshopt_depths_agree_within_the_quantization_bound() {
    for file in ["single_meshopt.glb", "single_meshopt_cc.glb"] {
        let (json, _) = read_glb(file);
        let s = json["nodes"][0]["scale"][0].as_f64().unwrap();
        let e = (s / 2.0 + 4.0 * f64::from(f32::EPSILON)) * 3f64.sqrt();
        let worst = assert_depths_within("single.gltf", file, e);
        assert!(worst > 0.05, "{file}: the largest |ΔZ|·|n·d|/e is {worst}");
    }
}

#[test]
fn meshopt_without_quantization_renders_the_same_depths() {
    let (a, b) = (render("single.gltf"), render("single_meshopt_noq.glb"));
    assert_eq!(a.channel("Z"), b.channel("Z"));
}

/// A GLB's JSON and BIN chunks.
fn read_glb(name: &str) -> (serde_json::Value, Vec<u8>) {
    let glb = std::fs::read(gltf_dir().join(name)).unwrap();
    let word = |at: usize| u32::from_le_bytes(glb[at..at + 4].try_into().unwrap()) as usize;
    let json_end = 20 + word(12);
    let json = serde_json::from_slice(&glb[20..json_end]).unwrap();
    (
        json,
        glb[json_end + 8..json_end + 8 + word(json_end)].to_vec(),
    )
}

/// `json` and `bin` as a GLB file in `dir`: its path.
fn write_glb(dir: &Path, name: &str, json: &serde_json::Value, bin: &[u8]) -> PathBuf {
    let pad = |mut bytes: Vec<u8>, with: u8| {
        bytes.resize(bytes.len().div_ceil(4) * 4, with);
        bytes
    };
    let (json, bin) = (
        pad(serde_json::to_vec(json).unwrap(), b' '),
        pad(bin.to_vec(), 0),
    );
    let mut glb = b"glTF".to_vec();
    for word in [2, 28 + json.len() + bin.len(), json.len(), 0x4e4f534a] {
        glb.extend((word as u32).to_le_bytes());
    }
    glb.extend(&json);
    glb.extend((bin.len() as u32).to_le_bytes());
    glb.extend(0x004e4942u32.to_le_bytes());
    glb.extend(&bin);
    let path = dir.join(name);
    std::fs::write(&path, glb).unwrap();
    path
}

/// `file` rendered with `extra` flags must fail, naming `at`: its message.
fn refused(file: &Path, extra: &[&str], at: &str) -> String {
    let args = [
        "render",
        file.to_str().unwrap(),
        "-o",
        "out.exr",
        "--width",
        "8",
        "--height",
        "6",
    ];
    let out = quatrace(file.parent().unwrap(), &[&args[..], extra].concat());
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(at) && !stderr.contains("panicked"),
        "{at}: {stderr}"
    );
    stderr
}

#[test]
fn damaged_or_hostile_compressed_files_are_errors_naming_the_gltf_path() {
    let dir = tempfile::tempdir().unwrap();
    let (meshopt, meshopt_bin) = read_glb("single_meshopt_noq.glb");
    // A fallback buffer claiming 1 TB is refused from the budget before it is allocated.
    let mut doc = meshopt.clone();
    doc["buffers"][1]["byteLength"] = serde_json::json!(1u64 << 40);
    let file = write_glb(dir.path(), "huge.glb", &doc, &meshopt_bin);
    let message = refused(&file, &["--memory-limit", "1"], "buffers[1].byteLength");
    assert!(message.contains("EXT_meshopt_compression"), "{message}");
    // A stream cut short (meshopt streams carry no checksum: damaged bytes decode to other
    // values, but a stream that ends early is an error).
    let mut doc = meshopt.clone();
    doc["bufferViews"][0]["extensions"]["EXT_meshopt_compression"]["byteLength"] =
        serde_json::json!(1000);
    let file = write_glb(dir.path(), "cut.glb", &doc, &meshopt_bin);
    refused(
        &file,
        &[],
        "bufferViews[0].extensions.EXT_meshopt_compression",
    );
    // A count that the view's byteLength does not hold.
    let mut doc = meshopt.clone();
    doc["bufferViews"][0]["extensions"]["EXT_meshopt_compression"]["count"] =
        serde_json::json!(2000);
    let file = write_glb(dir.path(), "count.glb", &doc, &meshopt_bin);
    refused(&file, &[], "bufferViews[0]");
    let (draco, draco_bin) = read_glb("single_draco.glb");
    let at = "meshes[0].primitives[0].extensions.KHR_draco_mesh_compression";
    // An attribute id the stream does not have; a buffer view that does not exist; a damaged
    // stream; accessors' counts smaller than the stream's.
    let mut doc = draco.clone();
    doc["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]["attributes"]
        ["NORMAL"] = serde_json::json!(7);
    let file = write_glb(dir.path(), "id.glb", &doc, &draco_bin);
    refused(&file, &[], &format!("{at}.attributes.NORMAL"));
    let mut doc = draco.clone();
    doc["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]["bufferView"] =
        serde_json::json!(9);
    let file = write_glb(dir.path(), "view.glb", &doc, &draco_bin);
    refused(&file, &[], &format!("{at}.bufferView"));
    let mut bin = draco_bin.clone();
    bin[40..400].fill(0x55);
    let file = write_glb(dir.path(), "stream.glb", &draco, &bin);
    refused(&file, &[], at);
    let mut doc = draco.clone();
    for a in 1..4 {
        doc["accessors"][a]["count"] = serde_json::json!(100);
    }
    let file = write_glb(dir.path(), "counts.glb", &doc, &draco_bin);
    refused(&file, &[], at);
}
