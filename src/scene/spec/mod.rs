//! The TOML scene format (see the module docs of `scene`): `syntax.rs` reads what the file says,
//! `checks.rs` checks it into the scene's parts, and `parse` here assembles the scene (with a
//! `[gltf]` file's, large files read in batches).

use super::gltf::{self, CameraChoice, GltfOptions};
use super::Lighting;
use super::{
    framing_camera, toml_batches, world_bounds, Animation, InputFile, Instance, InstanceTracks,
    LoadBudget, Mesh, Scene, SceneError,
};
use std::path::Path;

mod checks;
mod syntax;

use checks::*;
use syntax::*;

pub use checks::{camera_from_parts, check_image_size, CameraParts};

/// Largest accepted image side, in pixels.
pub const MAX_IMAGE_SIDE: u32 = 32_768;
/// Largest accepted image area, in pixels (256 Mpixel, ~5 GiB of f32 R, G, B, A, Z).
pub const MAX_IMAGE_PIXELS: u64 = 1 << 28;

/// The most samples per pixel a scene or `--spp` may ask for.
pub const MAX_SAMPLES_PER_PIXEL: u32 = 4096;

/// Parses and validates a TOML scene; mesh paths are relative to `base`.
pub(in crate::scene) fn parse(
    text: &str,
    file: &Path,
    base: &Path,
    mut budget: LoadBudget,
    gltf_flags: &GltfOptions,
) -> Result<Scene, SceneError> {
    // A large file's instances and camera keys ([[instance]] and [[camera.keyframes]] tables, or
    // the elements of an inline array), and the keys of a large [[instance]] table, are parsed in
    // batches, after the rest (toml_batches).
    let large = text.len() > toml_batches::SPLIT_ABOVE_BYTES;
    let split = |name| {
        large
            .then(|| toml_batches::split(text, name))
            .flatten()
            .filter(|items| !items.blocks.is_empty())
    };
    let [instance_blocks, key_blocks] = toml_batches::BATCHED.map(split);
    let per_byte = if instance_blocks.is_some() || key_blocks.is_some() {
        super::LOAD_BYTES_PER_BATCHED_TOML_BYTE
    } else {
        super::LOAD_BYTES_PER_TOML_BYTE
    };
    budget.take(file, "TOML scene", text.len() as u64, per_byte)?;
    let mut spec: SceneSpec = if instance_blocks.is_none() && key_blocks.is_none() {
        toml::from_str(text).map_err(|e| toml_error(file, text, &e))?
    } else {
        let mut blocks: Vec<_> = instance_blocks
            .iter()
            .chain(&key_blocks)
            .flat_map(|items| items.blocks.iter().cloned())
            .collect();
        blocks.sort_by_key(|b| b.start);
        let rest = toml_batches::without(text, &blocks);
        toml::from_str(&rest).map_err(|e| toml_error(file, &rest, &e))?
    };
    if let Some(items) = &key_blocks {
        let Some(camera) = spec.camera.as_mut() else {
            return Err(SceneError::new(
                file,
                "camera",
                "[[camera.keyframes]] need a [camera] table",
            ));
        };
        let keys = all_items(file, text, items, |b: CameraKeyBatch| b.camera.keyframes)?;
        camera.keyframes = Some(keys);
    }
    let mut cx = Context {
        file,
        warnings: Vec::new(),
        inputs: vec![InputFile::new(file, "the scene")],
        budget,
        allow_outside_uris: gltf_flags.allow_outside_uris,
    };
    let mut shot = match spec.gltf.take() {
        Some(g) => Some(gltf_shot(&mut cx, g, base, gltf_flags)?),
        None if gltf_flags.camera != CameraChoice::First => {
            return Err(cx.error(
                "--camera",
                "picks a camera of a glTF scene; this TOML scene has no [gltf] file",
            ));
        }
        None => None,
    };
    let size = match (&spec.image, &shot) {
        (None, Some(shot)) => (shot.camera.width, shot.camera.height),
        (image, _) => image_size(&cx, image.as_ref())?,
    };
    let (width, height) = size;
    let mut meshes = meshes(&mut cx, &spec.mesh, base)?;
    let (instances, instance_tracks) = match &instance_blocks {
        None => instances(
            &mut cx,
            std::mem::take(&mut spec.instance).into_iter().map(Ok),
            &mut meshes,
        )?,
        Some(items) => {
            let keys = Some("instance.keyframes");
            let tables = toml_batches::batches(text, items, keys, |b: InstanceBatch| b.instance);
            let specs = tables.flat_map(|batch| match batch {
                Ok(specs) => (specs.into_iter())
                    .map(|(spec, keys)| with_keys(file, text, spec, keys))
                    .collect::<Vec<_>>(),
                Err(e) => vec![Err(toml_error_at(file, text, e.offset, &e.error))],
            });
            instances(&mut cx, specs, &mut meshes)?
        }
    };
    if instances.is_empty() && shot.is_none() {
        cx.warn(
            "instance",
            "the scene places no [[instance]]: the image will be empty",
        );
    }
    let has_lights = !spec.light.is_empty() || spec.environment.is_some();
    let lighting = lighting(&mut cx, spec.light, spec.environment, spec.render)?;
    let (meshes, instances, instance_tracks) = match &mut shot {
        Some(shot) => after_shot(shot, meshes, instances, instance_tracks),
        None => (meshes, instances, instance_tracks),
    };
    let (camera, framed_bounds, camera_track) = match (spec.camera, shot.as_ref()) {
        (Some(c), _) => {
            let (camera, track) = camera(&mut cx, c, width, height)?;
            (camera, None, track)
        }
        (None, Some(shot)) if shot.framed_bounds.is_none() => (
            shot.camera.with_resolution(width, height),
            None,
            shot.animation.camera.clone(),
        ),
        (None, _) => {
            let bounds = world_bounds(&meshes, &instances);
            (framing_camera(bounds, width, height), Some(bounds), None)
        }
    };
    // The [gltf] file's meshes come first, so that its deformed meshes keep their indices.
    let deformations = (shot.as_mut())
        .map(|shot| std::mem::take(&mut shot.animation.deformations))
        .unwrap_or_default();
    let lighting = match shot {
        Some(shot) if !has_lights => Lighting {
            samples_per_pixel: lighting.samples_per_pixel,
            ..shot.lighting
        },
        _ => lighting,
    };
    let mut scene = Scene {
        camera,
        framed_bounds,
        meshes,
        instances,
        animation: Animation {
            camera: camera_track,
            instances: instance_tracks,
            deformations,
        },
        lighting,
        warnings: cx.warnings,
        inputs: cx.inputs,
    };
    // An animated scene starts at frame 0 (a key-less object keeps its static pose).
    scene.set_frame(0.0);
    Ok(scene)
}

