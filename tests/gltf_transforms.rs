//! glTF node transforms as artists' files have them: a non-uniform scale above a rotation (float32
//! noise, a mirror, Blender's stretched parent), sheared and singular matrices, cameras under
//! scaled parents, transforms past the supported range, shared and deep node trees, far-apart
//! STEP keys and orthographic cameras. Each rendered case is checked against an independent
//! computation: every node's world matrix composed in `f64` from the JSON by glam's 4×4 matrices,
//! the world-space vertices written to an OBJ (17 significant digits) and rendered by a TOML scene
//! through the same camera.

mod common;
use common::*;
use glam::{DMat4, DQuat, DVec3};
use quatrace::scene::Scene;
use serde_json::{json, Value};
use std::fs;
use std::path::{Path, PathBuf};

fn gltf_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/gltf")
}

/// The JSON of a `.gltf` or `.glb` file.
fn document(path: &Path) -> Value {
    let bytes = fs::read(path).unwrap();
    let json = if bytes.starts_with(b"glTF") {
        let length = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        &bytes[20..20 + length]
    } else {
        &bytes[..]
    };
    serde_json::from_slice(json).unwrap()
}

/// The numbers of a JSON array as glTF reads them: each the nearest `f32`.
fn singles(value: &Value) -> Vec<f64> {
    (value.as_array().unwrap().iter())
        .map(|v| f64::from(v.as_f64().unwrap() as f32))
        .collect()
}

/// A node's local matrix from its `matrix` or TRS, by glam.
fn local_matrix(node: &Value) -> DMat4 {
    if let Some(m) = node.get("matrix") {
        return DMat4::from_cols_array(&singles(m).try_into().unwrap());
    }
    let or = |key: &str, default: Vec<f64>| node.get(key).map_or(default, singles);
    let (t, r, s) = (
        or("translation", vec![0.0; 3]),
        or("rotation", vec![0.0, 0.0, 0.0, 1.0]),
        or("scale", vec![1.0; 3]),
    );
    DMat4::from_scale_rotation_translation(
        DVec3::new(s[0], s[1], s[2]),
        DQuat::from_xyzw(r[0], r[1], r[2], r[3]).normalize(),
        DVec3::new(t[0], t[1], t[2]),
    )
}

/// Each node's world matrix in the default scene (`None` for the nodes it does not reach),
/// composed down from the roots.
fn world_matrices(doc: &Value) -> Vec<Option<DMat4>> {
    let nodes = doc["nodes"].as_array().unwrap();
    let mut world = vec![None; nodes.len()];
    let roots = &doc["scenes"][doc["scene"].as_u64().unwrap_or(0) as usize]["nodes"];
    let mut stack: Vec<(usize, DMat4)> = (roots.as_array().unwrap().iter())
        .map(|n| (n.as_u64().unwrap() as usize, DMat4::IDENTITY))
        .collect();
    while let Some((n, parent)) = stack.pop() {
        let matrix = parent * local_matrix(&nodes[n]);
        world[n] = Some(matrix);
        for child in nodes[n]["children"].as_array().into_iter().flatten() {
            stack.push((child.as_u64().unwrap() as usize, matrix));
        }
    }
    world
}

/// The unit cube's 12 triangles as 36 corners (counter-clockwise seen from outside).
fn cube_corners() -> Vec<f32> {
    let mut corners = Vec::new();
    for axis in 0..3 {
        for side in [-0.5f32, 0.5] {
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let (u, v) = if side > 0.0 { (u, v) } else { (v, u) };
            let corner = |a: f32, b: f32| {
                let mut p = [0.0f32; 3];
                (p[axis], p[u], p[v]) = (side, a, b);
                p
            };
            let quad = [
                corner(-0.5, -0.5),
                corner(0.5, -0.5),
                corner(0.5, 0.5),
                corner(-0.5, 0.5),
            ];
            for k in [0, 1, 2, 0, 2, 3] {
                corners.extend(quad[k]);
            }
        }
    }
    corners
}

