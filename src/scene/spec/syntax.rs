//! What a TOML scene file says: the tables and keys serde reads (`deny_unknown_fields`), and the
//! TOML errors, located by line and column with the nearest valid key suggested. Nothing is
//! checked here beyond the TOML types: that is `checks.rs`.

use super::super::SceneError;
use serde::Deserialize;
use std::path::Path;

/// A number written as a TOML integer or float.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(untagged)]
pub(super) enum Number {
    Float(f64),
    Integer(i64),
}

impl From<Number> for f64 {
    fn from(n: Number) -> f64 {
        match n {
            Number::Float(f) => f,
            Number::Integer(i) => i as f64,
        }
    }
}

pub(super) type Vec3Spec = [Number; 3];

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct SceneSpec {
    pub(super) camera: Option<CameraSpec>,
    pub(super) image: Option<ImageSpec>,
    #[serde(default)]
    pub(super) mesh: Vec<MeshSpec>,
    #[serde(default)]
    pub(super) instance: Vec<InstanceSpec>,
    #[serde(default)]
    pub(super) light: Vec<LightSpec>,
    pub(super) environment: Option<EnvironmentSpec>,
    pub(super) render: Option<RenderSpec>,
    pub(super) gltf: Option<GltfSpec>,
}

/// `[gltf]`: a whole glTF scene (meshes, nodes, camera, lights, animation), which the other
/// tables beside it override or add to.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct GltfSpec {
    pub(super) path: String,
    pub(super) camera: Option<GltfCamera>,
    pub(super) fps: Option<Number>,
    /// As `--allow-outside-uris`.
    pub(super) allow_outside_uris: Option<bool>,
}

/// `[gltf] camera`: a camera or node name, or an index into `cameras[]` (as `--camera`).
#[derive(Deserialize)]
#[serde(untagged)]
pub(super) enum GltfCamera {
    Index(u64),
    Name(String),
}

/// A batch of a large file's `[[instance]]` tables (`toml_batches`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct InstanceBatch {
    pub(super) instance: Vec<InstanceSpec>,
}

/// A batch of the key frames of a large `[[instance]]` table (`toml_batches`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct InstanceKeyBatch {
    pub(super) instance: InstanceKeys,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct InstanceKeys {
    pub(super) keyframes: Vec<InstanceKeySpec>,
}

