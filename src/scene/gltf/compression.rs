//! Compressed glTF geometry, decoded into ordinary buffers, views and accessors of the document
//! before anything else reads it, so that the rest of the loader (and its checks) reads it as if
//! the file held it uncompressed: `EXT_meshopt_compression` buffer views (by meshoptimizer-rs's
//! checked codec: modes ATTRIBUTES, TRIANGLES and INDICES, filters NONE, OCTAHEDRAL, QUATERNION
//! and EXPONENTIAL) and `KHR_draco_mesh_compression` primitives (by draco-core: EdgeBreaker,
//! standard and valence, and sequential connectivity; quantized and octahedral attributes).
//! What a decode produces is reserved from the load budget before it is decoded. A meshopt view
//! whose buffer holds its uncompressed data (a fallback given a `uri`) is read from it as it is.

use super::buffers::{buffers, check_views, named_views, view_range, Buffers, UriBase};
use super::error;
use crate::scene::{InputFile, LoadBudget, SceneError};
use gltf::json;
use gltf::json::validation::{Checked, USize64};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

/// The buffer-view extension of compressed vertex and index data.
pub(super) const MESHOPT: &str = "EXT_meshopt_compression";
/// The primitive extension of Draco-compressed geometry.
pub(super) const DRACO: &str = "KHR_draco_mesh_compression";

/// A buffer holding no bytes of its own, only given in a GLB or a `data:` URI: its place, which
/// the decoded meshopt views fill, is read as an empty buffer and made once they are decoded.
const EMPTY_BUFFER: &str = "data:application/octet-stream;base64,";

/// The file's buffers ([`buffers`]) with their compressed geometry decoded: each meshopt view's
/// bytes decoded into its place in its fallback buffer (which holds none of its own), and each
/// Draco primitive's attributes and indices pointed at accessors over a new buffer of its decoded
/// values.
pub(super) fn decompressed_buffers(
    path: &Path,
    root: &mut json::Root,
    base: &UriBase,
    blob: Option<Vec<u8>>,
    inputs: &mut Vec<InputFile>,
    budget: &mut LoadBudget,
) -> Result<Buffers, SceneError> {
    let fallbacks = empty_fallbacks(root);
    let compressed = point_views_at_their_streams(path, root, &fallbacks)?;
    // The Draco streams' views checked to exist before reading the buffers names them.
    draco_primitives(path, root)?;
    let mut out = buffers(path, root, base, blob, inputs, budget)?;
    decode_meshopt(path, root, &mut out, &fallbacks, compressed, budget)?;
    decode_draco(path, root, &mut out, budget)?;
    Ok(out)
}

/// `bufferViews[v].extensions.EXT_meshopt_compression`, as the extension's specification gives it.
#[derive(Clone, Debug, Deserialize)]
#[serde(rename_all = "camelCase")]
struct MeshoptView {
    buffer: usize,
    #[serde(default)]
    byte_offset: u64,
    byte_length: u64,
    byte_stride: usize,
    count: usize,
    mode: String,
    #[serde(default = "no_filter")]
    filter: String,
}

fn no_filter() -> String {
    "NONE".into()
}

/// A compressed view: its index, the view as the file gives it (where its decoded bytes go) and
/// its extension (where its stream is).
struct Compressed {
    view: usize,
    parent: json::buffer::View,
    stream: MeshoptView,
}

/// The meshopt fallback buffers that hold no bytes (no `uri`), with their `byteLength`: each is
/// made an empty buffer to read ([`EMPTY_BUFFER`]) until its views are decoded.
fn empty_fallbacks(root: &mut json::Root) -> Vec<(usize, u64)> {
    let mut fallbacks = Vec::new();
    for (b, buffer) in root.buffers.iter_mut().enumerate() {
        let flag = (buffer.extensions.as_ref())
            .and_then(|e| e.others.get(MESHOPT))
            .and_then(|e| e.get("fallback"))
            .and_then(serde_json::Value::as_bool);
        if flag == Some(true) && buffer.uri.is_none() {
            fallbacks.push((b, buffer.byte_length.0));
            buffer.uri = Some(EMPTY_BUFFER.into());
            buffer.byte_length = USize64(0);
        }
    }
    fallbacks
}

