//! glTF accessors: their types checked against what they are read as (with KHR_mesh_quantization's
//! integer attributes), their counts against their primitive's, their elements (and sparse
//! substitutions) against their views with checked arithmetic, and read as floats.

use super::error;
use crate::scene::SceneError;
use gltf::accessor::{Item, Iter};
use gltf::json;
use json::accessor::{ComponentType as C, Type as T};
use json::validation::Checked::Valid;
use std::path::Path;

/// The types an accessor may have to be read as one thing: its `type`s, the component types it may
/// have when not `normalized`, and those it may have when `normalized`.
struct Allowed {
    kinds: &'static [T],
    plain: &'static [C],
    normalized: &'static [C],
}

impl Allowed {
    const fn new(kinds: &'static [T], plain: &'static [C], normalized: &'static [C]) -> Allowed {
        Allowed {
            kinds,
            plain,
            normalized,
        }
    }

    /// Whether `accessor` has one of these types.
    fn admits(&self, accessor: &json::Accessor) -> bool {
        let components = if accessor.normalized {
            self.normalized
        } else {
            self.plain
        };
        matches!(&accessor.type_, Valid(t) if self.kinds.contains(t))
            && matches!(&accessor.component_type, Valid(c) if components.contains(&c.0))
    }

    /// These types, for a message.
    fn describe(&self) -> String {
        let names = |c: &[C]| c.iter().map(|c| format!("{c:?}")).collect::<Vec<_>>();
        let mut of = Vec::new();
        if !self.plain.is_empty() {
            of.push(names(self.plain).join(", "));
        }
        if !self.normalized.is_empty() {
            of.push(format!("normalized {}", names(self.normalized).join(", ")));
        }
        format!("{:?} of {}", self.kinds, of.join(" or "))
    }
}

const INTEGERS: &[C] = &[C::I8, C::U8, C::I16, C::U16];
const SIGNED: &[C] = &[C::I8, C::I16];
const FLOAT: &[C] = &[C::F32];
/// `POSITION`: floats, or (KHR_mesh_quantization) bytes or shorts, normalised or not.
const POSITIONS: Allowed = Allowed::new(
    &[T::Vec3],
    &[C::F32, C::I8, C::U8, C::I16, C::U16],
    INTEGERS,
);
/// `NORMAL` (and a morph target's `NORMAL`): floats, or normalised signed bytes or shorts.
const NORMALS: Allowed = Allowed::new(&[T::Vec3], FLOAT, SIGNED);
/// `TEXCOORD_n`: floats, or bytes or shorts, normalised or not.
const TEX_COORDS: Allowed = Allowed::new(
    &[T::Vec2],
    &[C::F32, C::I8, C::U8, C::I16, C::U16],
    INTEGERS,
);
/// A morph target's `POSITION` delta: floats, or signed bytes or shorts, normalised or not.
const POSITION_DELTAS: Allowed = Allowed::new(&[T::Vec3], &[C::F32, C::I8, C::I16], SIGNED);
/// `JOINTS_n`: unsigned bytes or shorts.
const JOINTS: Allowed = Allowed::new(&[T::Vec4], &[C::U8, C::U16], &[]);
/// `WEIGHTS_n`: floats, or normalised unsigned bytes or shorts.
const WEIGHTS: Allowed = Allowed::new(&[T::Vec4], FLOAT, &[C::U8, C::U16]);
/// Indices: unsigned scalars.
const INDICES: Allowed = Allowed::new(&[T::Scalar], &[C::U8, C::U16, C::U32], &[]);
/// Key times, and float vectors of animation (translations, scales) and of skins.
const TIMES: Allowed = Allowed::new(&[T::Scalar], FLOAT, &[]);
const VEC3S: Allowed = Allowed::new(&[T::Vec3], FLOAT, &[]);
const MATRICES: Allowed = Allowed::new(&[T::Mat4], FLOAT, &[]);
/// Rotations and morph target weights: floats, or normalised bytes or shorts.
const ROTATIONS: Allowed = Allowed::new(&[T::Vec4], FLOAT, INTEGERS);
const MORPH_WEIGHTS: Allowed = Allowed::new(&[T::Scalar], FLOAT, INTEGERS);

/// glTF 2.0's own types (without KHR_mesh_quantization) for positions, normals and morph target
/// deltas, and for texture coordinates.
const CORE_VECTORS: Allowed = Allowed::new(&[T::Vec3], FLOAT, &[]);
const CORE_TEX_COORDS: Allowed = Allowed::new(&[T::Vec2], FLOAT, &[C::U8, C::U16]);

