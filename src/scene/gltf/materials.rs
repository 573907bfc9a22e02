//! glTF materials and textures: base colours (their factors checked), their textures, samplers
//! and texture transforms (`KHR_texture_transform`), emission (`KHR_materials_emissive_strength`)
//! and mirrors.

use super::buffers::{uri_source, view_range, Source, UriBase};
use super::error;
use crate::scene::material::{is_colour, Texture, Wrap};
use crate::scene::{InputFile, LoadBudget, Material, SceneError};
use glam::{Vec2, Vec3};
use gltf::json;
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

/// A material's base colour texture, wrapped by its texture's sampler, the `TEXCOORD_n` set it
/// is read at (`KHR_texture_transform`'s `texCoord`, if given, in place of the texture's), and
/// the transform of those coordinates.
#[derive(Clone)]
pub(super) struct BaseColorTexture {
    pub(super) texture: Arc<Texture>,
    pub(super) uv_set: u32,
    pub(super) transform: UvTransform,
}

/// `KHR_texture_transform`: texture coordinates `uv' = T R S uv` with `T` the translation by
/// `offset`, `R = [[cos r, sin r], [−sin r, cos r]]` the rotation by `rotation` (counter-clockwise
/// in the image, whose `v` points down) and `S` the scaling by `scale`, in glTF's `(u, v)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct UvTransform {
    pub(super) offset: [f32; 2],
    pub(super) rotation: f32,
    pub(super) scale: [f32; 2],
}

impl UvTransform {
    /// No transform.
    pub(super) const IDENTITY: Self = Self {
        offset: [0.0; 2],
        rotation: 0.0,
        scale: [1.0; 2],
    };

    /// Texture coordinates `[u, v]` of the file as quatrace stores them: `T R S (u, v)`, then
    /// `(u', 1 − v')` (glTF's `v` points down the image, quatrace's up):
    /// `u' = oₓ + cos r · sₓ u + sin r · s_y v`, `v' = o_y − sin r · sₓ u + cos r · s_y v`.
    pub(super) fn stored(&self, [u, v]: [f32; 2]) -> Vec2 {
        if *self == Self::IDENTITY {
            return Vec2::new(u, 1.0 - v);
        }
        let (sin, cos) = self.rotation.sin_cos();
        let (su, sv) = (self.scale[0] * u, self.scale[1] * v);
        let u = self.offset[0] + cos * su + sin * sv;
        let v = self.offset[1] - sin * su + cos * sv;
        Vec2::new(u, 1.0 - v)
    }
}

/// The texture coordinates `uv` of the file as quatrace stores them for `texture`
/// ([`UvTransform::stored`]; untransformed without a texture).
pub(super) fn stored_uv(texture: Option<&BaseColorTexture>, uv: [f32; 2]) -> Vec2 {
    texture
        .map_or(UvTransform::IDENTITY, |t| t.transform)
        .stored(uv)
}

/// `materials[m].pbrMetallicRoughness.baseColorTexture`'s `KHR_texture_transform`, its numbers
/// checked to be finite.
fn uv_transform(
    path: &Path,
    m: usize,
    info: &json::texture::Info,
) -> Result<(UvTransform, Option<u32>), SceneError> {
    let Some(t) = info
        .extensions
        .as_ref()
        .and_then(|e| e.texture_transform.as_ref())
    else {
        return Ok((UvTransform::IDENTITY, None));
    };
    let transform = UvTransform {
        offset: t.offset.0,
        rotation: t.rotation.0,
        scale: t.scale.0,
    };
    let numbers = [transform.offset, transform.scale, [transform.rotation; 2]];
    if numbers.iter().flatten().any(|x| !x.is_finite()) {
        return Err(error(
            path,
            format!(
                "materials[{m}].pbrMetallicRoughness.baseColorTexture.extensions.\
                 KHR_texture_transform"
            ),
            format!("{transform:?}: its numbers must be finite"),
        ));
    }
    Ok((transform, t.tex_coord))
}

