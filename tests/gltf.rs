//! glTF 2.0 scenes: files written by Blender's own exporter (`tests/gltf/make_gltf.py`), hand-made
//! hostile files, and the same scene as glTF and as OBJ + TOML.

mod common;
use common::*;
use glam::{DMat4, DQuat, DVec3, Vec2, Vec3};
use quatrace::scene::material::Wrap;
use quatrace::scene::Scene;
use std::fs;
use std::path::{Path, PathBuf};

fn gltf_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/gltf")
}

fn json(name: &str) -> serde_json::Value {
    serde_json::from_slice(&fs::read(gltf_dir().join(name)).unwrap()).unwrap()
}

fn numbers(value: &serde_json::Value) -> Vec<f64> {
    value
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect()
}

/// A node's local matrix from its TRS, by glam's matrices (an independent check of the
/// quaternion composition).
fn local_matrix(node: &serde_json::Value) -> DMat4 {
    let or = |key: &str, default: Vec<f64>| node.get(key).map_or(default, numbers);
    let t = or("translation", vec![0.0; 3]);
    let r = or("rotation", vec![0.0, 0.0, 0.0, 1.0]);
    let s = or("scale", vec![1.0; 3]);
    DMat4::from_scale_rotation_translation(
        DVec3::new(s[0], s[1], s[2]),
        DQuat::from_xyzw(r[0], r[1], r[2], r[3]).normalize(),
        DVec3::new(t[0], t[1], t[2]),
    )
}

#[test]
fn the_node_hierarchy_places_each_mesh_as_its_matrices_do() {
    let doc = json("hierarchy.gltf");
    let nodes = doc["nodes"].as_array().unwrap();
    let scene = Scene::load(&gltf_dir().join("hierarchy.gltf")).unwrap();
    assert_eq!(scene.instances.len(), 2);
    // Pivot (node 2) parents Cube (0) and Torus (1); the torus is animated, so the scene is posed
    // at frame 0 (its first key: `animated_nodes_follow_their_keys_in_frames_of_fps`).
    let pivot = local_matrix(&nodes[2]);
    for (instance, node) in scene.instances.iter().zip([0]) {
        let world = pivot * local_matrix(&nodes[node]);
        let mesh = &scene.meshes[instance.mesh];
        for p in mesh.positions.iter().step_by(7) {
            let p = p.as_dvec3();
            let ours = instance.transform.world_from_local_point(p);
            let theirs = world.transform_point3(p);
            assert!(
                ours.distance(theirs) < 1e-12 * (1.0 + theirs.length()),
                "{ours} vs {theirs}"
            );
        }
    }
    // Blender's camera: the node's pose and yfov, the file's aspect deciding the default size.
    let camera = &scene.camera;
    let pose = &nodes[3];
    assert_eq!(
        camera.position.to_array().to_vec(),
        numbers(&pose["translation"])
    );
    assert_eq!(camera.orientation.to_xyzw().to_vec(), {
        let r = numbers(&pose["rotation"]);
        let n = r.iter().map(|x| x * x).sum::<f64>().sqrt();
        r.iter().map(|x| x / n).collect::<Vec<_>>()
    });
    assert_eq!(
        camera.fov_y,
        doc["cameras"][0]["perspective"]["yfov"].as_f64().unwrap()
    );
    assert_eq!((camera.width, camera.height), (640, 480));
    // The cube's material colour.
    let cube = &scene.meshes[scene.instances[0].mesh];
    assert!((cube.triangle_colors[0].x - 0.8).abs() < 1e-6 && cube.triangle_colors[0].y < 0.2);
}

#[test]
fn gltf_and_glb_render_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    for command in ["render", "raster"] {
        let mut files = Vec::new();
        for name in ["hierarchy.gltf", "hierarchy.glb"] {
            let scene = gltf_dir().join(name);
            quatrace_ok(
                dir.path(),
                &[command, scene.to_str().unwrap(), "-o", "x.exr", "-q"],
            );
            files.push(fs::read(dir.path().join("x.exr")).unwrap());
        }
        assert!(files[0] == files[1], "{command}: .gltf and .glb differ");
    }
    let scene = gltf_dir().join("hierarchy.glb");
    quatrace_ok(dir.path(), &["depth-check", scene.to_str().unwrap()]);
}