/// A warning for each attribute or morph target delta of KHR_mesh_quantization's types in a file
/// that does not declare the extension in `extensionsUsed` (read all the same).
pub(super) fn undeclared_quantization(root: &json::Root) -> Vec<String> {
    use json::mesh::Semantic as S;
    if root
        .extensions_used
        .iter()
        .any(|e| e == "KHR_mesh_quantization")
    {
        return Vec::new();
    }
    let mut warnings = Vec::new();
    let mut check = |index: usize, at: String, core: &Allowed| {
        if !core.admits(&root.accessors[index]) {
            warnings.push(format!(
                "{at}: accessor {index} has KHR_mesh_quantization's types, but the file does \
                 not declare the extension in extensionsUsed; read as the extension says"
            ));
        }
    };
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            let at = format!("meshes[{m}].primitives[{p}]");
            for (semantic, index) in &primitive.attributes {
                let core = match semantic {
                    Valid(S::Positions | S::Normals) => &CORE_VECTORS,
                    Valid(S::TexCoords(_)) => &CORE_TEX_COORDS,
                    _ => continue,
                };
                let name = semantic.to_string();
                check(index.value(), format!("{at}.attributes.{name}"), core);
            }
            for (k, target) in primitive.targets.iter().flatten().enumerate() {
                for (name, index) in [("POSITION", target.positions), ("NORMAL", target.normals)] {
                    if let Some(index) = index {
                        check(
                            index.value(),
                            format!("{at}.targets[{k}].{name}"),
                            &CORE_VECTORS,
                        );
                    }
                }
            }
        }
    }
    warnings
}

/// Checks `accessors[index]`, named at `at`, against `allowed`.
fn check_type(
    path: &Path,
    root: &json::Root,
    index: usize,
    at: &str,
    allowed: &Allowed,
) -> Result<(), SceneError> {
    if allowed.admits(&root.accessors[index]) {
        Ok(())
    } else {
        Err(error(
            path,
            at,
            format!("accessor {index} must be {}", allowed.describe()),
        ))
    }
}

/// What a primitive attribute's accessor may be, by its semantic (`None`: not read, any type).
fn attribute_types(semantic: &json::mesh::Semantic) -> Option<&'static Allowed> {
    use json::mesh::Semantic as S;
    match semantic {
        S::Positions => Some(&POSITIONS),
        S::Normals => Some(&NORMALS),
        S::TexCoords(_) => Some(&TEX_COORDS),
        S::Joints(_) => Some(&JOINTS),
        S::Weights(_) => Some(&WEIGHTS),
        _ => None,
    }
}

/// Checks that the accessors read have the types they are read as (the crate reads bytes as the
/// type it expects, past the data when the file's type is smaller): primitive attributes
/// ([`attribute_types`]), each with as many elements as `POSITION` (glTF 2.0 §3.7.2.1), morph
/// targets' deltas likewise, indices unsigned `SCALAR`s, skins' inverse bind matrices `FLOAT MAT4`
/// (one per joint at least), key times `FLOAT SCALAR`s, translations and scales `FLOAT VEC3`,
/// rotations `VEC4`, and morph target weights scalars, one per target and key (three with
/// CUBICSPLINE's tangents).
pub(super) fn check_accessor_types(path: &Path, root: &json::Root) -> Result<(), SceneError> {
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            check_primitive(
                path,
                root,
                &format!("meshes[{m}].primitives[{p}]"),
                primitive,
            )?;
        }
    }
    for (s, skin) in root.skins.iter().enumerate() {
        if let Some(matrices) = skin.inverse_bind_matrices {
            let at = format!("skins[{s}].inverseBindMatrices");
            check_type(path, root, matrices.value(), &at, &MATRICES)?;
            let count = root.accessors[matrices.value()].count.0;
            if count < skin.joints.len() as u64 {
                return Err(error(
                    path,
                    at,
                    format!("has {count} matrices for {} joints", skin.joints.len()),
                ));
            }
        }
    }
    for (a, animation) in root.animations.iter().enumerate() {
        for (c, channel) in animation.channels.iter().enumerate() {
            check_channel(
                path,
                root,
                &format!("animations[{a}].channels[{c}]"),
                animation,
                channel,
            )?;
        }
    }
    Ok(())
}