/// A glTF document holding the cube as mesh 0 and a perspective camera 0 (`yfov` 0.7, 4:3), with
/// `nodes`, the default scene's `roots`, accessors 1, 2, … of `floats` (each its type and
/// values), and the fields of `more`.
fn cube_gltf(nodes: Value, roots: Value, floats: &[(&str, Vec<f32>)], more: Value) -> String {
    let mut accessors = vec![json!({"bufferView": 0, "componentType": 5126, "count": 36,
        "type": "VEC3", "min": [-0.5, -0.5, -0.5], "max": [0.5, 0.5, 0.5]})];
    let mut views = vec![json!({"buffer": 0, "byteLength": 36 * 12})];
    let mut bytes: Vec<u8> = cube_corners()
        .iter()
        .flat_map(|f| f.to_le_bytes())
        .collect();
    for (kind, array) in floats {
        let width = match *kind {
            "SCALAR" => 1,
            "VEC3" => 3,
            _ => 4,
        };
        views.push(json!({"buffer": 0, "byteOffset": bytes.len(), "byteLength": array.len() * 4}));
        let mut accessor = json!({"bufferView": views.len() - 1, "componentType": 5126,
            "count": array.len() / width, "type": kind});
        if width == 1 {
            let lo = array.iter().copied().fold(f32::INFINITY, f32::min);
            let hi = array.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            (accessor["min"], accessor["max"]) = (json!([lo]), json!([hi]));
        }
        accessors.push(accessor);
        bytes.extend(array.iter().flat_map(|f| f.to_le_bytes()));
    }
    let mut doc = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": roots}],
        "nodes": nodes,
        "cameras": [{"type": "perspective",
                     "perspective": {"yfov": 0.7, "aspectRatio": 1.3333333, "znear": 0.01}}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": bytes.len(),
                     "uri": format!("data:application/octet-stream;base64,{}", base64::encode(&bytes))}],
    });
    for (key, value) in more.as_object().into_iter().flatten() {
        doc[key] = value.clone();
    }
    doc.to_string()
}

/// A camera node at `(0.4, 0.3, 5)` looking down −Z.
fn camera_node() -> Value {
    json!({"camera": 0, "name": "Eye", "translation": [0.4, 0.3, 5.0]})
}

const SIZE: [&str; 6] = ["--width", "160", "--height", "120", "--channels", "Z,A"];

