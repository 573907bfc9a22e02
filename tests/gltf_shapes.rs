//! glTF skins and morph targets against Blender: files written by Blender's own exporter
//! (`tests/gltf/make_shapes.py`) rendered at some frames, and Blender's own evaluated meshes at
//! those frames (as OBJs of 17 significant digits, in world space) rendered through the same
//! camera by a TOML scene.

mod common;
use common::*;
use quatrace::scene::Scene;
use std::fs;
use std::path::{Path, PathBuf};

fn gltf_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/gltf")
}

/// The Blender frames make_shapes.py wrote the evaluated meshes at: Blender's exporter writes
/// frame `F` at glTF time `F/24` s (not from the scene's first frame), so quatrace frame `F` at
/// the default 24 fps.
const BLENDER_FRAMES: [i64; 4] = [1, 7, 13, 24];

const SIZE: [&str; 4] = ["--width", "160", "--height", "120"];

/// The depths of `command` (`render` or `raster`) of `scene` at `frame` (none: the scene's own).
fn depths(dir: &Path, command: &str, scene: &Path, frame: Option<i64>) -> Vec<f32> {
    let frame = frame.map(|f| f.to_string());
    let mut args = vec![command, scene.to_str().unwrap(), "-o", "z.exr", "-q"];
    args.extend(["--channels", "Z"]);
    args.extend(SIZE);
    if let Some(frame) = &frame {
        args.extend(["--frame", frame]);
    }
    quatrace_ok(dir, &args);
    read_exr(&dir.join("z.exr")).channel("Z").to_vec()
}

/// The largest relative difference of the depths both images cover, how many those are, and how
/// many pixels one covers and the other does not.
fn compare(ours: &[f32], theirs: &[f32]) -> (f32, usize, usize) {
    let (mut largest, mut both, mut one) = (0.0f32, 0, 0);
    for (a, b) in ours.iter().zip(theirs) {
        match (a.is_finite(), b.is_finite()) {
            (true, true) => {
                largest = largest.max((a - b).abs() / a.abs());
                both += 1;
            }
            (false, false) => {}
            _ => one += 1,
        }
    }
    (largest, both, one)
}

/// `name.glb` at each of [`BLENDER_FRAMES`] against Blender's evaluated `name_FFFF.obj` there,
/// through the glTF's camera, by the tracer and the rasterizer: the same depths within float32
/// agreement, on the same pixels but for a few along the silhouette. Returns the largest relative
/// depth difference.
///
/// Both sides are f32 vertices of the same pose: quatrace poses the file's f32 rest vertices, key
/// values and inverse bind matrices in f64 and keeps that f64 for depths; Blender evaluates the
/// same numbers in f32 (its armature and shape-key code) before the OBJ writes them out. The
/// vertices so differ by the f32 roundings of Blender's products (a few ulps, 2⁻²⁴ relative
/// each), and a depth by that over the cosine of the surface's slope to the ray: measured at most
/// 1.1e-7 of the depth for the shape keys and 7.4e-7 for the bones (the three bones' products,
/// at frame 13); 2e-6 (about 16 ulps) bounds it. The same pixels are covered (measured: all).
fn follows_blender(name: &str, glb: &str) -> f32 {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let glb = gltf_dir().join(glb);
    let scene = Scene::load(&glb).unwrap();
    let mut worst = 0.0f32;
    for frame in BLENDER_FRAMES {
        let obj = gltf_dir().join(format!("{name}_{frame:04}.obj"));
        let toml = format!(
            "{}[[mesh]]\nname = \"blender\"\npath = \"{}\"\n[[instance]]\nmesh = \"blender\"\n",
            camera_toml(&scene, 160, 120),
            obj.display()
        );
        let toml_path = d.join(format!("{name}_{frame}.toml"));
        fs::write(&toml_path, toml).unwrap();
        let theirs = depths(d, "render", &toml_path, None);
        for command in ["render", "raster"] {
            let ours = depths(d, command, &glb, Some(frame));
            let (largest, both, one) = compare(&ours, &theirs);
            eprintln!("{name} frame {frame} {command}: {largest:e} over {both}, {one} by one only");
            assert!(both > 800, "{name} frame {frame} {command}: {both} pixels");
            assert!(
                one <= 4,
                "{name} frame {frame} {command}: {one} pixels covered by one only"
            );
            assert!(
                largest <= 2e-6,
                "{name} frame {frame} {command}: {largest:e}"
            );
            worst = worst.max(largest);
        }
    }
    worst
}

/// Blender's cylinder skinned to three bones of a moved, turned armature, the bones' rotations
/// keyed: quatrace's linear blend skinning is Blender's armature deformation.
#[test]
fn a_skinned_mesh_bends_as_blenders_armature_bends_it() {
    follows_blender("bend", "bend.glb");
}

