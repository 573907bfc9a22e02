//! The glTF document: the JSON and GLB chunks parsed, every index the crate would follow checked,
//! and the extensions used.

use super::error;
use crate::scene::SceneError;
use gltf::json;
use std::path::Path;

/// The JSON document and the GLB binary chunk, if any.
pub(super) fn parse(
    path: &Path,
    bytes: &[u8],
) -> Result<(json::Root, Option<Vec<u8>>), SceneError> {
    let (text, blob) = if bytes.starts_with(b"glTF") {
        let glb = gltf::Glb::from_slice(bytes)
            .map_err(|e| error(path, "file", format!("not a valid GLB file: {e}")))?;
        (glb.json.into_owned(), glb.bin.map(|b| b.into_owned()))
    } else {
        (bytes.to_vec(), None)
    };
    let root: json::Root =
        serde_json::from_slice(crate::scene::without_bom(&text)).map_err(|e| {
            error(
                path,
                format!("line {}, column {}", e.line(), e.column()),
                format!("not glTF JSON: {e}"),
            )
        })?;
    Ok((root, blob))
}

/// Checks the file's version ([`check_version`]) and every index the crate would follow without
/// checking (it panics on some): the attributes', indices' and morph targets' accessors, the
/// accessors' (and their sparse parts') buffer views, the views' buffers, the skins' matrices and
/// joints, the nodes' meshes, skins, cameras and children, and the scenes' nodes.
pub(super) fn check_indices(path: &Path, root: &json::Root) -> Result<(), SceneError> {
    check_version(path, &root.asset)?;
    let in_range = |what: &str, index: usize, len: usize, at: String| {
        if index < len {
            Ok(())
        } else {
            Err(error(
                path,
                at,
                format!("{what} {index} does not exist (the file has {len})"),
            ))
        }
    };
    let accessors = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            let at = format!("meshes[{m}].primitives[{p}]");
            for (semantic, index) in &primitive.attributes {
                let name = match semantic {
                    json::validation::Checked::Valid(s) => format!("{s:?}"),
                    json::validation::Checked::Invalid => "an unknown attribute".into(),
                };
                in_range(
                    "accessor",
                    index.value(),
                    accessors,
                    format!("{at}.attributes.{name}"),
                )?;
            }
            if let Some(indices) = &primitive.indices {
                in_range(
                    "accessor",
                    indices.value(),
                    accessors,
                    format!("{at}.indices"),
                )?;
            }
            for (k, target) in primitive.targets.iter().flatten().enumerate() {
                let deltas = [
                    ("POSITION", target.positions),
                    ("NORMAL", target.normals),
                    ("TANGENT", target.tangents),
                ];
                for (name, index) in deltas {
                    if let Some(index) = index {
                        let at = format!("{at}.targets[{k}].{name}");
                        in_range("accessor", index.value(), accessors, at)?;
                    }
                }
            }
            if let Some(material) = &primitive.material {
                in_range(
                    "material",
                    material.value(),
                    root.materials.len(),
                    format!("{at}.material"),
                )?;
            }
        }
    }
    for (m, material) in root.materials.iter().enumerate() {
        if let Some(info) = &material.pbr_metallic_roughness.base_color_texture {
            let at = format!("materials[{m}].pbrMetallicRoughness.baseColorTexture.index");
            in_range("texture", info.index.value(), root.textures.len(), at)?;
        }
    }
    for (t, texture) in root.textures.iter().enumerate() {
        let at = |key: &str| format!("textures[{t}].{key}");
        in_range(
            "image",
            texture.source.value(),
            root.images.len(),
            at("source"),
        )?;
        if let Some(sampler) = &texture.sampler {
            in_range(
                "sampler",
                sampler.value(),
                root.samplers.len(),
                at("sampler"),
            )?;
        }
    }
    for (i, image) in root.images.iter().enumerate() {
        if let Some(view) = &image.buffer_view {
            in_range(
                "buffer view",
                view.value(),
                root.buffer_views.len(),
                format!("images[{i}].bufferView"),
            )?;
        }
    }
    for (a, accessor) in root.accessors.iter().enumerate() {
        if let Some(view) = &accessor.buffer_view {
            in_range(
                "buffer view",
                view.value(),
                root.buffer_views.len(),
                format!("accessors[{a}].bufferView"),
            )?;
        }
        if let Some(sparse) = &accessor.sparse {
            let views = [
                ("indices", sparse.indices.buffer_view),
                ("values", sparse.values.buffer_view),
            ];
            for (part, view) in views {
                let at = format!("accessors[{a}].sparse.{part}.bufferView");
                in_range("buffer view", view.value(), root.buffer_views.len(), at)?;
            }
        }
    }
    for (s, skin) in root.skins.iter().enumerate() {
        let at = |key: &str| format!("skins[{s}].{key}");
        if let Some(matrices) = &skin.inverse_bind_matrices {
            in_range(
                "accessor",
                matrices.value(),
                accessors,
                at("inverseBindMatrices"),
            )?;
        }
        for (j, joint) in skin.joints.iter().enumerate() {
            in_range(
                "node",
                joint.value(),
                root.nodes.len(),
                at(&format!("joints[{j}]")),
            )?;
        }
        if let Some(skeleton) = &skin.skeleton {
            in_range("node", skeleton.value(), root.nodes.len(), at("skeleton"))?;
        }
    }
    for (v, view) in root.buffer_views.iter().enumerate() {
        in_range(
            "buffer",
            view.buffer.value(),
            root.buffers.len(),
            format!("bufferViews[{v}].buffer"),
        )?;
    }
    for (n, node) in root.nodes.iter().enumerate() {
        let at = |key: &str| format!("nodes[{n}].{key}");
        if let Some(mesh) = &node.mesh {
            in_range("mesh", mesh.value(), root.meshes.len(), at("mesh"))?;
        }
        if let Some(skin) = &node.skin {
            in_range("skin", skin.value(), root.skins.len(), at("skin"))?;
        }
        if let Some(camera) = &node.camera {
            in_range("camera", camera.value(), root.cameras.len(), at("camera"))?;
        }
        for child in node.children.iter().flatten() {
            in_range("node", child.value(), root.nodes.len(), at("children"))?;
        }
    }
    for (s, scene) in root.scenes.iter().enumerate() {
        for node in &scene.nodes {
            in_range(
                "node",
                node.value(),
                root.nodes.len(),
                format!("scenes[{s}].nodes"),
            )?;
        }
    }
    if let Some(scene) = &root.scene {
        in_range("scene", scene.value(), root.scenes.len(), "scene".into())?;
    }
    for (a, animation) in root.animations.iter().enumerate() {
        for (c, channel) in animation.channels.iter().enumerate() {
            let at = format!("animations[{a}].channels[{c}]");
            let samplers = animation.samplers.len();
            in_range(
                "sampler",
                channel.sampler.value(),
                samplers,
                format!("{at}.sampler"),
            )?;
            in_range(
                "node",
                channel.target.node.value(),
                root.nodes.len(),
                format!("{at}.target.node"),
            )?;
        }
        for (k, sampler) in animation.samplers.iter().enumerate() {
            let at = format!("animations[{a}].samplers[{k}]");
            in_range(
                "accessor",
                sampler.input.value(),
                accessors,
                format!("{at}.input"),
            )?;
            in_range(
                "accessor",
                sampler.output.value(),
                accessors,
                format!("{at}.output"),
            )?;
        }
    }
    for (k, required) in root.extensions_required.iter().enumerate() {
        if !SUPPORTED_EXTENSIONS.contains(&required.as_str()) {
            return Err(error(
                path,
                format!("extensionsRequired[{k}]"),
                format!("the file requires the extension {required}, which quatrace does not read"),
            ));
        }
    }
    Ok(())
}