/// Renders `file` (in `dir`) and the same meshes as an OBJ of world-space vertices, each the
/// node's world matrix from [`world_matrices`] applied in `f64` to the mesh's positions, through a
/// TOML scene with the same camera; asserts that the depths agree and returns how many pixels
/// both cover. The OBJ's vertices are the exact world vertices rounded once to `f32` (2⁻²⁴
/// relative), and the glTF's rays are taken exactly in `f64` into each instance's space: the
/// `f32` depths may differ by that rounding, a few `f32` ulps (4 allowed; measured: every depth
/// bit for bit the same, in all five files), and coverage only at silhouette pixels.
fn renders_as_its_matrices(dir: &Path, file: &Path) -> usize {
    let doc = document(file);
    let scene = Scene::load(file).unwrap();
    let world = world_matrices(&doc);
    let nodes = doc["nodes"].as_array().unwrap();
    let mut obj = String::new();
    let mut first = 1;
    // The instances are the mesh nodes in the walk's (depth-first) order.
    let mut mesh_nodes = Vec::new();
    let mut stack: Vec<usize> = (doc["scenes"][0]["nodes"].as_array().unwrap().iter().rev())
        .map(|n| n.as_u64().unwrap() as usize)
        .collect();
    while let Some(n) = stack.pop() {
        if nodes[n].get("mesh").is_some() {
            mesh_nodes.push(n);
        }
        let children = nodes[n]["children"].as_array().cloned().unwrap_or_default();
        stack.extend(children.iter().rev().map(|c| c.as_u64().unwrap() as usize));
    }
    assert_eq!(mesh_nodes.len(), scene.instances.len());
    for (instance, &n) in scene.instances.iter().zip(&mesh_nodes) {
        let matrix = world[n].unwrap();
        let mesh = &scene.meshes[instance.mesh];
        for p in &mesh.positions {
            let w = matrix.transform_point3(p.as_dvec3());
            obj += &format!("v {:.16e} {:.16e} {:.16e}\n", w.x, w.y, w.z);
        }
        let mirrored = matrix.determinant() < 0.0;
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|v| v + first);
            let (b, c) = if mirrored { (c, b) } else { (b, c) };
            obj += &format!("f {a} {b} {c}\n");
        }
        first += mesh.positions.len() as u32;
    }
    fs::write(dir.join("world.obj"), obj).unwrap();
    // The image size is the flags' (SIZE), given to both renders.
    let toml = camera_toml(&scene, scene.camera.width, scene.camera.height)
        + "[[mesh]]\nname = \"world\"\npath = \"world.obj\"\n[[instance]]\nmesh = \"world\"\n";
    fs::write(dir.join("world.toml"), toml).unwrap();
    let gltf = file.to_str().unwrap();
    quatrace_ok(
        dir,
        &[&["render", gltf, "-o", "g.exr", "-q"], &SIZE[..]].concat(),
    );
    quatrace_ok(
        dir,
        &[&["render", "world.toml", "-o", "t.exr", "-q"], &SIZE[..]].concat(),
    );
    let (g, t) = (read_exr(&dir.join("g.exr")), read_exr(&dir.join("t.exr")));
    let (mut both, mut one) = (0, 0);
    for (a, b) in g.channel("Z").iter().zip(t.channel("Z")) {
        match (a.is_finite(), b.is_finite()) {
            (true, true) => {
                let tolerance = 4.0 * f32::EPSILON * a.abs();
                assert!((a - b).abs() <= tolerance, "{}: {a} vs {b}", file.display());
                both += 1;
            }
            (false, false) => {}
            _ => one += 1,
        }
    }
    assert!(
        one <= 12,
        "{}: {one} pixels covered by one only",
        file.display()
    );
    both
}

/// Writes `text` as `name` in `dir` and returns its path.
fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    fs::write(&path, text).unwrap();
    path
}

/// A rotation of `angle_deg` about `axis` as glTF's `[x, y, z, w]`.
fn rotation(axis: [f64; 3], angle_deg: f64) -> Value {
    let q = DQuat::from_axis_angle(DVec3::from(axis).normalize(), angle_deg.to_radians());
    json!([q.x, q.y, q.z, q.w])
}

/// The artists' files that were refused as "a shear": float32 noise in a parent's scale above a
/// rotated child, a mirror above a 90° turn, a real 6e-4 shear as a matrix, and Blender 5's
/// non-uniformly scaled parent of a rotated cube (`make_transforms.py`) each render as their
/// matrices do.
#[test]
fn artists_transforms_render_as_their_matrices() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let turned = |name: &str| {
        json!({"mesh": 0, "name": name, "rotation": rotation([1.0, 1.0, 0.2], 35.0),
               "translation": [0.3, -0.2, 0.1]})
    };
    let cases = [
        (
            "noise",
            json!([{"name": "Noisy", "scale": [1.0, 1.0000007, 0.9999997], "children": [1]},
                   turned("Child"), camera_node()]),
        ),
        (
            "mirror",
            json!([{"name": "Mirror", "scale": [-1.0, 1.0, 1.0], "children": [1]},
                   {"mesh": 0, "name": "Quarter", "rotation": rotation([0.0, 0.0, 1.0], 90.0),
                    "translation": [0.5, 0.0, 0.0]}, camera_node()]),
        ),
        (
            "shear",
            json!([{"name": "Turn", "rotation": rotation([0.0, 1.0, 0.0], 30.0), "children": [1]},
                   {"mesh": 0, "name": "Sheared", "matrix": [1.2, 0.0, 0.0, 0.0, 6e-4, 0.9, 0.0, 0.0,
                    0.0, 0.0, 1.1, 0.0, 0.1, 0.2, 0.0, 1.0]}, camera_node()]),
        ),
        (
            "stretched",
            json!([{"name": "Stretch", "scale": [1.0, 2.0, 0.5], "rotation": rotation([0.0, 0.0, 1.0], 20.0),
                    "children": [1]}, turned("Turned"), camera_node()]),
        ),
    ];
    for (name, nodes) in cases {
        let file = write(
            d,
            &format!("{name}.gltf"),
            &cube_gltf(nodes, json!([0, 2]), &[], json!({})),
        );
        let covered = renders_as_its_matrices(d, &file);
        assert!(covered > 1000, "{name}: {covered}");
    }
    let blender = gltf_dir().join("stretched.glb");
    let nodes = document(&blender)["nodes"].clone();
    assert_eq!(
        singles(&nodes[1]["scale"]),
        [1.0, 0.5, 2.0],
        "Blender's parent"
    );
    assert!(renders_as_its_matrices(d, &blender) > 500);
}

