//! glTF accessors: their types checked against what they are read as, and their elements
//! against their views.

use super::error;
use crate::scene::SceneError;
use gltf::json;
use std::path::Path;

/// Checks that the accessors read have the types the crate reads them as (it reads bytes as
/// the type it expects, past the data when the file's type is smaller): positions and normals
/// `FLOAT VEC3`, texture coordinates `VEC2` of floats or normalised unsigned bytes or shorts,
/// indices unsigned `SCALAR`s, key times `FLOAT SCALAR`, translations `FLOAT VEC3`,
/// rotations `VEC4`.
pub(super) fn check_accessor_types(path: &Path, root: &json::Root) -> Result<(), SceneError> {
    use json::accessor::{ComponentType as C, Type as T};
    use json::validation::Checked::Valid;
    let check = |index: usize, at: String, kinds: &[T], components: &[C]| {
        let accessor = &root.accessors[index];
        let ok = matches!(&accessor.type_, Valid(t) if kinds.contains(t))
            && matches!(&accessor.component_type, Valid(c) if components.contains(&c.0));
        if accessor.sparse.is_some() {
            return Err(error(
                path,
                at,
                format!("accessor {index} is sparse, which is not read"),
            ));
        }
        if ok {
            Ok(())
        } else {
            Err(error(
                path,
                at,
                format!("accessor {index} must be {kinds:?} of {components:?}"),
            ))
        }
    };
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            let at = format!("meshes[{m}].primitives[{p}]");
            for (semantic, index) in &primitive.attributes {
                let (kinds, components): (&[T], &[C]) = match semantic {
                    Valid(json::mesh::Semantic::Positions | json::mesh::Semantic::Normals) => {
                        (&[T::Vec3], &[C::F32])
                    }
                    Valid(json::mesh::Semantic::TexCoords(_)) => {
                        (&[T::Vec2], &[C::F32, C::U8, C::U16])
                    }
                    _ => continue,
                };
                check(index.value(), format!("{at}.attributes"), kinds, components)?;
            }
            if let Some(indices) = &primitive.indices {
                check(
                    indices.value(),
                    format!("{at}.indices"),
                    &[T::Scalar],
                    &[C::U8, C::U16, C::U32],
                )?;
            }
        }
    }
    for (a, animation) in root.animations.iter().enumerate() {
        for (c, channel) in animation.channels.iter().enumerate() {
            let at = format!("animations[{a}].channels[{c}]");
            let sampler = &animation.samplers[channel.sampler.value()];
            check(
                sampler.input.value(),
                format!("{at}.sampler.input"),
                &[T::Scalar],
                &[C::F32],
            )?;
            let output = (sampler.output.value(), format!("{at}.sampler.output"));
            match &channel.target.path {
                Valid(json::animation::Property::Translation) => {
                    check(output.0, output.1, &[T::Vec3], &[C::F32])?
                }
                Valid(json::animation::Property::Rotation) => check(
                    output.0,
                    output.1,
                    &[T::Vec4],
                    &[C::F32, C::I8, C::U8, C::I16, C::U16],
                )?,
                _ => {}
            }
        }
    }
    Ok(())
}

/// Checks that the accessors have the types they are read as, and that every accessor's elements
/// lie inside its view (the crate would return no data, or read past them; [`buffers`] checks
/// that every view lies inside its buffer).
pub(super) fn check_accessors(path: &Path, root: &json::Root) -> Result<(), SceneError> {
    check_accessor_types(path, root)?;
    for (a, accessor) in root.accessors.iter().enumerate() {
        let Some(view_index) = &accessor.buffer_view else {
            continue;
        };
        let view = &root.buffer_views[view_index.value()];
        let (json::validation::Checked::Valid(kind), json::validation::Checked::Valid(component)) =
            (&accessor.type_, &accessor.component_type)
        else {
            return Err(error(
                path,
                format!("accessors[{a}]"),
                "an unknown type or component type",
            ));
        };
        let element = (kind.multiplicity() * component.0.size()) as u64;
        let stride = view.byte_stride.map_or(element, |s| s.0 as u64);
        let count = accessor.count.0;
        let start = accessor.byte_offset.map_or(0, |o| o.0);
        let end = match count.checked_sub(1) {
            None => start,
            Some(last) => (last.saturating_mul(stride))
                .saturating_add(start)
                .saturating_add(element),
        };
        if end > view.byte_length.0 {
            return Err(error(
                path,
                format!("accessors[{a}]"),
                format!(
                    "its {count} elements run to byte {end} of buffer view {}, which has {} bytes",
                    view_index.value(),
                    view.byte_length.0
                ),
            ));
        }
    }
    Ok(())
}