/// A batch of a large file's `[[camera.keyframes]]` tables (`toml_batches`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct CameraKeyBatch {
    pub(super) camera: CameraKeys,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct CameraKeys {
    pub(super) keyframes: Vec<CameraKeySpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct LightSpec {
    #[serde(rename = "type")]
    pub(super) kind: String,
    pub(super) direction: Option<Vec3Spec>,
    pub(super) position: Option<Vec3Spec>,
    pub(super) radius: Option<Number>,
    pub(super) color: Option<Vec3Spec>,
    pub(super) intensity: Option<Number>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct EnvironmentSpec {
    pub(super) color: Option<Vec3Spec>,
    pub(super) top: Option<Vec3Spec>,
    pub(super) bottom: Option<Vec3Spec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RenderSpec {
    pub(super) spp: u32,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct CameraSpec {
    pub(super) position: Vec3Spec,
    pub(super) rotation: Option<[Number; 4]>,
    pub(super) look_at: Option<Vec3Spec>,
    pub(super) up: Option<Vec3Spec>,
    pub(super) axis: Option<Vec3Spec>,
    pub(super) angle_deg: Option<Number>,
    pub(super) fov_y_deg: Option<Number>,
    pub(super) theta_deg: Option<Number>,
    pub(super) keyframes: Option<Vec<CameraKeySpec>>,
}

/// A camera key: a field left out keeps the camera's static value.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct CameraKeySpec {
    pub(super) frame: Number,
    pub(super) position: Option<Vec3Spec>,
    pub(super) rotation: Option<[Number; 4]>,
}

/// An instance key: a field left out keeps the instance's static value.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct InstanceKeySpec {
    pub(super) frame: Number,
    pub(super) translation: Option<Vec3Spec>,
    pub(super) rotation: Option<[Number; 4]>,
}

/// A key of either kind, as `Context::track` reads it.
pub(super) struct KeySpec {
    pub(super) frame: Number,
    pub(super) position: Option<Vec3Spec>,
    pub(super) rotation: Option<[Number; 4]>,
}

impl From<CameraKeySpec> for KeySpec {
    fn from(k: CameraKeySpec) -> Self {
        Self {
            frame: k.frame,
            position: k.position,
            rotation: k.rotation,
        }
    }
}

impl From<InstanceKeySpec> for KeySpec {
    fn from(k: InstanceKeySpec) -> Self {
        Self {
            frame: k.frame,
            position: k.translation,
            rotation: k.rotation,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ImageSpec {
    pub(super) width: u32,
    pub(super) height: u32,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct MeshSpec {
    pub(super) name: String,
    pub(super) path: Option<String>,
    pub(super) builtin: Option<String>,
    pub(super) segments: Option<u32>,
    pub(super) bumpy: Option<bool>,
    pub(super) minor_radius: Option<Number>,
    pub(super) color: Option<Vec3Spec>,
    pub(super) texture: Option<String>,
    pub(super) texture_repeat: Option<Number>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct InstanceSpec {
    pub(super) mesh: String,
    pub(super) translation: Option<Vec3Spec>,
    pub(super) rotation: Option<[Number; 4]>,
    pub(super) look_at: Option<Vec3Spec>,
    pub(super) up: Option<Vec3Spec>,
    pub(super) axis: Option<Vec3Spec>,
    pub(super) angle_deg: Option<Number>,
    pub(super) scale: Option<ScaleSpec>,
    pub(super) color: Option<Vec3Spec>,
    pub(super) reflectance: Option<Number>,
    pub(super) mirror: Option<Vec3Spec>,
    pub(super) inversion: Option<InversionSpec>,
    pub(super) keyframes: Option<Vec<InstanceKeySpec>>,
}

/// `inversion = { center = [x, y, z], radius = r, tolerance = ε }`: the mesh inverted in a sphere
/// in its own space, before the instance's transform.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct InversionSpec {
    pub(super) center: Vec3Spec,
    pub(super) radius: Number,
    pub(super) tolerance: Number,
}

#[derive(Deserialize)]
#[serde(untagged)]
pub(super) enum ScaleSpec {
    Uniform(Number),
    PerAxis(Vec3Spec),
}

/// The orientation forms shared by the camera and instances: exactly one of `rotation`,
/// `look_at` (+ optional `up`), or `axis` + `angle_deg`; none means identity.
pub(super) struct OrientationSpec {
    pub(super) rotation: Option<[Number; 4]>,
    pub(super) look_at: Option<Vec3Spec>,
    pub(super) up: Option<Vec3Spec>,
    pub(super) axis: Option<Vec3Spec>,
    pub(super) angle_deg: Option<Number>,
}

/// A TOML error located by line and column, with the nearest valid key suggested for an unknown one.
pub(super) fn toml_error(file: &Path, text: &str, error: &toml::de::Error) -> SceneError {
    toml_error_at(file, text, error.span().map(|span| span.start), error)
}

/// [`toml_error`] for an error found at byte `offset` of `text` (a batch's error, mapped back).
pub(super) fn toml_error_at(
    file: &Path,
    text: &str,
    offset: Option<usize>,
    error: &toml::de::Error,
) -> SceneError {
    let location = offset.map_or("TOML".to_string(), |start| {
        let before = &text[..start.min(text.len())];
        let line = before.matches('\n').count() + 1;
        let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
        format!("line {line}, column {column}")
    });
    let message = error.message().trim_end().to_string();
    let suggestion = unknown_field_suggestion(&message)
        .map_or(String::new(), |s| format!(" (did you mean `{s}`?)"));
    SceneError::new(file, location, message + &suggestion)
}

/// For serde's "unknown field `x`, expected one of `a`, `b`" message: the expected name nearest to
/// `x` in edit distance among the likely meant ones: those within half their length of it (a typo)
/// or that contain its letters in order (an abbreviation: `fovy` for `fov_y_deg`).
pub(super) fn unknown_field_suggestion(message: &str) -> Option<String> {
    let rest = message.strip_prefix("unknown field `")?;
    let (unknown, expected) = rest.split_once('`')?;
    expected
        .split('`')
        .skip(1)
        .step_by(2)
        .map(|candidate| (edit_distance(unknown, candidate), candidate))
        .filter(|&(d, candidate)| {
            d <= candidate.len().max(unknown.len()) / 2 || abbreviates(unknown, candidate)
        })
        .min()
        .map(|(_, candidate)| candidate.to_string())
}

/// Whether `short` (of three or more letters) appears in `long` in order, case aside.
pub(super) fn abbreviates(short: &str, long: &str) -> bool {
    let mut letters = long.chars().map(|c| c.to_ascii_lowercase());
    short.chars().count() >= 3
        && short
            .chars()
            .all(|c| letters.any(|l| l == c.to_ascii_lowercase()))
}

/// Levenshtein distance between two short keys.
pub(super) fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diagonal = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let next = (diagonal + usize::from(ca != cb))
                .min(row[j] + 1)
                .min(row[j + 1] + 1);
            diagonal = row[j + 1];
            row[j + 1] = next;
        }
    }
    row[b.len()]
}