/// A node of zero scale hides what it and the nodes below it place, with one warning naming it;
/// its sibling still renders.
#[test]
fn a_singular_node_leaves_out_its_meshes_with_one_warning() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let nodes = json!([
        {"name": "Flat", "scale": [1.0, 0.0, 1.0], "children": [1, 2]},
        {"mesh": 0, "name": "Hidden"},
        {"mesh": 0, "name": "AlsoHidden", "scale": [1.0, 1e9, 1.0]},
        camera_node(),
        {"mesh": 0, "name": "Shown", "translation": [-0.5, 0.0, 0.0]}
    ]);
    write(
        d,
        "flat.gltf",
        &cube_gltf(nodes, json!([0, 3, 4]), &[], json!({})),
    );
    let stderr = quatrace_ok(
        d,
        &[&["render", "flat.gltf", "-o", "f.exr"], &SIZE[..]].concat(),
    );
    assert_eq!(stderr.matches("singular").count(), 1, "{stderr}");
    assert!(stderr.contains("nodes[0] ('Flat')"), "{stderr}");
    let scene = Scene::load(&d.join("flat.gltf")).unwrap();
    assert_eq!(scene.instances.len(), 1);
    let exr = read_exr(&d.join("f.exr"));
    assert!(exr.channel("A").contains(&1.0));
}

/// A camera under a non-uniformly scaled parent looks from where its world matrix puts its
/// origin, along its rotation, with a warning naming it that the stretch is dropped.
#[test]
fn a_camera_under_a_stretched_parent_is_placed_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let nodes = json!([
        {"mesh": 0, "name": "Box"},
        {"name": "Rig", "scale": [1.0, 2.0, 1.0], "children": [2]},
        {"camera": 0, "name": "Eye", "translation": [0.2, 0.1, 4.0],
         "rotation": rotation([0.0, 1.0, 0.0], 3.0)}
    ]);
    let file = write(
        d,
        "rig.gltf",
        &cube_gltf(nodes.clone(), json!([0, 1]), &[], json!({})),
    );
    let stderr = quatrace_ok(
        d,
        &[&["render", "rig.gltf", "-o", "r.exr"], &SIZE[..]].concat(),
    );
    assert!(
        stderr.contains("nodes[2] ('Eye')") && stderr.contains("scale"),
        "{stderr}"
    );
    let scene = Scene::load(&file).unwrap();
    let world = world_matrices(&document(&file))[2].unwrap();
    let expected = world.transform_point3(DVec3::ZERO);
    assert!(
        scene.camera.position.distance(expected) < 1e-15,
        "{}",
        scene.camera.position
    );
    // The polar rotation by Newton's iteration `R ← (R + R⁻ᵀ)/2` (quadratic convergence).
    let mut polar = glam::DMat3::from_mat4(world);
    for _ in 0..20 {
        polar = (polar + polar.inverse().transpose()) * 0.5;
    }
    let expected = DQuat::from_mat3(&polar);
    let ours = scene.camera.orientation.to_dquat();
    assert!(
        (ours.dot(expected).abs() - 1.0).abs() < 1e-14,
        "{ours} vs {expected}"
    );
    assert!(read_exr(&d.join("r.exr")).channel("A").contains(&1.0));
    // float32 noise in the parent's scale is no scale dropped: no warning.
    let mut noisy = nodes;
    noisy[1]["scale"] = json!([1.0, 1.0000007, 0.9999997]);
    write(
        d,
        "noisy.gltf",
        &cube_gltf(noisy, json!([0, 1]), &[], json!({})),
    );
    let stderr = quatrace_ok(
        d,
        &[&["render", "noisy.gltf", "-o", "n.exr"], &SIZE[..]].concat(),
    );
    assert!(!stderr.contains("Eye"), "{stderr}");
}