/// Blender's grid with two shape keys whose values are keyed, on a moved and turned object:
/// quatrace's morph targets and weights channel are Blender's shape keys, read from plain
/// accessors and from Blender's sparse ones alike.
#[test]
fn morph_targets_move_as_blenders_shape_keys_move() {
    follows_blender("shapes", "shapes.glb");
    follows_blender("shapes", "shapes_sparse.glb");
}

/// A frame's pose (and so its image hash, which `--skip-existing` compares) changes with the
/// joints and the morph weights though the camera and the instances stand still, and is the same
/// each time the frame is posed.
#[test]
fn the_pose_of_a_frame_holds_its_joints_and_weights() {
    for glb in ["bend.glb", "shapes.glb"] {
        let mut scene = Scene::load(&gltf_dir().join(glb)).unwrap();
        assert!(scene.animation.camera.is_none() && scene.animation.instances.is_empty());
        assert_eq!(
            scene.animation.frames(),
            Some((1.0000000298023224, 24.0)),
            "{glb}"
        );
        let first = scene.pose();
        let positions = scene.meshes[0].positions.clone();
        scene.set_frame(12.0);
        assert_ne!(scene.pose(), first, "{glb}");
        assert_ne!(scene.meshes[0].positions, positions, "{glb}");
        scene.set_frame(0.0);
        assert_eq!(scene.pose(), first, "{glb}");
        assert_eq!(scene.meshes[0].positions, positions, "{glb}");
    }
}

/// A change to a glTF document's JSON.
type Patch = dyn FnOnce(&mut serde_json::Value);

/// `name` (a GLB) with `patch` applied to its JSON, written into `dir`.
fn patched_glb(dir: &Path, name: &str, patch: impl FnOnce(&mut serde_json::Value)) -> PathBuf {
    let bytes = fs::read(gltf_dir().join(name)).unwrap();
    let chunk = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
    let json_end = 20 + chunk(12);
    let mut doc: serde_json::Value = serde_json::from_slice(&bytes[20..json_end]).unwrap();
    patch(&mut doc);
    let mut json = doc.to_string().into_bytes();
    json.resize(json.len().next_multiple_of(4), b' ');
    let rest = &bytes[json_end..];
    let mut glb = bytes[..8].to_vec();
    glb.extend(((12 + 8 + json.len() + rest.len()) as u32).to_le_bytes());
    glb.extend((json.len() as u32).to_le_bytes());
    glb.extend(b"JSON");
    glb.extend(json);
    glb.extend(rest);
    let path = dir.join(name);
    fs::write(&path, glb).unwrap();
    path
}

/// A skinned mesh that a second skinned node and an unskinned node place too: each skinned node
/// poses a copy of its own at the identity (the node's transform ignored), the same as the file's
/// own; the unskinned node places the rest mesh by its transform, unmoved by the animation.
#[test]
fn each_skinned_node_poses_its_own_copy_of_a_shared_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let shared = patched_glb(dir.path(), "bend.glb", |doc| {
        let nodes = doc["nodes"].as_array_mut().unwrap();
        nodes.push(serde_json::json!({"mesh": 0, "skin": 0, "translation": [5.0, 0.0, 0.0]}));
        nodes.push(serde_json::json!({"mesh": 0, "translation": [0.0, 4.0, 0.0]}));
        let roots = doc["scenes"][0]["nodes"].as_array_mut().unwrap();
        roots.extend([serde_json::json!(6), serde_json::json!(7)]);
    });
    let mut alone = Scene::load(&gltf_dir().join("bend.glb")).unwrap();
    let mut scene = Scene::load(&shared).unwrap();
    let rest = scene.meshes[0].positions.clone();
    for frame in [1.0, 12.0, 17.5] {
        alone.set_frame(frame);
        scene.set_frame(frame);
        let [file, second, unskinned] = &scene.instances[..] else {
            panic!("{} instances", scene.instances.len());
        };
        assert_eq!(unskinned.mesh, 0);
        assert_eq!(scene.meshes[0].positions, rest, "the unskinned copy moved");
        assert_eq!(unskinned.transform.translation.y, 4.0);
        assert_ne!(file.mesh, second.mesh);
        for skinned in [file, second] {
            assert_eq!(skinned.transform, Default::default());
            assert_eq!(
                scene.meshes[skinned.mesh],
                alone.meshes[alone.instances[0].mesh]
            );
            assert_ne!(scene.meshes[skinned.mesh].positions, rest);
        }
    }
}