/// Every item of `split`, parsed in batches as documents of type `B` and taken out of each by
/// `items` ([`toml_batches::batches`]); errors are located in `text`.
fn all_items<B: serde::de::DeserializeOwned, T>(
    file: &Path,
    text: &str,
    split: &toml_batches::Split,
    items: fn(B) -> Vec<T>,
) -> Result<Vec<T>, SceneError> {
    let mut all = Vec::with_capacity(split.blocks.len());
    for batch in toml_batches::batches(text, split, None, items) {
        let batch = batch.map_err(|e| toml_error_at(file, text, e.offset, &e.error))?;
        all.extend(batch.into_iter().map(|(item, _)| item));
    }
    Ok(all)
}

/// `spec` with the key frames of its large `[[instance]]` table, which were left out of its batch
/// (`keys`), parsed in batches of their own.
fn with_keys(
    file: &Path,
    text: &str,
    mut spec: InstanceSpec,
    keys: Option<toml_batches::Split>,
) -> Result<InstanceSpec, SceneError> {
    if let Some(keys) = keys {
        let keys = all_items(file, text, &keys, |b: InstanceKeyBatch| {
            b.instance.keyframes
        })?;
        spec.keyframes = Some(keys);
    }
    Ok(spec)
}

/// The `[gltf]` file's scene, read with the table's `camera` and `fps` (the command line's
/// `--camera` and `--fps` taking their place); its warnings and input files become the TOML
/// scene's.
fn gltf_shot(
    cx: &mut Context,
    spec: GltfSpec,
    base: &Path,
    flags: &GltfOptions,
) -> Result<Scene, SceneError> {
    let fps = spec.fps.map(|f| cx.positive("gltf.fps", f)).transpose()?;
    let camera = match spec.camera {
        None => CameraChoice::First,
        Some(GltfCamera::Index(i)) => CameraChoice::Named(i.to_string()),
        Some(GltfCamera::Name(name)) => CameraChoice::Named(name),
    };
    let allow_outside_uris = spec.allow_outside_uris.unwrap_or(false);
    let options = GltfOptions {
        camera,
        fps,
        allow_outside_uris,
    }
    .overridden_by(flags);
    let path = base.join(&spec.path);
    if let Some(problem) = super::unreadable_input(&path) {
        return Err(cx.error(
            "gltf.path",
            format!("the glTF file {} {problem}", path.display()),
        ));
    }
    cx.budget.take(
        &path,
        "glTF",
        super::file_len(&path),
        super::LOAD_BYTES_PER_OBJ_BYTE,
    )?;
    // The file's own errors name it and their glTF path, after the TOML's field.
    let mut shot = gltf::load_shot(&path, &options, &mut cx.budget)
        .map_err(|e| cx.error("gltf.path", e.to_string()))?;
    cx.warnings.append(&mut shot.warnings);
    cx.inputs.append(&mut shot.inputs);
    Ok(shot)
}