/// The compressed views of the empty fallback buffers, each pointed (until it is decoded) at its
/// stream, so that reading the buffers reads the streams the accessors' views need.
fn point_views_at_their_streams(
    path: &Path,
    root: &mut json::Root,
    fallbacks: &[(usize, u64)],
) -> Result<Vec<Compressed>, SceneError> {
    let mut compressed = Vec::new();
    let buffers = root.buffers.len();
    for (v, view) in root.buffer_views.iter_mut().enumerate() {
        let at = format!("bufferViews[{v}].extensions.{MESHOPT}");
        let extension = (view.extensions.as_ref()).and_then(|e| e.others.get(MESHOPT));
        let in_fallback = fallbacks.iter().any(|&(b, _)| b == view.buffer.value());
        let Some(extension) = extension.filter(|_| in_fallback) else {
            if in_fallback {
                return Err(error(
                    path,
                    format!("bufferViews[{v}]"),
                    format!(
                        "lies in buffer {}, a {MESHOPT} fallback that holds no data, but is not \
                         compressed",
                        view.buffer.value()
                    ),
                ));
            }
            continue;
        };
        let stream: MeshoptView = serde_json::from_value(extension.clone())
            .map_err(|e| error(path, &at, format!("not a valid {MESHOPT} object: {e}")))?;
        if stream.buffer >= buffers || fallbacks.iter().any(|&(b, _)| b == stream.buffer) {
            return Err(error(
                path,
                format!("{at}.buffer"),
                format!(
                    "buffer {} does not exist or holds no data (the file has {buffers})",
                    stream.buffer
                ),
            ));
        }
        compressed.push(Compressed {
            view: v,
            parent: view.clone(),
            stream: stream.clone(),
        });
        view.buffer = json::Index::new(stream.buffer as u32);
        view.byte_offset = Some(USize64(stream.byte_offset));
        view.byte_length = USize64(stream.byte_length);
        view.byte_stride = None;
    }
    Ok(compressed)
}

/// Makes each empty fallback buffer (reserved first, naming its `byteLength`) and decodes into it
/// the compressed views an accessor names, each view given back its own place.
fn decode_meshopt(
    path: &Path,
    root: &mut json::Root,
    out: &mut Buffers,
    fallbacks: &[(usize, u64)],
    compressed: Vec<Compressed>,
    budget: &mut LoadBudget,
) -> Result<(), SceneError> {
    let named = named_views(root);
    for &(b, length) in fallbacks {
        let what = format!("the {MESHOPT} views decoded into it");
        budget.reserve(path, format!("buffers[{b}].byteLength"), &what, length)?;
        out.read += length;
        out.bytes[b] = vec![0; length as usize];
        root.buffers[b].byte_length = USize64(length);
        root.buffers[b].uri = None;
    }
    for Compressed {
        view: v,
        parent,
        stream,
    } in compressed
    {
        let source = view_range(&root.buffer_views[v]);
        let target = parent.buffer.value();
        root.buffer_views[v] = parent;
        check_views(path, root, &[v], out.bytes[target].len() as u64)?;
        if !named[v] {
            continue;
        }
        let mut decoded = std::mem::take(&mut out.bytes[target]);
        let place = view_range(&root.buffer_views[v]);
        let at = format!("bufferViews[{v}].extensions.{MESHOPT}");
        let result = stream_bytes(path, &at, &out.bytes[stream.buffer], source).and_then(|bytes| {
            let place = &mut decoded[place.start as usize..place.end as usize];
            decode_view(path, v, &root.buffer_views[v], &stream, bytes, place)
        });
        out.bytes[target] = decoded;
        result?;
    }
    Ok(())
}

/// The bytes of a compressed stream, `range` of its buffer's `bytes` (read, and checked to lie
/// in its buffer, with the views that name them).
fn stream_bytes<'a>(
    path: &Path,
    at: &str,
    bytes: &'a [u8],
    range: std::ops::Range<u64>,
) -> Result<&'a [u8], SceneError> {
    (bytes.get(range.start as usize..range.end as usize)).ok_or_else(|| {
        error(
            path,
            at,
            "its stream lies outside the bytes read of its buffer",
        )
    })
}