/// Transforms that compose past the supported coordinates, and image sizes past the limits, are
/// errors naming the node or field (they rendered an empty image or put a camera at infinity).
#[test]
fn transforms_beyond_the_range_are_errors_naming_the_node() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cases = [
        (
            json!([{"name": "Big", "scale": [1e20, 1e20, 1e20], "children": [1]},
                   {"mesh": 0, "name": "Bigger", "scale": [1e20, 1e20, 1e20]}, camera_node()]),
            json!({}),
            "nodes[1] ('Bigger')",
        ),
        (
            json!([{"name": "Root", "children": [1]},
                   {"mesh": 0, "name": "Far", "matrix": [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0,
                    0.0, 0.0, 1.0, 0.0, 1e39, 0.0, 0.0, 1.0]}, camera_node()]),
            json!({}),
            "nodes[1] ('Far').matrix",
        ),
        (
            // 1e38⁹ overflows f64: the composed scale is infinite.
            json!([{"name": "Huge", "scale": [1e38, 1e38, 1e38], "children": [3]}, {"name": "Spare"},
                   camera_node(), {"scale": [1e38, 1e38, 1e38], "children": [4]},
                   {"scale": [1e38, 1e38, 1e38], "children": [5]}, {"scale": [1e38, 1e38, 1e38], "children": [6]},
                   {"scale": [1e38, 1e38, 1e38], "children": [7]}, {"scale": [1e38, 1e38, 1e38], "children": [8]},
                   {"scale": [1e38, 1e38, 1e38], "children": [9]}, {"scale": [1e38, 1e38, 1e38], "children": [10]},
                   {"name": "Infinite", "mesh": 0, "scale": [1e38, 1e38, 1e38]}]),
            json!({}),
            "nodes[10] ('Infinite')",
        ),
        (
            json!([{"name": "Root", "children": [1]},
                   {"mesh": 0, "name": "Distant", "translation": [1e16, 0.0, 0.0]}, camera_node()]),
            json!({}),
            "nodes[1] ('Distant')",
        ),
        (
            json!([{"name": "Root", "scale": [1e16, 1.0, 1.0], "children": [1]},
                   {"name": "Mid", "children": [2]}, {"camera": 0, "name": "Lens", "translation": [1.0, 0.0, 0.0]}]),
            json!({}),
            "nodes[2] ('Lens')",
        ),
        (
            json!([{"mesh": 0, "name": "Box"}, {"name": "Spare"}, camera_node()]),
            json!({"cameras": [{"type": "perspective", "perspective": {"yfov": 0.7, "aspectRatio": 0.01, "znear": 0.01}}]}),
            "cameras[0].perspective.aspectRatio",
        ),
        (
            json!([{"mesh": 0, "name": "Box"}, {"name": "Spare"}, camera_node()]),
            json!({"cameras": [{"type": "perspective", "perspective": {"yfov": 0.7, "aspectRatio": 1e-30, "znear": 0.01}}]}),
            "cameras[0].perspective.aspectRatio",
        ),
    ];
    for (nodes, more, says) in cases {
        write(d, "far.gltf", &cube_gltf(nodes, json!([0, 2]), &[], more));
        let out = quatrace(d, &["render", "far.gltf", "-o", "x.exr", "-q"]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{says}: {stderr}");
        assert!(
            stderr.contains("far.gltf") && stderr.contains(says),
            "{says}: {stderr}"
        );
        assert!(
            !stderr.contains("panicked") && !d.join("x.exr").exists(),
            "{stderr}"
        );
    }
}