/// `single.gltf` (Blender: one bumpy sphere and a camera) against `single.obj` (the same mesh,
/// exported by Blender as OBJ) placed by a TOML scene whose camera is the glTF camera's numbers.
#[test]
fn the_same_scene_as_obj_and_toml_renders_the_same_depths() {
    let doc = json("single.gltf");
    let camera = &doc["nodes"][1];
    // glTF's numbers are 32-bit floats: the JSON's decimals as the nearest f32.
    let single = |v: Vec<f64>| {
        v.into_iter()
            .map(|x| f64::from(x as f32))
            .collect::<Vec<_>>()
    };
    let (t, r) = (
        single(numbers(&camera["translation"])),
        single(numbers(&camera["rotation"])),
    );
    let yfov = f64::from(doc["cameras"][0]["perspective"]["yfov"].as_f64().unwrap() as f32);
    let dir = tempfile::tempdir().unwrap();
    let toml = format!(
        "[camera]\nposition = [{:?}, {:?}, {:?}]\nrotation = [{:?}, {:?}, {:?}, {:?}]\n\
         fov_y_deg = {:?}\n[image]\nwidth = 320\nheight = 240\n\
         [[mesh]]\nname = \"ball\"\npath = \"{}\"\n[[instance]]\nmesh = \"ball\"\n",
        t[0],
        t[1],
        t[2],
        r[0],
        r[1],
        r[2],
        r[3],
        yfov.to_degrees(),
        gltf_dir().join("single.obj").display()
    );
    fs::write(dir.path().join("single.toml"), toml).unwrap();
    let d = dir.path();
    let gltf = gltf_dir().join("single.gltf");
    let size = [
        "--width",
        "320",
        "--height",
        "240",
        "-q",
        "--channels",
        "Z,A",
    ];
    quatrace_ok(
        d,
        &[
            &["render", gltf.to_str().unwrap(), "-o", "g.exr"],
            &size[..],
        ]
        .concat(),
    );
    quatrace_ok(
        d,
        &[&["render", "single.toml", "-o", "t.exr"], &size[..]].concat(),
    );
    let (g, t) = (read_exr(&d.join("g.exr")), read_exr(&d.join("t.exr")));
    // The cameras are the same numbers (the TOML's degrees round-trip to the same radians).
    let (cg, ct) = (header_camera(&g), header_camera(&t));
    for key in ["position", "rotation", "fov_y_deg", "width", "height"] {
        assert_eq!(cg[key], ct[key], "camera {key}");
    }
    // The OBJ has 6 decimals where the glTF has f32 bits: depths agree to that.
    let (zg, zt) = (g.channel("Z"), t.channel("Z"));
    let mut compared = 0;
    let mut differing_coverage = 0;
    for (a, b) in zg.iter().zip(zt) {
        match (a.is_finite(), b.is_finite()) {
            (true, true) => {
                assert!((a - b).abs() <= 1e-4 * a.abs(), "{a} vs {b}");
                compared += 1;
            }
            (false, false) => {}
            _ => differing_coverage += 1,
        }
    }
    assert!(compared > 10_000, "{compared}");
    assert!(
        differing_coverage <= 20,
        "{differing_coverage} pixels covered by one only"
    );
}

/// A glTF document with one triangle in an embedded buffer, with `patch` applied to its JSON.
fn triangle_gltf(patch: impl FnOnce(&mut serde_json::Value)) -> String {
    let floats: Vec<u8> = [0.0f32, 0.0, -2.0, 1.0, 0.0, -2.0, 0.0, 1.0, -2.0]
        .iter()
        .flat_map(|f| f.to_le_bytes())
        .collect();
    let data = format!(
        "data:application/octet-stream;base64,{}",
        base64_encode(&floats)
    );
    let mut doc = serde_json::json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1]}],
        "nodes": [{"mesh": 0, "name": "Tri"}, {"camera": 0, "name": "Eye", "translation": [0.3, 0.3, 1.0]}],
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.01}}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                       "min": [0.0, 0.0, -2.0], "max": [1.0, 1.0, -2.0]}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "buffers": [{"byteLength": 36, "uri": data}]
    });
    patch(&mut doc);
    doc.to_string()
}