/// Checks a primitive's attributes, indices and morph targets ([`check_accessor_types`]).
fn check_primitive(
    path: &Path,
    root: &json::Root,
    at: &str,
    primitive: &json::mesh::Primitive,
) -> Result<(), SceneError> {
    let positions = primitive
        .attributes
        .get(&Valid(json::mesh::Semantic::Positions))
        .map(|a| root.accessors[a.value()].count.0);
    let same_count = |index: usize, at: &str| match positions {
        Some(expected) if root.accessors[index].count.0 != expected => Err(error(
            path,
            at,
            format!(
                "accessor {index} has {} elements, but POSITION has {expected} (every attribute \
                 of a primitive has as many)",
                root.accessors[index].count.0
            ),
        )),
        _ => Ok(()),
    };
    for (semantic, index) in &primitive.attributes {
        let at = format!("{at}.attributes.{}", semantic.to_string());
        if let Some(allowed) = match semantic {
            Valid(semantic) => attribute_types(semantic),
            json::validation::Checked::Invalid => None,
        } {
            check_type(path, root, index.value(), &at, allowed)?;
        }
        same_count(index.value(), &at)?;
    }
    if let Some(indices) = &primitive.indices {
        check_type(
            path,
            root,
            indices.value(),
            &format!("{at}.indices"),
            &INDICES,
        )?;
    }
    for (k, target) in primitive.targets.iter().flatten().enumerate() {
        let deltas = [
            ("POSITION", target.positions, &POSITION_DELTAS),
            ("NORMAL", target.normals, &NORMALS),
        ];
        for (name, index, allowed) in deltas {
            let Some(index) = index else { continue };
            let at = format!("{at}.targets[{k}].{name}");
            check_type(path, root, index.value(), &at, allowed)?;
            same_count(index.value(), &at)?;
        }
        if let Some(tangents) = target.tangents {
            same_count(tangents.value(), &format!("{at}.targets[{k}].TANGENT"))?;
        }
    }
    Ok(())
}

/// Checks a channel's key times and values ([`check_accessor_types`]).
fn check_channel(
    path: &Path,
    root: &json::Root,
    at: &str,
    animation: &json::Animation,
    channel: &json::animation::Channel,
) -> Result<(), SceneError> {
    use json::animation::{Interpolation, Property};
    let sampler = &animation.samplers[channel.sampler.value()];
    let input = sampler.input.value();
    check_type(path, root, input, &format!("{at}.sampler.input"), &TIMES)?;
    let (output, output_at) = (sampler.output.value(), format!("{at}.sampler.output"));
    match &channel.target.path {
        Valid(Property::Translation | Property::Scale) => {
            check_type(path, root, output, &output_at, &VEC3S)
        }
        Valid(Property::Rotation) => check_type(path, root, output, &output_at, &ROTATIONS),
        Valid(Property::MorphTargetWeights) => {
            check_type(path, root, output, &output_at, &MORPH_WEIGHTS)?;
            let node = channel.target.node.value();
            let targets = (root.nodes[node].mesh)
                .and_then(|m| root.meshes[m.value()].primitives.first())
                .map_or(0, |p| p.targets.as_ref().map_or(0, Vec::len) as u64);
            if targets == 0 {
                return Err(error(
                    path,
                    format!("{at}.target.node"),
                    format!("animates the morph target weights of node {node}, whose mesh has no morph targets"),
                ));
            }
            let per_key = match sampler.interpolation {
                Valid(Interpolation::CubicSpline) => 3,
                _ => 1,
            };
            let keys = root.accessors[input].count.0;
            let expected = keys.checked_mul(targets * per_key);
            let count = root.accessors[output].count.0;
            if expected != Some(count) {
                return Err(error(
                    path,
                    output_at,
                    format!(
                        "has {count} weights; {keys} keys of {targets} morph targets take {}",
                        keys as u128 * u128::from(targets * per_key)
                    ),
                ));
            }
            Ok(())
        }
        _ => Ok(()),
    }
}