/// Decodes view `v`'s `stream` (`source`) into `target`, its place in its buffer, after checking
/// its mode, filter, count and stride, and that the view is as long as they make it.
fn decode_view(
    path: &Path,
    v: usize,
    view: &json::buffer::View,
    stream: &MeshoptView,
    source: &[u8],
    target: &mut [u8],
) -> Result<(), SceneError> {
    use meshoptimizer_rs::codec::{BufferView, Filter, Mode};
    let at = |key: &str| format!("bufferViews[{v}].extensions.{MESHOPT}{key}");
    let mode = Mode::parse(&stream.mode).map_err(|_| {
        let message = format!("{:?} is not ATTRIBUTES, TRIANGLES or INDICES", stream.mode);
        error(path, at(".mode"), message)
    })?;
    let filter = Filter::parse(&stream.filter).map_err(|_| {
        let message = format!(
            "{:?} is not NONE, OCTAHEDRAL, QUATERNION or EXPONENTIAL",
            stream.filter
        );
        error(path, at(".filter"), message)
    })?;
    let layout = BufferView::new(mode, filter, stream.count, stream.byte_stride).map_err(|e| {
        let message = format!(
            "count {} with byteStride {} is not a {} {} view: {e}",
            stream.count, stream.byte_stride, stream.mode, stream.filter
        );
        error(path, at(""), message)
    })?;
    let stride = view.byte_stride.map(|s| s.0);
    (layout.validate_parent(view.byte_length.0 as usize, stride)).map_err(|_| {
        let message = format!(
            "its byteLength {} and byteStride {stride:?} must be count × byteStride of its {MESHOPT} \
             stream ({} × {})",
            view.byte_length.0, stream.count, stream.byte_stride
        );
        error(path, format!("bufferViews[{v}]"), message)
    })?;
    let mut workspace = meshoptimizer_rs::Workspace::new(meshoptimizer_rs::Limits::default());
    (layout.decode_into(target, source, &mut workspace)).map_err(|e| {
        error(
            path,
            at(""),
            format!("cannot decode the compressed stream: {e}"),
        )
    })
}

/// `meshes[m].primitives[p].extensions.KHR_draco_mesh_compression`.
#[derive(Clone, Debug, Deserialize)]
#[serde(rename_all = "camelCase")]
struct DracoPrimitive {
    buffer_view: usize,
    attributes: BTreeMap<String, u32>,
}

/// Each Draco primitive (mesh, primitive, its extension), its buffer view checked to exist.
fn draco_primitives(
    path: &Path,
    root: &json::Root,
) -> Result<Vec<(usize, usize, DracoPrimitive)>, SceneError> {
    let mut out = Vec::new();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            let Some(extension) = (primitive.extensions.as_ref()).and_then(|e| e.others.get(DRACO))
            else {
                continue;
            };
            let at = format!("meshes[{m}].primitives[{p}].extensions.{DRACO}");
            let draco: DracoPrimitive = serde_json::from_value(extension.clone())
                .map_err(|e| error(path, &at, format!("not a valid {DRACO} object: {e}")))?;
            let views = root.buffer_views.len();
            if draco.buffer_view >= views {
                return Err(error(
                    path,
                    format!("{at}.bufferView"),
                    format!(
                        "buffer view {} does not exist (the file has {views})",
                        draco.buffer_view
                    ),
                ));
            }
            out.push((m, p, draco));
        }
    }
    Ok(out)
}

/// The buffer views of the Draco streams (read with those an accessor names; checked to exist
/// before the buffers are read).
pub(super) fn draco_views(root: &json::Root) -> Vec<usize> {
    let streams = (root.meshes.iter().flat_map(|m| &m.primitives))
        .filter_map(|p| p.extensions.as_ref()?.others.get(DRACO))
        .filter_map(|e| e.get("bufferView")?.as_u64());
    streams
        .map(|v| v as usize)
        .filter(|&v| v < root.buffer_views.len())
        .collect()
}