/// Gives the triangle a material whose base colour texture is texture 0, and, unless `image` is
/// empty, `image` as image 0 (and texture 0 showing it, unless the document has textures).
fn textured(doc: &mut serde_json::Value, image: serde_json::Value) {
    doc["materials"] =
        serde_json::json!([{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]);
    doc["meshes"][0]["primitives"][0]["material"] = 0.into();
    if image.as_object().is_some_and(|o| !o.is_empty()) {
        doc["images"] = serde_json::json!([image]);
        if doc.get("textures").is_none() {
            doc["textures"] = serde_json::json!([{"source": 0}]);
        }
    }
}

fn base64_encode(bytes: &[u8]) -> String {
    const ALPHABET: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    bytes
        .chunks(3)
        .flat_map(|c| {
            let n = (u32::from(c[0]) << 16)
                | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
                | u32::from(*c.get(2).unwrap_or(&0));
            (0..4).map(move |k| {
                if k > c.len() {
                    b'='
                } else {
                    ALPHABET[(n >> (18 - 6 * k) & 63) as usize]
                }
            })
        })
        .map(char::from)
        .collect()
}

#[test]
fn a_hand_made_triangle_renders() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("t.gltf"), triangle_gltf(|_| {})).unwrap();
    quatrace_ok(
        dir.path(),
        &[
            "render", "t.gltf", "-o", "t.exr", "-q", "--width", "64", "--height", "48",
        ],
    );
    let exr = read_exr(&dir.path().join("t.exr"));
    assert!(exr.channel("A").contains(&1.0));
}

