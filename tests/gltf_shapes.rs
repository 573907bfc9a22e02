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