/// Weights without animation (a node's, else the mesh's) morph the mesh once, at load: to the
/// very positions the animated file has at the frame where its keys hold those weights (Blender
/// frame 12: Bump 1, Wave 0.5).
#[test]
fn static_weights_morph_the_mesh_once_at_load() {
    let dir = tempfile::tempdir().unwrap();
    let mut animated = Scene::load(&gltf_dir().join("shapes.glb")).unwrap();
    animated.set_frame(12.0);
    let keyed = &animated.meshes[animated.instances[0].mesh];
    for (name, on_node) in [("the node's", true), ("the mesh's", false)] {
        let still = patched_glb(dir.path(), "shapes.glb", |doc| {
            doc.as_object_mut().unwrap().remove("animations");
            let owner = if on_node {
                &mut doc["nodes"][0]
            } else {
                &mut doc["meshes"][0]
            };
            owner["weights"] = serde_json::json!([1.0, 0.5]);
        });
        let still = Scene::load(&still).unwrap();
        assert!(still.animation.is_empty(), "{name}");
        assert_eq!(still.meshes.len(), 1, "{name}");
        assert_eq!(still.meshes[0].positions, keyed.positions, "{name}");
        assert_eq!(
            still.meshes[0].parsed_positions, keyed.parsed_positions,
            "{name}"
        );
    }
}

/// Skins and morph weights that do not fit their meshes, or that could pose a vertex beyond the
/// coordinates quatrace traces, are errors naming the glTF path, with a non-zero exit.
#[test]
fn skins_and_weights_that_do_not_fit_are_errors_naming_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let accessor_count = |doc: &mut serde_json::Value, index: &serde_json::Value, count: u64| {
        doc["accessors"][index.as_u64().unwrap() as usize]["count"] = count.into();
    };
    let cases: [(&str, Box<Patch>, &str); 5] = [
        (
            "bend.glb",
            Box::new(|doc| doc["nodes"][4]["translation"] = serde_json::json!([1e30, 0.0, 0.0])),
            "nodes[3] ('Tube'): its posed vertices may reach 1.0000000150474662e30 from the \
             origin, beyond 1e15",
        ),
        (
            "bend.glb",
            Box::new(|doc| doc["skins"][0]["joints"] = serde_json::json!([2])),
            "meshes[0].primitives[0].attributes: meshes[0].primitives[0] weighs joint 2, beyond \
             the 1 joints of skins[0], and nodes[3] ('Tube') skins it",
        ),
        (
            "bend.glb",
            Box::new(move |doc| {
                let ibm = doc["skins"][0]["inverseBindMatrices"].clone();
                accessor_count(doc, &ibm, 2);
            }),
            "skins[0].inverseBindMatrices: has 2 matrices for 3 joints",
        ),
        (
            "shapes.glb",
            Box::new(move |doc| {
                let output = doc["animations"][0]["samplers"][0]["output"].clone();
                accessor_count(doc, &output, 5);
            }),
            "animations[0].channels[0].sampler.output: has 5 weights; 24 keys of 2 morph targets \
             take 48",
        ),
        (
            "shapes.glb",
            Box::new(|doc| {
                doc.as_object_mut().unwrap().remove("animations");
                doc["nodes"][0]["weights"] = serde_json::json!([1.0]);
            }),
            "nodes[0] ('Sheet').weights: has 1 weights for 2 morph targets",
        ),
    ];
    for (name, patch, message) in cases {
        let glb = patched_glb(d, name, patch);
        let out = quatrace(d, &["render", glb.to_str().unwrap(), "-q", "-o", "x.exr"]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{message}");
        assert!(stderr.contains(message), "{message}: {stderr}");
    }
}

/// A skinned, morphed sequence is the same bytes at any thread count, and `--frames` (which
/// rebuilds only the posed meshes' BLASes from frame to frame) makes each frame's pixels as
/// `--frame` does: also with a still mesh beside the posed ones (`shared.glb`: the skinned mesh
/// placed unskinned too) and with only instances moving (`hierarchy.glb`).
#[test]
fn posed_frames_are_the_same_bytes_at_any_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let shared = patched_glb(d, "bend.glb", |doc| {
        doc["nodes"]
            .as_array_mut()
            .unwrap()
            .push(serde_json::json!({"mesh": 0}));
        doc["scenes"][0]["nodes"]
            .as_array_mut()
            .unwrap()
            .push(serde_json::json!(6));
    });
    let scenes = ["bend.glb", "shapes_sparse.glb", "hierarchy.glb"].map(|g| gltf_dir().join(g));
    for glb in scenes.iter().chain([&shared]) {
        let glb = glb.to_str().unwrap();
        let mut runs = Vec::new();
        for threads in ["1", "2"] {
            let args = [
                "render",
                glb,
                "-o",
                "s.exr",
                "--frames",
                "6..7",
                "--threads",
                threads,
            ];
            quatrace_ok(d, &[&args[..], &SIZE[..], &["-q"]].concat());
            runs.push(["s_0006.exr", "s_0007.exr"].map(|f| fs::read(d.join(f)).unwrap()));
        }
        assert!(runs[0] == runs[1], "{glb}: the thread counts differ");
        let args = ["render", glb, "-o", "one.exr", "--frame", "7", "-q"];
        quatrace_ok(d, &[&args[..], &SIZE[..]].concat());
        let one = fs::read(d.join("one.exr")).unwrap();
        assert_eq!(
            without_image_hash(one),
            without_image_hash(runs[0][1].clone()),
            "{glb}"
        );
    }
}