/// A node listed twice as a child is an error naming it, found without walking the paths: 40
/// levels of doubling (2⁴⁰ paths to the last node, 1.2 KB of JSON) fail at once.
#[test]
fn a_node_listed_twice_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut nodes: Vec<Value> = (0..40)
        .map(|n| json!({"name": format!("n{n}"), "children": [n + 1, n + 1]}))
        .collect();
    nodes.push(json!({"mesh": 0, "name": "n40"}));
    nodes.push(camera_node());
    write(
        d,
        "dag.gltf",
        &cube_gltf(json!(nodes), json!([0, 41]), &[], json!({})),
    );
    let out = quatrace(d, &["render", "dag.gltf", "-o", "x.exr", "-q"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("nodes[1] ('n1')") && stderr.contains("second time"),
        "{stderr}"
    );
    let cycle =
        json!([{"name": "a", "children": [1]}, {"name": "b", "children": [0]}, camera_node()]);
    write(
        d,
        "cycle.gltf",
        &cube_gltf(cycle, json!([0, 2]), &[], json!({})),
    );
    let out = quatrace(d, &["render", "cycle.gltf", "-o", "x.exr", "-q"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("nodes[0] ('a')") && stderr.contains("cycle"),
        "{stderr}"
    );
}

/// A legal chain 5000 nodes deep (refused as "a cycle" past 1000 before) renders, its mesh where
/// the product of the 5000 matrices puts it.
#[test]
fn a_5000_deep_chain_renders() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let depth = 5000;
    let mut nodes: Vec<Value> = (0..depth)
        .map(|n| {
            json!({"children": [n + 1], "translation": [0.0001, 0.0, 0.0],
                   "rotation": rotation([0.0, 0.0, 1.0], 0.01)})
        })
        .collect();
    nodes.push(json!({"mesh": 0, "name": "Leaf"}));
    nodes.push(camera_node());
    let file = write(
        d,
        "deep.gltf",
        &cube_gltf(json!(nodes), json!([0, depth + 1]), &[], json!({})),
    );
    assert!(renders_as_its_matrices(d, &file) > 1000);
}

/// A STEP channel keyed at ±1e30 s would be 2.4e31 frames: an error naming the channel, not a
/// panic.
#[test]
fn step_keys_far_apart_are_an_error_naming_the_channel() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let nodes = json!([{"mesh": 0, "name": "Box"}, {"name": "Spare"}, camera_node()]);
    let animation = json!({"animations": [{"channels": [{"sampler": 0,
        "target": {"node": 0, "path": "rotation"}}],
        "samplers": [{"input": 1, "output": 2, "interpolation": "STEP"}]}]});
    let floats = [
        ("SCALAR", vec![-1e30f32, 1e30]),
        ("VEC4", vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0]),
    ];
    write(
        d,
        "step.gltf",
        &cube_gltf(nodes, json!([0, 2]), &floats, animation),
    );
    let out = quatrace(d, &["render", "step.gltf", "-o", "x.exr", "-q"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("animations[0].channels[0]") && !stderr.contains("panicked"),
        "{stderr}"
    );
}