/// Decodes each Draco primitive into a new buffer (its attributes, then its indices as `u32`)
/// and points its attributes and indices at new accessors over it. What its accessors' counts
/// say it decodes to is reserved first and the decoder held to those counts.
fn decode_draco(
    path: &Path,
    root: &mut json::Root,
    out: &mut Buffers,
    budget: &mut LoadBudget,
) -> Result<(), SceneError> {
    for (m, p, draco) in draco_primitives(path, root)? {
        let at = format!("meshes[{m}].primitives[{p}].extensions.{DRACO}");
        let primitive = &root.meshes[m].primitives[p];
        let attributes = draco_attributes(path, root, primitive, &draco, &at)?;
        let points = (attributes.iter())
            .map(|a| root.accessors[a.accessor].count.0)
            .max()
            .unwrap_or(0);
        let corners = (primitive.indices).map_or(points, |i| root.accessors[i.value()].count.0);
        let claimed = (attributes.iter())
            .map(|a| points.saturating_mul(a.element as u64))
            .fold(corners.saturating_mul(4), u64::saturating_add);
        let what = "decoding its Draco stream (to its accessors' counts)";
        budget.reserve(path, &at, what, claimed)?;
        let view = &root.buffer_views[draco.buffer_view];
        let range = view_range(view);
        let stream = stream_bytes(path, &at, &out.bytes[view.buffer.value()], range)?;
        let mesh = decode_draco_stream(path, &at, stream, points, corners / 3, claimed)?;
        let decoded = decoded_bytes(path, &at, &mesh, &attributes)?;
        budget.release(claimed.saturating_sub(decoded.len() as u64));
        out.read += decoded.len() as u64;
        add_decoded_primitive(root, m, p, &mesh, &attributes, decoded.len() as u64);
        // Buffer k's bytes are `out.bytes[k]`: the new buffer is the last of both.
        out.bytes.push(decoded);
    }
    Ok(())
}

/// A Draco-compressed attribute: its semantic's accessor, the stream's attribute's unique id, and
/// the accessor's element type.
struct DracoAttribute {
    semantic: Checked<json::mesh::Semantic>,
    accessor: usize,
    unique_id: u32,
    data_type: draco_core::DataType,
    components: u8,
    element: usize,
}

/// The attributes of `primitive` that its Draco stream holds, with the element types of their
/// accessors (which the decoded values must have).
fn draco_attributes(
    path: &Path,
    root: &json::Root,
    primitive: &json::mesh::Primitive,
    draco: &DracoPrimitive,
    at: &str,
) -> Result<Vec<DracoAttribute>, SceneError> {
    use draco_core::DataType as D;
    use json::accessor::ComponentType as C;
    let mut out = Vec::new();
    for (name, &unique_id) in &draco.attributes {
        let at = format!("{at}.attributes.{name}");
        let Some((semantic, accessor)) =
            (primitive.attributes.iter()).find(|(s, _)| &s.to_string() == name)
        else {
            return Err(error(path, at, "the primitive has no such attribute"));
        };
        let accessor_json = &root.accessors[accessor.value()];
        let (Checked::Valid(kind), Checked::Valid(component)) =
            (&accessor_json.type_, &accessor_json.component_type)
        else {
            return Err(error(
                path,
                format!("accessors[{}]", accessor.value()),
                "an unknown type or component type",
            ));
        };
        let data_type = match component.0 {
            C::I8 => D::Int8,
            C::U8 => D::Uint8,
            C::I16 => D::Int16,
            C::U16 => D::Uint16,
            C::U32 => D::Uint32,
            C::F32 => D::Float32,
        };
        out.push(DracoAttribute {
            semantic: semantic.clone(),
            accessor: accessor.value(),
            unique_id,
            data_type,
            components: kind.multiplicity() as u8,
            element: kind.multiplicity() * component.0.size(),
        });
    }
    Ok(out)
}

/// `stream` decoded, held to `points` points, `faces` faces and `bytes` bytes of values.
fn decode_draco_stream(
    path: &Path,
    at: &str,
    stream: &[u8],
    points: u64,
    faces: u64,
    bytes: u64,
) -> Result<draco_core::Mesh, SceneError> {
    let mut limits = draco_core::DecodeLimits::default();
    limits.max_points = points;
    limits.max_faces = faces;
    limits.max_decoded_bytes = bytes;
    let mut buffer = draco_core::DecoderBuffer::new(stream).with_limits(limits);
    let mut mesh = draco_core::Mesh::new();
    let held = format!("held to its accessors' {points} points and {faces} triangles");
    (draco_core::MeshDecoder::new().decode(&mut buffer, &mut mesh)).map_err(|e| {
        error(
            path,
            at,
            format!("cannot decode the Draco stream ({held}): {e}"),
        )
    })?;
    // The decoder holds meshes to the faces and bytes, not the points.
    if mesh.num_points() as u64 > points {
        let message = format!(
            "the Draco stream decodes {} points ({held})",
            mesh.num_points()
        );
        return Err(error(path, at, message));
    }
    Ok(mesh)
}