/// Checks that the accessors have the types they are read as, and that every accessor's elements,
/// and its sparse indices and values, lie inside their views, with byte arithmetic that cannot
/// wrap (the crate's would, and return no data or read past them; [`super::buffers::buffers`]
/// checks that every view lies inside its buffer); a sparse accessor's indices must be strictly
/// increasing and below its count (glTF 2.0 §3.6.2.3), as the crate's reader assumes.
pub(super) fn check_accessors(
    path: &Path,
    root: &json::Root,
    buffers: &[Vec<u8>],
) -> Result<(), SceneError> {
    check_accessor_types(path, root)?;
    for (a, accessor) in root.accessors.iter().enumerate() {
        let at = format!("accessors[{a}]");
        let (Valid(kind), Valid(component)) = (&accessor.type_, &accessor.component_type) else {
            return Err(error(path, at, "an unknown type or component type"));
        };
        let count = accessor.count.0;
        if count == 0 {
            return Err(error(
                path,
                format!("{at}.count"),
                "is 0; an accessor has at least one element",
            ));
        }
        let element = (kind.multiplicity() * component.0.size()) as u64;
        if let Some(view) = accessor.buffer_view {
            let offset = accessor.byte_offset.map_or(0, |o| o.0);
            check_elements(path, root, &at, view.value(), offset, count, element)?;
        }
        if let Some(sparse) = &accessor.sparse {
            check_sparse(
                path,
                root,
                buffers,
                &format!("{at}.sparse"),
                sparse,
                count,
                element,
            )?;
        }
    }
    Ok(())
}

/// Checks that `count` elements of `element` bytes from `offset` lie inside `bufferViews[view]`
/// (at its `byteStride`, which must be at least `element`, or packed): the last one ends at
/// `offset + stride (count − 1) + element`, computed without wrapping.
fn check_elements(
    path: &Path,
    root: &json::Root,
    at: &str,
    view: usize,
    offset: u64,
    count: u64,
    element: u64,
) -> Result<(), SceneError> {
    let length = root.buffer_views[view].byte_length.0;
    let stride = element_stride(root, view, element);
    if stride < element {
        return Err(error(
            path,
            format!("bufferViews[{view}].byteStride"),
            format!("is {stride}, less than the {element} bytes of the elements of {at}"),
        ));
    }
    let end = (count.checked_sub(1))
        .and_then(|last| last.checked_mul(stride))
        .and_then(|bytes| bytes.checked_add(offset))
        .and_then(|bytes| bytes.checked_add(element));
    match end {
        Some(end) if end <= length => Ok(()),
        _ => Err(error(
            path,
            at,
            format!(
                "its {count} elements of {element} bytes from byte {offset} do not fit in buffer \
                 view {view}, which has {length} bytes"
            ),
        )),
    }
}

/// The distance between elements of `element` bytes in `bufferViews[view]`, as the crate reads
/// them: its `byteStride`, else packed.
fn element_stride(root: &json::Root, view: usize, element: u64) -> u64 {
    root.buffer_views[view]
        .byte_stride
        .map_or(element, |s| s.0 as u64)
}

/// Checks a sparse accessor's substitutions ([`check_accessors`]): at least one and at most
/// `count`, their indices (unsigned bytes, shorts or ints) and values inside their views, and the
/// indices strictly increasing and below `count`.
fn check_sparse(
    path: &Path,
    root: &json::Root,
    buffers: &[Vec<u8>],
    at: &str,
    sparse: &json::accessor::sparse::Sparse,
    count: u64,
    element: u64,
) -> Result<(), SceneError> {
    let substituted = sparse.count.0;
    if substituted == 0 || substituted > count {
        return Err(error(
            path,
            format!("{at}.count"),
            format!("is {substituted}; it must be from 1 to the accessor's count, {count}"),
        ));
    }
    let Valid(index_type) = &sparse.indices.component_type else {
        return Err(error(
            path,
            format!("{at}.indices.componentType"),
            "not an index type",
        ));
    };
    let index_size = index_type.0.size() as u64;
    let indices = (
        sparse.indices.buffer_view.value(),
        sparse.indices.byte_offset.0,
    );
    let values = (
        sparse.values.buffer_view.value(),
        sparse.values.byte_offset.0,
    );
    let indices_at = format!("{at}.indices");
    check_elements(
        path,
        root,
        &indices_at,
        indices.0,
        indices.1,
        substituted,
        index_size,
    )?;
    check_elements(
        path,
        root,
        &format!("{at}.values"),
        values.0,
        values.1,
        substituted,
        element,
    )?;
    let view = &root.buffer_views[indices.0];
    let start = view.byte_offset.map_or(0, |o| o.0) + indices.1;
    let stride = element_stride(root, indices.0, index_size);
    let bytes = &buffers[view.buffer.value()];
    let mut previous: Option<u64> = None;
    for k in 0..substituted {
        // In range: the view lies in its buffer, and the indices in the view (checked above).
        let at_byte = (start + k * stride) as usize;
        let index = bytes[at_byte..at_byte + index_size as usize]
            .iter()
            .rev()
            .fold(0u64, |n, &b| n << 8 | u64::from(b));
        if index >= count || previous.is_some_and(|p| index <= p) {
            return Err(error(
                path,
                indices_at,
                format!(
                    "index {k} is {index}; sparse indices must be strictly increasing and below \
                     the accessor's count, {count}"
                ),
            ));
        }
        previous = Some(index);
    }
    Ok(())
}