/// By default an orthographic camera is passed over with a warning for the first perspective one
/// (or the framing camera); chosen by name it stays an error; a TOML `[[mesh]] path` needs no
/// camera, so a file whose only camera is orthographic is a mesh like any other.
#[test]
fn orthographic_cameras_are_passed_over_unless_chosen() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cameras = json!({"cameras": [
        {"type": "orthographic", "name": "Flat", "orthographic": {"xmag": 1.0, "ymag": 1.0, "znear": 0.1, "zfar": 10.0}},
        {"type": "perspective", "name": "Deep", "perspective": {"yfov": 0.7, "znear": 0.01}}]});
    let nodes = json!([{"mesh": 0, "name": "Box"}, {"camera": 0, "translation": [0.0, 0.0, 9.0]},
                       {"camera": 1, "name": "Eye", "translation": [0.4, 0.3, 5.0]}]);
    write(
        d,
        "two.gltf",
        &cube_gltf(nodes, json!([0, 1, 2]), &[], cameras.clone()),
    );
    let stderr = quatrace_ok(
        d,
        &[&["render", "two.gltf", "-o", "two.exr"], &SIZE[..]].concat(),
    );
    assert!(
        stderr.contains("cameras[0]") && stderr.contains("orthographic"),
        "{stderr}"
    );
    let camera = header_camera(&read_exr(&d.join("two.exr")));
    assert_eq!(
        floats(&camera, "position"),
        [f64::from(0.4f32), f64::from(0.3f32), 5.0]
    );
    let out = quatrace(
        d,
        &["render", "two.gltf", "--camera", "Flat", "-o", "x.exr"],
    );
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("orthographic"));
    let only_flat = json!([{"mesh": 0, "name": "Box"}, {"camera": 0}, {"name": "Spare"}]);
    write(
        d,
        "flat.gltf",
        &cube_gltf(only_flat, json!([0, 1]), &[], cameras),
    );
    let stderr = quatrace_ok(
        d,
        &[&["render", "flat.gltf", "-o", "f.exr"], &SIZE[..]].concat(),
    );
    assert!(stderr.contains("framing camera"), "{stderr}");
    write(
        d,
        "mesh.toml",
        "[camera]\nposition = [0.0, 0.0, 5.0]\n[[mesh]]\nname = \"box\"\npath = \"flat.gltf\"\n\
         [[instance]]\nmesh = \"box\"\n",
    );
    let stderr = quatrace_ok(
        d,
        &[&["render", "mesh.toml", "-o", "m.exr"], &SIZE[..]].concat(),
    );
    assert!(!stderr.contains("orthographic"), "{stderr}");
    assert!(read_exr(&d.join("m.exr")).channel("A").contains(&1.0));
}