/// The decoded values: each attribute's, point by point, then the triangles' `u32` indices.
fn decoded_bytes(
    path: &Path,
    at: &str,
    mesh: &draco_core::Mesh,
    attributes: &[DracoAttribute],
) -> Result<Vec<u8>, SceneError> {
    let points = mesh.num_points();
    let size: usize = attributes.iter().map(|a| a.element * points).sum();
    let mut bytes = Vec::with_capacity(size + mesh.num_faces() * 12);
    for attribute in attributes {
        let at = format!("{at}.attributes.{}", attribute.semantic.to_string());
        let source = mesh
            .attribute_by_unique_id(attribute.unique_id)
            .ok_or_else(|| {
                let message = format!(
                    "the Draco stream has no attribute of unique id {}",
                    attribute.unique_id
                );
                error(path, &at, message)
            })?;
        if source.data_type() != attribute.data_type
            || source.num_components() != attribute.components
        {
            let message = format!(
                "the Draco attribute is {} × {:?}, its accessor {} × {:?}",
                source.num_components(),
                source.data_type(),
                attribute.components,
                attribute.data_type
            );
            return Err(error(path, &at, message));
        }
        let stride = usize::try_from(source.byte_stride()).unwrap_or(usize::MAX);
        let data = source.buffer().data();
        for point in 0..points as u32 {
            let value = source.mapped_index(draco_core::PointIndex(point)).0 as usize;
            let element = (value < source.size())
                .then(|| value.checked_mul(stride))
                .flatten()
                .and_then(|s| data.get(s..s.checked_add(attribute.element)?));
            let element = element.ok_or_else(|| {
                let message = format!("point {point}'s value lies outside the decoded attribute");
                error(path, &at, message)
            })?;
            bytes.extend_from_slice(element);
        }
    }
    for face in mesh.faces() {
        for corner in face {
            if corner.0 as usize >= points {
                let message = format!("a triangle names point {}, of {points}", corner.0);
                return Err(error(path, at, message));
            }
            bytes.extend_from_slice(&corner.0.to_le_bytes());
        }
    }
    Ok(bytes)
}

