//! glTF materials and textures: base colours, their textures and samplers, emission and mirrors.

use super::buffers::{uri_source, view_range, Source, UriBase};
use super::error;
use crate::scene::material::{Texture, Wrap};
use crate::scene::{InputFile, LoadBudget, Material, SceneError};
use glam::Vec3;
use gltf::json;
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

/// A material's base colour texture, wrapped by its texture's sampler, and the `TEXCOORD_n` set
/// it is read at.
#[derive(Clone)]
pub(super) struct BaseColorTexture {
    pub(super) texture: Arc<Texture>,
    pub(super) uv_set: u32,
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
        out.push(Some(BaseColorTexture {
            texture,
            uv_set: info.tex_coord,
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
/// diffuse colour, `emissiveFactor` the emission, and a metallic (≥ 0.9), smooth (roughness ≤ 0.1)
/// surface a mirror whose reflectance is its base colour factor's mean.
pub(super) fn material(source: &gltf::Material, texture: &Option<BaseColorTexture>) -> Material {
    let pbr = source.pbr_metallic_roughness();
    let color = base_color(source);
    let mirror = pbr.metallic_factor() >= 0.9 && pbr.roughness_factor() <= 0.1;
    Material {
        diffuse: color,
        emission: Vec3::from(source.emissive_factor()),
        specular: if mirror { color } else { Vec3::ZERO },
        illumination: if mirror { 3 } else { 2 },
        diffuse_texture: texture.as_ref().map(|t| t.texture.clone()),
        ..Material::default()
    }
}

/// `pbrMetallicRoughness.baseColorFactor`'s linear RGB (glTF's default material: white).
pub(super) fn base_color(material: &gltf::Material) -> Vec3 {
    let [r, g, b, _] = material.pbr_metallic_roughness().base_color_factor();
    Vec3::new(r, g, b)
}