/// Each material's base colour texture, if it has one. Each image is decoded once (PNG or JPEG,
/// sRGB to linear), and each pair of it and a sampler's wraps made once (a copy of its texels,
/// reserved first) and shared by the materials that show it; the samplers'
/// filters are not read (lookups are bilinear).
pub(super) fn base_color_textures(
    path: &Path,
    root: &json::Root,
    buffers: &[Vec<u8>],
    base: &UriBase,
    inputs: &mut Vec<InputFile>,
    budget: &mut LoadBudget,
) -> Result<Vec<Option<BaseColorTexture>>, SceneError> {
    let mut images: HashMap<usize, Texture> = HashMap::new();
    let mut wrapped: HashMap<(usize, [Wrap; 2]), Arc<Texture>> = HashMap::new();
    let mut out = Vec::new();
    for (m, material) in root.materials.iter().enumerate() {
        let Some(info) = &material.pbr_metallic_roughness.base_color_texture else {
            out.push(None);
            continue;
        };
        let texture = &root.textures[info.index.value()];
        let image = texture.source.value();
        if let std::collections::hash_map::Entry::Vacant(entry) = images.entry(image) {
            entry.insert(decode_image(
                path, root, image, buffers, base, inputs, budget,
            )?);
        }
        let [u, v] = match &texture.sampler {
            Some(sampler) => sampler_wrap(path, root, sampler.value())?,
            None => [Wrap::Repeat; 2],
        };
        let texture = match wrapped.entry((image, [u, v])) {
            std::collections::hash_map::Entry::Occupied(entry) => entry.get().clone(),
            std::collections::hash_map::Entry::Vacant(entry) => {
                let decoded = &images[&image];
                let at = format!("materials[{m}].pbrMetallicRoughness.baseColorTexture");
                let what = format!("image {image}'s texels with its sampler's wraps");
                budget.reserve(path, at, &what, decoded.bytes())?;
                entry
                    .insert(Arc::new(decoded.clone().with_wrap(u, v)))
                    .clone()
            }
        };
        let (transform, uv_set) = uv_transform(path, m, info)?;
        out.push(Some(BaseColorTexture {
            texture,
            uv_set: uv_set.unwrap_or(info.tex_coord),
            transform,
        }));
    }
    // The decoded images are dropped; their wrapped copies are kept.
    budget.release(images.values().map(Texture::bytes).sum());
    Ok(out)
}

/// `images[i]` decoded, from its buffer view or its `uri`, within what `budget` leaves (an image
/// file's bytes are reserved while it is decoded, and the texels kept).
pub(super) fn decode_image(
    path: &Path,
    root: &json::Root,
    i: usize,
    buffers: &[Vec<u8>],
    base: &UriBase,
    inputs: &mut Vec<InputFile>,
    budget: &mut LoadBudget,
) -> Result<Texture, SceneError> {
    let at = format!("images[{i}]");
    let image = &root.images[i];
    let decode = |bytes: &[u8], budget: &LoadBudget| {
        Texture::decode(bytes, budget.remaining())
            .map_err(|e| error(path, &at, format!("cannot decode the image: {e}")))
    };
    let texture = match (&image.buffer_view, image.uri.as_deref()) {
        (Some(view), _) => {
            // In range: checked with its buffer's views (`buffers`).
            let view = &root.buffer_views[view.value()];
            let range = view_range(view);
            let buffer = &buffers[view.buffer.value()];
            decode(&buffer[range.start as usize..range.end as usize], budget)?
        }
        (None, Some(uri)) => {
            let role = format!("image {i} of the glTF");
            let at_uri = format!("{at}.uri");
            match uri_source(path, &at_uri, uri, base, inputs, role.clone())? {
                Source::Bytes(bytes) => decode(&bytes, budget)?,
                Source::File(file) => {
                    let length = crate::scene::file_len(&file);
                    budget.reserve(path, &at_uri, &format!("reading the {role}"), length)?;
                    let bytes = std::fs::read(&file).map_err(|e| {
                        let message = format!("cannot read the {role}, {}: {e}", file.display());
                        error(path, &at_uri, message)
                    })?;
                    let texture = decode(&bytes, budget);
                    budget.release(length);
                    texture?
                }
            }
        }
        (None, None) => return Err(error(path, &at, "has neither a uri nor a bufferView")),
    };
    budget.reserve(path, &at, "its texels", texture.bytes())?;
    Ok(texture)
}

/// `samplers[k]`'s `wrapS` and `wrapT`.
pub(super) fn sampler_wrap(
    path: &Path,
    root: &json::Root,
    k: usize,
) -> Result<[Wrap; 2], SceneError> {
    use json::texture::WrappingMode;
    let sampler = &root.samplers[k];
    let wrap = |mode: &json::validation::Checked<WrappingMode>, key: &str| match mode {
        json::validation::Checked::Valid(WrappingMode::Repeat) => Ok(Wrap::Repeat),
        json::validation::Checked::Valid(WrappingMode::ClampToEdge) => Ok(Wrap::ClampToEdge),
        json::validation::Checked::Valid(WrappingMode::MirroredRepeat) => Ok(Wrap::MirroredRepeat),
        json::validation::Checked::Invalid => Err(error(
            path,
            format!("samplers[{k}].{key}"),
            "not a wrap mode (10497 REPEAT, 33071 CLAMP_TO_EDGE or 33648 MIRRORED_REPEAT)",
        )),
    };
    Ok([
        wrap(&sampler.wrap_s, "wrapS")?,
        wrap(&sampler.wrap_t, "wrapT")?,
    ])
}