#[test]
fn bad_gltf_files_are_clear_errors_naming_the_gltf_path() {
    type Patch = Box<dyn FnOnce(&mut serde_json::Value)>;
    let cases: Vec<(&str, Patch, &str)> = vec![
        (
            "accessor index",
            Box::new(|d| d["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = 7.into()),
            "meshes[0].primitives[0].attributes.Positions",
        ),
        (
            "view past buffer",
            Box::new(|d| d["bufferViews"][0]["byteLength"] = 72.into()),
            "bufferViews[0]",
        ),
        (
            "accessor past view",
            Box::new(|d| d["accessors"][0]["count"] = 4.into()),
            "accessors[0]",
        ),
        (
            "missing buffer",
            Box::new(|d| d["buffers"][0]["uri"] = "gone.bin".into()),
            "buffers[0].uri",
        ),
        (
            "index range",
            Box::new(|d| {
                d["meshes"][0]["primitives"][0]["indices"] = 1.into();
                d["accessors"].as_array_mut().unwrap().push(serde_json::json!({"bufferView": 0, "componentType": 5125, "count": 3, "type": "SCALAR"}));
            }),
            "meshes[0].primitives[0].indices",
        ),
        (
            "required extension",
            Box::new(|d| d["extensionsRequired"] = serde_json::json!(["EXT_texture_webp"])),
            "extensionsRequired[0]",
        ),
        (
            "projective matrix",
            Box::new(|d| {
                d["nodes"][0]["matrix"] = serde_json::json!([
                    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.5, 0.0, 0.0, 0.0, 1.0
                ])
            }),
            "nodes[0] ('Tri').matrix: has a projective part",
        ),
        (
            "node index",
            Box::new(|d| d["scenes"][0]["nodes"] = serde_json::json!([0, 5])),
            "scenes[0].nodes",
        ),
        (
            "texture index",
            Box::new(|d| textured(d, serde_json::json!({}))),
            "materials[0].pbrMetallicRoughness.baseColorTexture.index",
        ),
        (
            "image index",
            Box::new(|d| {
                d["textures"] = serde_json::json!([{"source": 3}]);
                textured(d, serde_json::json!({}));
            }),
            "textures[0].source",
        ),
        (
            "missing image",
            Box::new(|d| textured(d, serde_json::json!({"uri": "gone.png"}))),
            "images[0].uri",
        ),
        (
            "undecodable image",
            Box::new(|d| {
                textured(
                    d,
                    serde_json::json!({"uri": "data:image/png;base64,iVBORw0KGgoAAAA"}),
                )
            }),
            "images[0]: cannot decode the image",
        ),
        (
            "image without data",
            Box::new(|d| textured(d, serde_json::json!({"mimeType": "image/png"}))),
            "images[0]: has neither a uri nor a bufferView",
        ),
        (
            "wrap mode",
            Box::new(|d| {
                d["samplers"] = serde_json::json!([{"wrapS": 1234}]);
                d["textures"] = serde_json::json!([{"source": 0, "sampler": 0}]);
                textured(
                    d,
                    serde_json::json!({"uri": "data:image/png;base64,iVBORw0KGgo="}),
                );
            }),
            "samplers[0].wrapS",
        ),
    ];
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (name, patch, says) in cases {
        fs::write(d.join("bad.gltf"), triangle_gltf(patch)).unwrap();
        let out = quatrace(d, &["render", "bad.gltf", "-o", "x.exr", "-q"]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{name}: {stderr}");
        assert!(
            stderr.contains("bad.gltf") && stderr.contains(says),
            "{name}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
        assert!(!d.join("x.exr").exists(), "{name}");
    }
    fs::write(
        d.join("bad.gltf"),
        "{\"asset\": {\"version\": \"2.0\"},\n \"nodes\": [",
    )
    .unwrap();
    let out = quatrace(d, &["render", "bad.gltf", "-o", "x.exr"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("line 2, column"));
    fs::write(d.join("t.gltf"), triangle_gltf(|_| {})).unwrap();
    let out = quatrace(d, &["render", "t.gltf", "--camera", "Nope", "-o", "x.exr"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("camera Nope") && stderr.contains("0 (unnamed)"),
        "{stderr}"
    );
}

#[test]
fn the_camera_is_chosen_by_name_or_index() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    fs::write(d.join("t.gltf"), triangle_gltf(|doc| {
        doc["cameras"].as_array_mut().unwrap().push(serde_json::json!({"name": "Wide", "type": "perspective", "perspective": {"yfov": 1.2, "znear": 0.01}}));
        doc["nodes"].as_array_mut().unwrap().push(serde_json::json!({"camera": 1, "name": "Far", "translation": [0.0, 0.0, 5.0]}));
        doc["scenes"][0]["nodes"] = serde_json::json!([0, 1, 2]);
    })).unwrap();
    let fov = |camera: Option<&str>| {
        let mut args = vec![
            "render", "t.gltf", "-o", "c.exr", "-q", "--width", "32", "--height", "24",
        ];
        if let Some(c) = camera {
            args.extend(["--camera", c]);
        }
        quatrace_ok(d, &args);
        header_camera(&read_exr(&d.join("c.exr")))["fov_y_deg"]
            .as_float()
            .unwrap()
    };
    assert!((fov(None) - 0.8f64.to_degrees()).abs() < 1e-4);
    for pick in ["Wide", "Far", "1"] {
        assert!(
            (fov(Some(pick)) - 1.2f64.to_degrees()).abs() < 1e-4,
            "{pick}"
        );
    }
}

/// The `f32`s of accessor `index` (tightly packed) in the `.gltf`'s one buffer file.
fn accessor_floats(doc: &serde_json::Value, index: usize) -> Vec<f64> {
    let accessor = &doc["accessors"][index];
    let view = &doc["bufferViews"][accessor["bufferView"].as_u64().unwrap() as usize];
    let bin = fs::read(gltf_dir().join(doc["buffers"][0]["uri"].as_str().unwrap())).unwrap();
    let start = view["byteOffset"].as_u64().unwrap_or(0) as usize
        + accessor["byteOffset"].as_u64().unwrap_or(0) as usize;
    let components = match accessor["type"].as_str().unwrap() {
        "SCALAR" => 1,
        "VEC3" => 3,
        "VEC4" => 4,
        other => panic!("{other}"),
    };
    let n = accessor["count"].as_u64().unwrap() as usize * components;
    (0..n)
        .map(|k| {
            let b = &bin[start + 4 * k..start + 4 * k + 4];
            f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        })
        .collect()
}

/// Blender's animated torus: at each key's frame (seconds × --fps), its world placement is the
/// pivot's matrix times the key's TRS, and between keys it moves on.
#[test]
fn animated_nodes_follow_their_keys_in_frames_of_fps() {
    let doc = json("hierarchy.gltf");
    let animation = &doc["animations"][0];
    let sampler = |c: usize| {
        &animation["samplers"][animation["channels"][c]["sampler"].as_u64().unwrap() as usize]
    };
    let times = accessor_floats(&doc, sampler(0)["input"].as_u64().unwrap() as usize);
    let translations = accessor_floats(&doc, sampler(0)["output"].as_u64().unwrap() as usize);
    let rotations = accessor_floats(&doc, sampler(1)["output"].as_u64().unwrap() as usize);
    let nodes = doc["nodes"].as_array().unwrap();
    let pivot = local_matrix(&nodes[2]);
    for fps in [24.0, 30.0] {
        let options = quatrace::scene::gltf::GltfOptions {
            fps: Some(fps),
            ..Default::default()
        };
        let path = gltf_dir().join("hierarchy.glb");
        let mut scene =
            Scene::load_with(&path, quatrace::scene::LoadBudget::unlimited(), &options).unwrap();
        let torus_mesh = scene.instances[1].mesh;
        let p = scene.meshes[torus_mesh].positions[5].as_dvec3();
        for (k, time) in times.iter().enumerate() {
            scene.set_frame(time * fps);
            let t = &translations[3 * k..3 * k + 3];
            let r = &rotations[4 * k..4 * k + 4];
            let local = DMat4::from_rotation_translation(
                DQuat::from_xyzw(r[0], r[1], r[2], r[3]).normalize(),
                DVec3::new(t[0], t[1], t[2]),
            );
            let expected = (pivot * local).transform_point3(p);
            let ours = scene.instances[1].transform.world_from_local_point(p);
            assert!(
                ours.distance(expected) < 1e-9,
                "fps {fps}, key {k}: {ours} vs {expected}"
            );
        }
        // The cube does not move.
        let cube = scene.instances[0].transform;
        scene.set_frame(0.5 * fps);
        assert_eq!(scene.instances[0].transform, cube);
    }
}

/// `KHR_lights_punctual` lights light the scene (a sun along the node's −Z, a point at its
/// origin); a spot light is warned about; a metallic, smooth material is a mirror.
#[test]
fn punctual_lights_and_mirrors_are_read() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let lit = |lights: serde_json::Value, light_nodes: serde_json::Value| {
        triangle_gltf(move |doc| {
            doc["extensionsUsed"] = serde_json::json!(["KHR_lights_punctual"]);
            doc["extensions"] = serde_json::json!({"KHR_lights_punctual": {"lights": lights}});
            let nodes = doc["nodes"].as_array_mut().unwrap();
            let mut scene_nodes = vec![0, 1];
            for node in light_nodes.as_array().unwrap() {
                nodes.push(node.clone());
                scene_nodes.push(nodes.len() - 1);
            }
            doc["scenes"][0]["nodes"] = serde_json::json!(scene_nodes);
        })
    };
    let sun = serde_json::json!([{"type": "directional", "color": [1.0, 1.0, 1.0], "intensity": 3.0},
                                 {"type": "spot", "intensity": 1.0, "spot": {}}]);
    let nodes = serde_json::json!([{"extensions": {"KHR_lights_punctual": {"light": 0}}},
                                   {"extensions": {"KHR_lights_punctual": {"light": 1}}}]);
    fs::write(d.join("sun.gltf"), lit(sun, nodes)).unwrap();
    let scene = Scene::load(&d.join("sun.gltf")).unwrap();
    assert_eq!(scene.lighting.lights.len(), 1);
    assert!(format!("{:?}", scene.lighting.lights[0]).contains("Directional"));
    assert!(
        scene.warnings.iter().any(|w| w.contains("spot lights")),
        "{:?}",
        scene.warnings
    );
    let said = quatrace_ok(
        d,
        &[
            "render", "sun.gltf", "-o", "s.exr", "--width", "32", "--height", "24",
        ],
    );
    assert!(said.contains("spot lights"), "{said}");
    // A metallic, smooth material is a mirror.
    fs::write(d.join("m.gltf"), triangle_gltf(|doc| {
        doc["materials"] = serde_json::json!([{"pbrMetallicRoughness": {"baseColorFactor": [0.9, 0.9, 0.9, 1.0], "metallicFactor": 1.0, "roughnessFactor": 0.05}}]);
        doc["meshes"][0]["primitives"][0]["material"] = 0.into();
    })).unwrap();
    let scene = Scene::load(&d.join("m.gltf")).unwrap();
    let surface = &scene.meshes[0].surface;
    let material = surface.material(0).unwrap();
    assert!((material.mirror_reflectance() - 0.9).abs() < 1e-6);
}

/// A TOML `[[mesh]]` naming a glTF file gets every mesh its scene places, baked by its nodes:
/// placed at the identity and seen through the file's camera, the same depths as the file itself.
#[test]
fn a_toml_mesh_may_be_a_gltf_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let glb = gltf_dir().join("hierarchy.glb");
    let direct = Scene::load(&glb).unwrap();
    let toml = camera_toml(&direct, 160, 120)
        + &format!(
            "[[mesh]]\nname = \"shot\"\npath = \"{}\"\n[[instance]]\nmesh = \"shot\"\n",
            glb.display()
        );
    fs::write(d.join("baked.toml"), toml).unwrap();
    let baked = Scene::load(&d.join("baked.toml")).unwrap();
    assert_eq!(baked.meshes.len(), 1);
    let triangles: usize = direct
        .instances
        .iter()
        .map(|i| direct.meshes[i.mesh].triangles.len())
        .sum();
    assert_eq!(baked.meshes[0].triangles.len(), triangles);
    let size = ["--width", "160", "--height", "120", "-q", "--channels", "Z"];
    quatrace_ok(
        d,
        &[&["render", glb.to_str().unwrap(), "-o", "g.exr"], &size[..]].concat(),
    );
    quatrace_ok(
        d,
        &[&["render", "baked.toml", "-o", "t.exr"], &size[..]].concat(),
    );
    let (g, t) = (read_exr(&d.join("g.exr")), read_exr(&d.join("t.exr")));
    let mut both = 0;
    for (a, b) in g.channel("Z").iter().zip(t.channel("Z")) {
        assert_eq!(a.is_finite(), b.is_finite());
        if a.is_finite() {
            assert!((a - b).abs() <= 1e-5 * a, "{a} vs {b}");
            both += 1;
        }
    }
    assert!(both > 1000, "{both}");
}

/// The largest difference of `R G B` over the pixels both images cover, and how many those are.
fn largest_colour_difference(a: &Exr, b: &Exr) -> (f32, usize) {
    let (mut largest, mut both) = (0.0f32, 0);
    for (k, (&alpha_a, &alpha_b)) in a.channel("A").iter().zip(b.channel("A")).enumerate() {
        assert_eq!(alpha_a, alpha_b, "coverage differs at pixel {k}");
        if alpha_a == 1.0 {
            both += 1;
            for c in ["R", "G", "B"] {
                largest = largest.max((a.channel(c)[k] - b.channel(c)[k]).abs());
            }
        }
    }
    (largest, both)
}

/// Blender's textured plane (`textured.gltf`, its PNG beside it) against Blender's OBJ + MTL of
/// the same plane (`map_Kd` the same PNG) placed by a TOML scene through the same camera: the
/// same colours from the tracer and from the rasterizer; the JPEG copy within JPEG's loss (0.02
/// in linear light; 0.009 measured); the image as a data URI the very same bytes.
#[test]
fn a_textured_gltf_shows_the_colours_of_the_same_plane_as_obj_and_mtl() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let gltf = gltf_dir().join("textured.gltf");
    let scene = Scene::load(&gltf).unwrap();
    let material = &scene.meshes[0].surface.materials[0];
    let texture = material.diffuse_texture.as_deref().unwrap();
    // make_gltf.py's blocks of 16 × 16 texels, top row first: red, green, blue, yellow; then cyan.
    let block = |row: usize, column: usize| texture.texels()[row * 16 * 64 + column * 16];
    let top = [Vec3::X, Vec3::Y, Vec3::Z, Vec3::new(1.0, 1.0, 0.0)];
    assert_eq!([0, 1, 2, 3].map(|column| block(0, column)), top);
    assert_eq!(block(1, 0), Vec3::new(0.0, 1.0, 1.0));
    let toml = format!(
        "{}[[mesh]]\nname = \"board\"\npath = \"{}\"\n[[instance]]\nmesh = \"board\"\n",
        camera_toml(&scene, 96, 96),
        gltf_dir().join("textured.obj").display()
    );
    fs::write(d.join("textured.toml"), toml).unwrap();
    let mut uri_doc = json("textured.gltf");
    let png = fs::read(gltf_dir().join("texture.png")).unwrap();
    uri_doc["images"][0]["uri"] = format!("data:image/png;base64,{}", base64_encode(&png)).into();
    fs::copy(gltf_dir().join("textured.bin"), d.join("textured.bin")).unwrap();
    fs::write(d.join("embedded.gltf"), uri_doc.to_string()).unwrap();
    let size = [
        "--width",
        "96",
        "--height",
        "96",
        "-q",
        "--channels",
        "R,G,B,A",
    ];
    let render = |command: &str, scene: &Path, out: &str| {
        let scene = scene.to_str().unwrap();
        quatrace_ok(d, &[&[command, scene, "-o", out], &size[..]].concat());
        read_exr(&d.join(out))
    };
    let traced = render("render", &gltf, "g.exr");
    let rasterized = render("raster", &gltf, "r.exr");
    let obj = render("render", &d.join("textured.toml"), "t.exr");
    let jpeg = render("render", &gltf_dir().join("textured_jpeg.glb"), "j.exr");
    render("render", &d.join("embedded.gltf"), "e.exr");
    // The texture shows: a dozen different colours at least.
    let mut colours: Vec<[u32; 3]> = (0..traced.channel("R").len())
        .map(|k| ["R", "G", "B"].map(|c| (traced.channel(c)[k] * 100.0) as u32))
        .collect();
    colours.sort();
    colours.dedup();
    assert!(colours.len() > 12, "{} colours", colours.len());
    let (obj_difference, both) = largest_colour_difference(&traced, &obj);
    assert!(both > 2000, "{both}");
    assert!(obj_difference <= 1e-5, "glTF against OBJ: {obj_difference}");
    let (raster_difference, _) = largest_colour_difference(&traced, &rasterized);
    assert!(
        raster_difference <= 1e-5,
        "tracer against rasterizer: {raster_difference}"
    );
    // JPEG keeps the blocks' colours away from their edges (where its chroma is blended).
    largest_colour_difference(&traced, &jpeg);
    let jpeg_scene = Scene::load(&gltf_dir().join("textured_jpeg.glb")).unwrap();
    let jpeg_material = &jpeg_scene.meshes[0].surface.materials[0];
    let jpeg_texture = jpeg_material.diffuse_texture.as_deref().unwrap();
    let pairs = texture
        .texels()
        .iter()
        .zip(jpeg_texture.texels())
        .enumerate();
    let inner = |k: usize| (4..12).contains(&(k % 16)) && (4..12).contains(&(k / 64 % 16));
    for (k, (png, jpeg)) in pairs.filter(|(k, _)| inner(*k)) {
        assert!(
            (*png - *jpeg).abs().max_element() <= 0.02,
            "texel {k}: {png} against {jpeg}"
        );
    }
    assert_eq!(
        fs::read(d.join("g.exr")).unwrap(),
        fs::read(d.join("e.exr")).unwrap()
    );
}

/// `wrap.glb`: Blender's MIRROR and EXTEND image extensions are glTF's MIRRORED_REPEAT and
/// CLAMP_TO_EDGE, and each plane's texture is sampled so: at UV (1.875, 0.125), in the second tile
/// along `u`, mirroring reads column 0 of make_gltf.py's bottom row and clamping column 3.
#[test]
fn samplers_wrap_modes_are_read() {
    let scene = Scene::load(&gltf_dir().join("wrap.glb")).unwrap();
    let textures: Vec<_> = scene
        .meshes
        .iter()
        .map(|m| {
            m.surface.materials[m.surface.triangle_materials[0] as usize]
                .diffuse_texture
                .clone()
                .unwrap()
        })
        .collect();
    assert_eq!(textures[0].wrap(), [Wrap::MirroredRepeat; 2]);
    assert_eq!(textures[1].wrap(), [Wrap::ClampToEdge; 2]);
    // v up: v = 0.125 is the bottom row's centre (row 3), and in the second tile mirrored too.
    let mirrored = textures[0].sample(Vec2::new(1.875, 0.125));
    let clamped = textures[1].sample(Vec2::new(1.875, 0.125));
    let bottom_row = 48 * 64;
    assert_eq!(mirrored, textures[0].texels()[bottom_row]);
    assert_eq!(clamped, textures[1].texels()[bottom_row + 63]);
}

/// A TOML `[gltf]` table takes the whole file (meshes, nodes, camera, animation) and the tables
/// beside it override it (`[image]`, `[camera]`, `[[light]]`) or add to it (`[[mesh]]`,
/// `[[instance]]`); its `fps` and `camera` are the flags', which take their place.
#[test]
fn a_toml_gltf_table_takes_the_file_and_the_tables_beside_it_override_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let glb = gltf_dir().join("hierarchy.glb");
    let shot = |extra: &str| {
        let toml = format!("[gltf]\npath = \"{}\"\n{extra}", glb.display());
        fs::write(d.join("shot.toml"), toml).unwrap();
        Scene::load(&d.join("shot.toml")).unwrap()
    };
    let direct = Scene::load(&glb).unwrap();
    let whole = shot("");
    assert_eq!(whole.camera, direct.camera);
    assert_eq!(whole.instances.len(), direct.instances.len());
    assert_eq!(whole.animation.instances.len(), 1);
    // The file's fps: frame 6 at 12 fps is frame 12 at the default 24.
    let (mut at_12, mut at_24) = (shot("fps = 12\n"), direct);
    at_12.set_frame(6.0);
    at_24.set_frame(12.0);
    assert_eq!(at_12.pose(), at_24.pose());
    // [image] keeps the file's camera and field of view at its size.
    let sized = shot("[image]\nwidth = 320\nheight = 180\n");
    assert_eq!((sized.camera.width, sized.camera.height), (320, 180));
    assert_eq!(sized.camera.position, whole.camera.position);
    assert_eq!(sized.camera.fov_y, whole.camera.fov_y);
    // [camera] replaces it; [[light]] is the scene's light; a TOML instance comes after the file's.
    let overridden = shot(
        "[camera]\nposition = [0.0, 1.0, 9.0]\n[[light]]\ntype = \"directional\"\n\
         direction = [0.0, -1.0, 0.0]\n[[mesh]]\nname = \"ground\"\nbuiltin = \"plane\"\n\
         [[instance]]\nmesh = \"ground\"\n",
    );
    assert_eq!(overridden.camera.position, DVec3::new(0.0, 1.0, 9.0));
    assert_eq!(overridden.lighting.lights.len(), 1);
    assert_eq!(overridden.instances.len(), whole.instances.len() + 1);
    let ground = overridden.instances.last().unwrap();
    assert_eq!(overridden.meshes[ground.mesh].name, "ground");
    // The same image as the file itself, and --camera picks among the file's cameras.
    let size = ["--width", "96", "--height", "72", "-q", "--channels", "Z"];
    fs::write(
        d.join("shot.toml"),
        format!("[gltf]\npath = \"{}\"\nfps = 12\n", glb.display()),
    )
    .unwrap();
    let frame = ["--frame", "6"];
    quatrace_ok(
        d,
        &[
            &["render", "shot.toml", "-o", "t.exr"],
            &size[..],
            &frame,
            &["--camera", "0"],
        ]
        .concat(),
    );
    let glb_path = glb.to_str().unwrap();
    quatrace_ok(
        d,
        &[
            &["render", glb_path, "-o", "g.exr", "--frame", "12"],
            &size[..],
        ]
        .concat(),
    );
    let (t, g) = (read_exr(&d.join("t.exr")), read_exr(&d.join("g.exr")));
    assert_eq!(t.channel("Z"), g.channel("Z"));
    assert!(t.channel("Z").iter().any(|z| z.is_finite()));
    let out = quatrace(
        d,
        &["render", "shot.toml", "--camera", "Nope", "-o", "x.exr"],
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("camera Nope"));
    fs::write(
        d.join("plain.toml"),
        "[[mesh]]\nname = \"m\"\nbuiltin = \"cube\"\n",
    )
    .unwrap();
    let out = quatrace(d, &["render", "plain.toml", "--camera", "0", "-o", "x.exr"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("plain.toml: --camera") && stderr.contains("no [gltf]"),
        "{stderr}"
    );
}