/// The `[gltf]` file's meshes and instances (moved out of `shot`), then the TOML's (their mesh
/// and instance indices moved past the file's), with the file's animated instances' tracks and
/// the TOML's.
fn after_shot(
    shot: &mut Scene,
    meshes: Vec<Mesh>,
    instances: Vec<Instance>,
    tracks: InstanceTracks,
) -> (Vec<Mesh>, Vec<Instance>, InstanceTracks) {
    let (mesh_base, instance_base) = (shot.meshes.len(), shot.instances.len());
    let all_meshes = std::mem::take(&mut shot.meshes)
        .into_iter()
        .chain(meshes)
        .collect();
    let moved = instances.into_iter().map(|i| Instance {
        mesh: i.mesh + mesh_base,
        ..i
    });
    let all_instances = std::mem::take(&mut shot.instances)
        .into_iter()
        .chain(moved)
        .collect();
    let moved_tracks = tracks.into_iter().map(|(i, t)| (i + instance_base, t));
    let all_tracks = std::mem::take(&mut shot.animation.instances).into_iter();
    (
        all_meshes,
        all_instances,
        all_tracks.chain(moved_tracks).collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_keys_get_the_nearest_valid_key() {
        let m = "unknown field `fovy_deg`, expected one of `position`, `rotation`, `fov_y_deg`, `theta_deg`";
        assert_eq!(unknown_field_suggestion(m).as_deref(), Some("fov_y_deg"));
        let m = "unknown field `banana`, expected one of `position`, `rotation`";
        assert_eq!(unknown_field_suggestion(m), None);
        let camera =
            "expected one of `position`, `rotation`, `look_at`, `up`, `axis`, `angle_deg`, \
                      `fov_y_deg`, `theta_deg`";
        for (typed, meant) in [
            ("fovy", Some("fov_y_deg")),
            ("FOV", Some("fov_y_deg")),
            ("theta", Some("theta_deg")),
            ("pos", Some("position")),
            ("lookat", Some("look_at")),
            ("angel_deg", Some("angle_deg")),
            ("zz", None),
            ("quaternion", None),
        ] {
            let m = format!("unknown field `{typed}`, {camera}");
            assert_eq!(unknown_field_suggestion(&m).as_deref(), meant, "{typed}");
        }
        assert_eq!(edit_distance("kitten", "sitting"), 3);
    }
}