/// A rotating child of a (1, 2, 1)-scaled parent: its world transform's inner rotation and scale
/// change with time; at each key's frame the instance is the matrices' product exactly (to
/// rounding), and between keys it is a rotation-scale-rotation of the interpolated parts.
#[test]
fn a_rotating_child_of_a_stretched_parent_follows_its_keys() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let nodes = json!([{"name": "Stretch", "scale": [1.0, 2.0, 1.0], "children": [1]},
                       {"mesh": 0, "name": "Spin", "translation": [0.2, 0.0, 0.0]}, camera_node()]);
    let keys: Vec<[f64; 4]> = [0.0, 40.0, 100.0]
        .iter()
        .map(|&a| {
            let q =
                DQuat::from_axis_angle(DVec3::new(0.3, 0.2, 1.0).normalize(), f64::to_radians(a));
            [q.x, q.y, q.z, q.w]
        })
        .collect();
    let floats = [
        ("SCALAR", vec![0.0f32, 1.0, 2.0]),
        (
            "VEC4",
            keys.iter()
                .flatten()
                .map(|&x| x as f32)
                .collect::<Vec<f32>>(),
        ),
    ];
    let animation = json!({"animations": [{"channels": [{"sampler": 0,
        "target": {"node": 1, "path": "rotation"}}],
        "samplers": [{"input": 1, "output": 2}]}]});
    let file = write(
        d,
        "spin.gltf",
        &cube_gltf(nodes.clone(), json!([0, 2]), &floats, animation),
    );
    let mut scene = Scene::load(&file).unwrap();
    let p = DVec3::new(0.5, -0.5, 0.5);
    let (mut poses, mut transforms) = (Vec::new(), Vec::new());
    for (k, key) in keys.iter().enumerate() {
        scene.set_frame(24.0 * k as f64);
        let mut node = nodes[1].clone();
        node["rotation"] = json!(key.map(|x| f64::from(x as f32)));
        let expected = (local_matrix(&nodes[0]) * local_matrix(&node)).transform_point3(p);
        let ours = scene.instances[0].transform.world_from_local_point(p);
        assert!(
            ours.distance(expected) < 1e-14,
            "key {k}: {ours} vs {expected}"
        );
        assert!(scene.instances[0].transform.inner.is_some());
        poses.push(scene.pose());
        transforms.push(scene.instances[0].transform);
    }
    // Halfway between keys 0 and 1: the outer and inner rotations slerped, the scale lerped.
    scene.set_frame(12.0);
    let (a, b, between) = (transforms[0], transforms[1], scene.instances[0].transform);
    assert!(!poses.contains(&scene.pose()));
    assert_eq!(between.rotation, a.rotation.slerp(b.rotation, 0.5));
    assert_eq!(
        between.inner,
        Some(a.inner.unwrap().slerp(b.inner.unwrap(), 0.5))
    );
    assert_eq!(between.scale, a.scale.lerp(b.scale, 0.5));
    quatrace_ok(
        d,
        &[
            "render",
            "spin.gltf",
            "--frames",
            "0..2",
            "-o",
            "s.exr",
            "-q",
            "--width",
            "32",
            "--height",
            "24",
        ],
    );
}

/// A `scale` channel moves the instance's scale: at each key's frame the node's matrix with that
/// key's scale; one with a zero key (which no instance can be) is left out with a warning.
#[test]
fn scale_channels_are_read() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let nodes = json!([{"name": "Turn", "rotation": rotation([0.0, 1.0, 0.0], 30.0), "children": [1]},
                       {"mesh": 0, "name": "Grow", "rotation": rotation([1.0, 0.0, 0.0], 20.0)},
                       camera_node()]);
    let scales = [[1.0f32, 1.0, 1.0], [2.0, 0.5, 1.0]];
    let animation = |scales: &[[f32; 3]]| {
        let floats = [
            ("SCALAR", vec![0.0f32, 1.0]),
            ("VEC3", scales.iter().flatten().copied().collect()),
        ];
        let more = json!({"animations": [{"channels": [{"sampler": 0,
            "target": {"node": 1, "path": "scale"}}],
            "samplers": [{"input": 1, "output": 2}]}]});
        cube_gltf(nodes.clone(), json!([0, 2]), &floats, more)
    };
    let file = write(d, "grow.gltf", &animation(&scales));
    let mut scene = Scene::load(&file).unwrap();
    let p = DVec3::new(0.5, -0.5, 0.5);
    for (k, scale) in scales.iter().enumerate() {
        scene.set_frame(24.0 * k as f64);
        let mut node = nodes[1].clone();
        node["scale"] = json!(scale);
        let expected = (local_matrix(&nodes[0]) * local_matrix(&node)).transform_point3(p);
        let ours = scene.instances[0].transform.world_from_local_point(p);
        assert!(
            ours.distance(expected) < 1e-14,
            "key {k}: {ours} vs {expected}"
        );
    }
    write(
        d,
        "flat.gltf",
        &animation(&[[1.0, 1.0, 1.0], [0.0, 1.0, 1.0]]),
    );
    let stderr = quatrace_ok(
        d,
        &[
            "render",
            "flat.gltf",
            "-o",
            "f.exr",
            "--width",
            "32",
            "--height",
            "24",
        ],
    );
    assert!(
        stderr.contains("animations[0].channels[0]") && stderr.contains("zero"),
        "{stderr}"
    );
}