/// Adds a new buffer of `length` bytes (those of [`decoded_bytes`]) and one view over it for each
/// attribute and one for the indices, and points primitive `p` of mesh `m`'s accessors at them:
/// the accessor the file gives, which the stream replaces, if no decoded data has been given to it
/// yet (the file's are then valid), else a copy (and new indices for a primitive without).
fn add_decoded_primitive(
    root: &mut json::Root,
    m: usize,
    p: usize,
    mesh: &draco_core::Mesh,
    attributes: &[DracoAttribute],
    length: u64,
) {
    use json::accessor::{ComponentType, GenericComponentType, Type};
    let buffer = root.buffers.len() as u32;
    root.buffers.push(json::Buffer {
        byte_length: USize64(length),
        name: None,
        uri: None,
        extensions: None,
        extras: Default::default(),
    });
    let mut offset = 0;
    let mut add =
        |root: &mut json::Root, length: u64, accessor: json::Accessor, file: Option<usize>| {
            root.buffer_views.push(json::buffer::View {
                buffer: json::Index::new(buffer),
                byte_length: USize64(length),
                byte_offset: Some(USize64(offset)),
                byte_stride: None,
                name: None,
                target: None,
                extensions: None,
                extras: Default::default(),
            });
            offset += length;
            let decoded = json::Accessor {
                buffer_view: Some(json::Index::new(root.buffer_views.len() as u32 - 1)),
                byte_offset: None,
                sparse: None,
                ..accessor
            };
            match file.filter(|&f| root.accessors[f].buffer_view.is_none()) {
                Some(file) => {
                    root.accessors[file] = decoded;
                    json::Index::new(file as u32)
                }
                None => {
                    root.accessors.push(decoded);
                    json::Index::new(root.accessors.len() as u32 - 1)
                }
            }
        };
    let points = mesh.num_points() as u64;
    for attribute in attributes {
        let accessor = json::Accessor {
            count: USize64(points),
            ..root.accessors[attribute.accessor].clone()
        };
        let length = points * attribute.element as u64;
        let index = add(root, length, accessor, Some(attribute.accessor));
        (root.meshes[m].primitives[p].attributes).insert(attribute.semantic.clone(), index);
    }
    let corners = mesh.num_faces() as u64 * 3;
    let indices = json::Accessor {
        buffer_view: None,
        byte_offset: None,
        count: USize64(corners),
        component_type: Checked::Valid(GenericComponentType(ComponentType::U32)),
        extensions: None,
        extras: Default::default(),
        type_: Checked::Valid(Type::Scalar),
        min: None,
        max: None,
        name: None,
        normalized: false,
        sparse: None,
    };
    let file = (root.meshes[m].primitives[p].indices).map(|i| i.value());
    let index = add(root, corners * 4, indices, file);
    root.meshes[m].primitives[p].indices = Some(index);
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The BIN chunk of a GLB (its second chunk).
    fn bin_chunk(glb: &[u8]) -> &[u8] {
        let word = |at: usize| u32::from_le_bytes(glb[at..at + 4].try_into().unwrap()) as usize;
        let json = word(12);
        let bin = 20 + json;
        &glb[bin + 8..bin + 8 + word(bin)]
    }

    /// gltf-pipeline's Draco stream of the Blender sphere (its buffer view 0: 2245 bytes at 0).
    fn sphere_stream() -> Vec<u8> {
        let glb = include_bytes!("../../../tests/gltf/single_draco.glb");
        bin_chunk(glb)[..2245].to_vec()
    }

    /// The sphere's attributes as its accessors give them (POSITION 0, NORMAL 1, TEXCOORD_0 2).
    fn sphere_attributes() -> Vec<DracoAttribute> {
        use json::mesh::Semantic as S;
        let attribute = |semantic, unique_id, components: u8| DracoAttribute {
            semantic: Checked::Valid(semantic),
            accessor: 0,
            unique_id,
            data_type: draco_core::DataType::Float32,
            components,
            element: 4 * components as usize,
        };
        vec![
            attribute(S::Positions, 0, 3),
            attribute(S::Normals, 1, 3),
            attribute(S::TexCoords(0), 2, 2),
        ]
    }

    /// Decodes `stream` as the sphere's, to its counts (1104 points, 528 triangles).
    fn decode_sphere(stream: &[u8]) -> Result<Vec<u8>, SceneError> {
        let path = Path::new("sphere.glb");
        let mesh = decode_draco_stream(path, "at", stream, 1104, 528, 1 << 20)?;
        decoded_bytes(path, "at", &mesh, &sphere_attributes())
    }

    #[test]
    fn the_sphere_decodes_to_its_counts_and_a_fewer_allowed_is_an_error() {
        let bytes = decode_sphere(&sphere_stream()).unwrap();
        assert_eq!(bytes.len(), 1104 * (12 + 12 + 8) + 528 * 12);
        let path = Path::new("sphere.glb");
        let message = decode_draco_stream(path, "here", &sphere_stream(), 1000, 528, 1 << 20)
            .err()
            .unwrap()
            .to_string();
        assert!(
            message.contains("here") && message.contains("1000 points"),
            "{message}"
        );
    }

    /// A meshopt view of `count` elements of `stride` bytes in `mode` with `filter`.
    fn meshopt_view(mode: &str, filter: &str, count: usize, stride: usize) -> MeshoptView {
        MeshoptView {
            buffer: 0,
            byte_offset: 0,
            byte_length: 0,
            byte_stride: stride,
            count,
            mode: mode.into(),
            filter: filter.into(),
        }
    }

    fn parent(length: usize, stride: Option<usize>) -> json::buffer::View {
        json::buffer::View {
            buffer: json::Index::new(1),
            byte_length: USize64(length as u64),
            byte_offset: None,
            byte_stride: stride.map(json::buffer::Stride),
            name: None,
            target: None,
            extensions: None,
            extras: Default::default(),
        }
    }

    #[test]
    fn a_meshopt_view_not_as_long_as_its_stream_says_is_an_error_naming_it() {
        let stream = meshopt_view("ATTRIBUTES", "NONE", 4, 12);
        let path = Path::new("f.glb");
        let message = decode_view(path, 3, &parent(40, Some(12)), &stream, &[], &mut [0; 40])
            .unwrap_err()
            .to_string();
        assert!(
            message.contains("bufferViews[3]") && message.contains("byteLength 40"),
            "{message}"
        );
        let bad = meshopt_view("VERTICES", "NONE", 4, 12);
        let message = decode_view(path, 3, &parent(48, Some(12)), &bad, &[], &mut [0; 48])
            .unwrap_err()
            .to_string();
        assert!(
            message.contains("EXT_meshopt_compression.mode"),
            "{message}"
        );
    }

    /// Unit normals through the OCTAHEDRAL filter (8 bits, 4-byte elements, as gltfpack `-cc`
    /// writes them) and the vertex codec, then decoded by [`decode_view`]: each back as normalised
    /// bytes within the filter's precision (a component within 1.5/127; measured: 1.32/127).
    #[test]
    fn octahedral_normals_come_back_within_their_precision() {
        use meshoptimizer_rs::codec::{encode_filter_oct, encode_vertex_buffer, VertexEncoding};
        let mut workspace = meshoptimizer_rs::Workspace::new(meshoptimizer_rs::Limits::default());
        let normals: Vec<glam::Vec3> = (0..64)
            .map(|k| {
                let (a, b) = (k as f32 * 0.7, k as f32 * 0.31);
                glam::Vec3::new(a.cos() * b.sin(), b.cos(), a.sin() * b.sin()).normalize()
            })
            .collect();
        let data: Vec<f32> = normals.iter().flat_map(|n| [n.x, n.y, n.z, 0.0]).collect();
        let filtered = encode_filter_oct(64, 4, 8, &data, &mut workspace).unwrap();
        let version0 = VertexEncoding::new(0, 0).unwrap();
        let stream = encode_vertex_buffer(&filtered, 64, 4, version0, &mut workspace).unwrap();
        let mut decoded = vec![0; 256];
        let view = meshopt_view("ATTRIBUTES", "OCTAHEDRAL", 64, 4);
        let path = Path::new("f.glb");
        decode_view(path, 0, &parent(256, Some(4)), &view, &stream, &mut decoded).unwrap();
        for (n, bytes) in normals.iter().zip(decoded.chunks_exact(4)) {
            let back = glam::Vec3::from_array([0, 1, 2].map(|i| f32::from(bytes[i] as i8) / 127.0));
            assert!(
                (back - *n).abs().max_element() <= 1.5 / 127.0,
                "{n} came back {back}"
            );
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]

        /// Random bytes are an error or some decoded values, never a panic, for every mode and
        /// filter.
        #[test]
        fn random_meshopt_streams_never_panic(
            bytes in proptest::collection::vec(any::<u8>(), 0..600),
            choice in 0usize..6,
            count in 1usize..40,
        ) {
            let (mode, filter, stride, count) = [
                ("ATTRIBUTES", "NONE", 12, count),
                ("ATTRIBUTES", "OCTAHEDRAL", 4, count),
                ("ATTRIBUTES", "QUATERNION", 8, count),
                ("ATTRIBUTES", "EXPONENTIAL", 12, count),
                ("TRIANGLES", "NONE", 2, count * 3),
                ("INDICES", "NONE", 4, count),
            ][choice];
            let mut bytes = bytes;
            if let Some(first) = bytes.first_mut() {
                // The right header half the time, so that the body is read.
                if count % 2 == 0 {
                    *first = if mode == "ATTRIBUTES" { 0xa0 } else { *first & 0xf1 | 0xe0 };
                }
            }
            let stream = meshopt_view(mode, filter, count, stride);
            let mut target = vec![0; count * stride];
            let _ = decode_view(Path::new("f.glb"), 0, &parent(count * stride, None), &stream, &bytes, &mut target);
        }

        /// The sphere's stream with bytes changed, or cut short, is an error or a mesh, never a
        /// panic; and random bytes too.
        #[test]
        fn corrupted_draco_streams_never_panic(
            changes in proptest::collection::vec((0usize..2245, any::<u8>()), 1..8),
            cut in 0usize..2300,
            random in proptest::collection::vec(any::<u8>(), 0..300),
        ) {
            let mut stream = sphere_stream();
            for (at, byte) in changes {
                stream[at] = byte;
            }
            stream.truncate(cut);
            let _ = decode_sphere(&stream);
            let _ = decode_sphere(&random);
        }
    }
}