/// Checks that `asset.version` is 2.x and `asset.minVersion`, if given, at most 2.0: a file of
/// another major version, or needing a later minor one, is not a glTF 2.0 file quatrace reads.
fn check_version(path: &Path, asset: &json::Asset) -> Result<(), SceneError> {
    let parsed = |text: &str| {
        let (major, minor) = text.split_once('.')?;
        Some((major.parse::<u32>().ok()?, minor.parse::<u32>().ok()?))
    };
    match parsed(&asset.version) {
        Some((2, _)) => {}
        _ => {
            return Err(error(
                path,
                "asset.version",
                format!("is \"{}\"; quatrace reads glTF 2.x files", asset.version),
            ))
        }
    }
    match asset.min_version.as_deref().map(|v| (v, parsed(v))) {
        Some((_, Some((2, 0)))) | None => Ok(()),
        Some((text, _)) => Err(error(
            path,
            "asset.minVersion",
            format!("is \"{text}\"; quatrace reads glTF 2.0"),
        )),
    }
}

/// Extensions read.
pub(super) const SUPPORTED_EXTENSIONS: &[&str] = &[
    "KHR_lights_punctual",
    "KHR_mesh_quantization",
    "EXT_meshopt_compression",
    "KHR_draco_mesh_compression",
    "KHR_texture_transform",
    "KHR_materials_emissive_strength",
];

/// A warning for each optional extension the file uses that quatrace does not read.
pub(super) fn unknown_extensions(root: &json::Root) -> Vec<String> {
    (root.extensions_used.iter())
        .filter(|e| !SUPPORTED_EXTENSIONS.contains(&e.as_str()))
        .map(|e| format!("extensionsUsed: the optional extension {e} is not read; the scene renders without it"))
        .collect()
}