/// `accessor`'s elements of `N` components as floats, sparse substitutions applied (by the crate's
/// reader, once [`check_accessors`] has checked them), and zeros where it has no buffer view
/// (glTF 2.0 §3.6.2.3). Integer components (KHR_mesh_quantization) are dequantised as glTF 2.0
/// §3.11 says: a normalised one by [`dequantised`], another as the integer it is.
pub(super) fn read_floats<'a, const N: usize>(
    accessor: &gltf::Accessor<'a>,
    buffers: &'a [Vec<u8>],
) -> Vec<[f32; N]>
where
    [f32; N]: Item,
    [i8; N]: Item,
    [u8; N]: Item,
    [i16; N]: Item,
    [u16; N]: Item,
{
    fn read<'a, C: Item + Copy + Into<f32>, const N: usize>(
        accessor: &gltf::Accessor<'a>,
        buffers: &'a [Vec<u8>],
        scale: f32,
    ) -> Vec<[f32; N]>
    where
        [C; N]: Item,
    {
        let get = |b: gltf::Buffer<'a>| buffers.get(b.index()).map(Vec::as_slice);
        let normalized = accessor.normalized();
        let float = |c: C| dequantised(c.into(), scale, normalized);
        match Iter::<[C; N]>::new(accessor.clone(), get) {
            Some(elements) => elements.map(|e| e.map(float)).collect(),
            None => vec![[0.0; N]; accessor.count()],
        }
    }
    match accessor.data_type() {
        C::I8 => read::<i8, N>(accessor, buffers, 127.0),
        C::U8 => read::<u8, N>(accessor, buffers, 255.0),
        C::I16 => read::<i16, N>(accessor, buffers, 32767.0),
        C::U16 => read::<u16, N>(accessor, buffers, 65535.0),
        // Checked: attributes are floats or the integers above.
        _ => read::<f32, N>(accessor, buffers, 1.0),
    }
}

/// An integer component `c` as a float: normalised, `max(c / scale, −1)` with `scale` its type's
/// largest value (127, 255, 32767, 65535: glTF 2.0 §3.11, "Animations"), else `c`.
fn dequantised(c: f32, scale: f32, normalized: bool) -> f32 {
    if normalized {
        (c / scale).max(-1.0)
    } else {
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantized_attributes_are_warned_about_unless_the_extension_is_declared() {
        let root = |used: &str| -> json::Root {
            serde_json::from_value(serde_json::json!({
                "asset": {"version": "2.0"},
                "extensionsUsed": [used],
                "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}}]}],
                "accessors": [
                    {"componentType": 5123, "count": 3, "type": "VEC3"},
                    {"componentType": 5123, "normalized": true, "count": 3, "type": "VEC2"}
                ]
            }))
            .unwrap()
        };
        let warnings = undeclared_quantization(&root("KHR_lights_punctual"));
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        assert!(warnings[0].starts_with("meshes[0].primitives[0].attributes.POSITION: accessor 0"));
        assert!(undeclared_quantization(&root("KHR_mesh_quantization")).is_empty());
    }

    #[test]
    fn normalised_integers_dequantise_as_the_specification_says() {
        assert_eq!(dequantised(-128.0, 127.0, true), -1.0);
        assert_eq!(dequantised(-127.0, 127.0, true), -1.0);
        assert_eq!(dequantised(127.0, 127.0, true), 1.0);
        assert_eq!(dequantised(65535.0, 65535.0, true), 1.0);
        assert_eq!(dequantised(-32768.0, 32767.0, true), -1.0);
        assert_eq!(dequantised(16384.0, 32767.0, true), 16384.0 / 32767.0);
        assert_eq!(dequantised(-5.0, 127.0, false), -5.0);
    }
}