/// A glTF material as quatrace's: the base colour factor (times the base colour texture) is the
/// diffuse colour, `emissiveFactor` times `KHR_materials_emissive_strength` the emission, and a
/// metallic (≥ 0.9), smooth (roughness ≤ 0.1) surface a mirror whose reflectance is its base
/// colour factor's mean. Its factors are checked ([`unit_factors`]; the strength finite and not
/// negative).
pub(super) fn material(
    path: &Path,
    source: &gltf::Material,
    texture: &Option<BaseColorTexture>,
) -> Result<Material, SceneError> {
    let at = |key: &str| format!("materials[{}].{key}", source.index().unwrap_or(0));
    let pbr = source.pbr_metallic_roughness();
    let [r, g, b, _] = unit_factors(
        path,
        at("pbrMetallicRoughness.baseColorFactor"),
        pbr.base_color_factor(),
    )?;
    let color = Vec3::new(r, g, b);
    let [metallic] = unit_factors(
        path,
        at("pbrMetallicRoughness.metallicFactor"),
        [pbr.metallic_factor()],
    )?;
    let [roughness] = unit_factors(
        path,
        at("pbrMetallicRoughness.roughnessFactor"),
        [pbr.roughness_factor()],
    )?;
    let emissive = unit_factors(path, at("emissiveFactor"), source.emissive_factor())?;
    let strength = source.emissive_strength().unwrap_or(1.0);
    if !is_colour(&[strength]) {
        return Err(error(
            path,
            at("extensions.KHR_materials_emissive_strength.emissiveStrength"),
            format!("is {strength}, not a finite number ≥ 0"),
        ));
    }
    let mirror = metallic >= 0.9 && roughness <= 0.1;
    Ok(Material {
        diffuse: color,
        emission: Vec3::from(emissive) * strength,
        specular: if mirror { color } else { Vec3::ZERO },
        illumination: if mirror { 3 } else { 2 },
        diffuse_texture: texture.as_ref().map(|t| t.texture.clone()),
        ..Material::default()
    })
}

/// How far outside [0, 1] a factor may be from f32 rounding (an exporter's `1.0000001`), to be
/// clamped into it rather than refused.
const FACTOR_NOISE: f32 = 1e-6;

/// A glTF factor, whose range is [0, 1] (the specification's), within [`FACTOR_NOISE`] of it
/// and clamped into it; else (negative, above 1, not finite: negative or infinite pixels) an
/// error naming it at `at`.
fn unit_factors<const N: usize>(
    path: &Path,
    at: String,
    values: [f32; N],
) -> Result<[f32; N], SceneError> {
    let noise = -FACTOR_NOISE..=1.0 + FACTOR_NOISE;
    let clamped = values.map(|c| {
        if noise.contains(&c) {
            c.clamp(0.0, 1.0)
        } else {
            c
        }
    });
    if is_colour(&clamped) && clamped.iter().all(|&c| c <= 1.0) {
        Ok(clamped)
    } else {
        Err(error(path, at, format!("is {values:?}, not within [0, 1]")))
    }
}

/// `pbrMetallicRoughness.baseColorFactor`'s linear RGB (glTF's default material: white), as
/// [`material`] has checked it.
pub(super) fn base_color(material: &gltf::Material) -> Vec3 {
    let [r, g, b, _] = material.pbr_metallic_roughness().base_color_factor();
    Vec3::new(r, g, b).clamp(Vec3::ZERO, Vec3::ONE)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// By hand: `S` leaves (¼, 0); `R` by a quarter turn makes it (cos·¼ + sin·0, −sin·¼ + cos·0)
    /// = (0, −¼); `T` adds (½, 0): (½, −¼) in glTF's `(u, v)`, stored as (½, 1 − (−¼)) = (½, 5/4).
    #[test]
    fn a_quarter_turn_and_an_offset_move_a_coordinate_as_by_hand() {
        let transform = UvTransform {
            offset: [0.5, 0.0],
            rotation: std::f32::consts::FRAC_PI_2,
            scale: [1.0, 1.0],
        };
        let stored = transform.stored([0.25, 0.0]);
        assert!(
            (stored - Vec2::new(0.5, 1.25)).abs().max_element() < 1e-7,
            "{stored}"
        );
        // Scaling alone: (2·0.25, 1 − 3·0.5).
        let scaled = UvTransform {
            scale: [2.0, 3.0],
            ..UvTransform::IDENTITY
        };
        assert_eq!(scaled.stored([0.25, 0.5]), Vec2::new(0.5, -0.5));
        assert_eq!(
            UvTransform::IDENTITY.stored([0.25, 0.5]),
            Vec2::new(0.25, 0.5)
        );
    }

    #[test]
    fn factors_are_checked_against_zero_to_one_with_f32_noise_clamped() {
        let path = Path::new("m.gltf");
        let ok = |v: [f32; 2]| unit_factors(path, "f".into(), v);
        assert_eq!(ok([1.0 + 5e-7, -5e-7]).unwrap(), [1.0, 0.0]);
        assert_eq!(ok([0.25, 1.0]).unwrap(), [0.25, 1.0]);
        for bad in [
            [1.01, 0.0],
            [-0.01, 0.0],
            [f32::NAN, 0.0],
            [f32::INFINITY, 0.0],
        ] {
            assert!(ok(bad)
                .unwrap_err()
                .to_string()
                .contains("not within [0, 1]"));
        }
    }
}
