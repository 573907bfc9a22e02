//! glTF meshes: primitives triangulated, their attributes read (with the morph targets, joints
//! and weights of the meshes that have them), and what they take reserved.

use super::accessors::read_floats;
use super::error;
use super::materials::{base_color, stored_uv, BaseColorTexture};
use super::morphs::read_targets;
use super::skins::{joint_sets, read_influences, Influences, Rest};
use crate::scene::budget::mesh_bytes;
use crate::scene::{LoadBudget, Material, Mesh, SceneError, MAX_COORDINATE};
use glam::{Vec2, Vec3};
use std::path::Path;

/// One glTF mesh as one quatrace mesh: every triangle primitive (strips and fans triangulated), in
/// the file's order of primitives and triangles; its triangle index is `id.primitive`. A mesh
/// with morph targets or joints comes with its [`Rest`] vertices, to be posed from. What it takes
/// is reserved first ([`reserve_primitives`]).
pub(super) fn mesh(
    path: &Path,
    source: &gltf::Mesh,
    buffers: &[Vec<u8>],
    materials: &[Material],
    textures: &[Option<BaseColorTexture>],
    warnings: &mut Vec<String>,
    budget: &mut LoadBudget,
) -> Result<(Mesh, Option<Rest>), SceneError> {
    let name = source
        .name()
        .map_or(format!("mesh {}", source.index()), str::to_string);
    let (vertices, triangles, reading) = reserve_primitives(path, source, materials.len(), budget)?;
    let mut rest = deformable(source).map(|sets| Rest {
        influences: Influences {
            per_vertex: 4 * sets,
            ..Influences::default()
        },
        ..Rest::default()
    });
    let mut mesh = Mesh {
        name,
        positions: Vec::with_capacity(vertices),
        parsed_positions: Vec::new(),
        triangles: Vec::with_capacity(triangles),
        color: Vec3::splat(0.8),
        triangle_colors: Vec::with_capacity(triangles),
        surface: Default::default(),
    };
    mesh.surface.triangle_materials.reserve_exact(triangles);
    let (mut any_normals, mut any_uvs) = (false, false);
    let (mut corner_normals, mut corner_uvs) =
        (Vec::with_capacity(triangles), Vec::with_capacity(triangles));
    for primitive in source.primitives() {
        let at = primitive_path(source, &primitive);
        if !is_surface(primitive.mode()) {
            warnings.push(format!(
                "{}: {at}: {:?} are not surfaces and are left out",
                path.display(),
                primitive.mode()
            ));
            continue;
        }
        let reader = primitive.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
        let positions: Vec<[f32; 3]> = (primitive.get(&gltf::Semantic::Positions))
            .map(|a| read_floats(&a, buffers))
            .ok_or_else(|| error(path, format!("{at}.attributes.POSITION"), "is missing"))?;
        if let Some(p) = positions.iter().find(|p| {
            p.iter()
                .any(|c| !c.is_finite() || f64::from(c.abs()) > MAX_COORDINATE)
        }) {
            return Err(error(
                path,
                format!("{at}.attributes.POSITION"),
                format!("holds {p:?}, not a finite coordinate within {MAX_COORDINATE:e}"),
            ));
        }
        let count = positions.len() as u32;
        let indices: Vec<u32> = match reader.read_indices() {
            Some(indices) => indices.into_u32().collect(),
            None => (0..count).collect(),
        };
        if let Some(&bad) = indices.iter().find(|&&i| i >= count) {
            return Err(error(
                path,
                format!("{at}.indices"),
                format!("index {bad} is beyond the {count} vertices"),
            ));
        }
        if let Some(warning) = partial_triangle(primitive.mode(), indices.len()) {
            warnings.push(format!("{}: {at}: {warning}", path.display()));
        }
        let corners = triangulate(primitive.mode(), &indices);
        let normals: Option<Vec<[f32; 3]>> =
            (primitive.get(&gltf::Semantic::Normals)).map(|a| read_floats(&a, buffers));
        if let Some(rest) = &mut rest {
            let first = rest.influences.primitives.is_empty();
            read_targets(
                path,
                &at,
                &primitive,
                buffers,
                count as usize,
                &mut rest.targets,
                first,
            )?;
            read_influences(path, &at, &reader, count as usize, &mut rest.influences)?;
            let normal = |i: usize| normals.as_ref().and_then(|n| n.get(i)).copied();
            (rest.normals)
                .extend((0..count as usize).map(|i| Vec3::from(normal(i).unwrap_or_default())));
        }
        let texture = (primitive.material().index()).and_then(|m| textures[m].as_ref());
        let uvs = primitive_uvs(path, &at, &primitive, buffers, texture, warnings)?;
        let color = base_color(&primitive.material());
        // glTF's default material (used where none is named) comes after the file's.
        let material_index = primitive.material().index().unwrap_or(materials.len()) as u32;
        let first = mesh.positions.len() as u32;
        mesh.positions
            .extend(positions.iter().map(|&p| Vec3::from(p)));
        for triangle in corners {
            mesh.triangles.push(triangle.map(|i| first + i));
            mesh.triangle_colors.push(color);
            mesh.surface.triangle_materials.push(material_index);
            let normal = |i: u32| {
                normals
                    .as_ref()
                    .and_then(|n| n.get(i as usize))
                    .map_or(Vec3::ZERO, |&n| Vec3::from(n))
            };
            any_normals |= normals.is_some();
            corner_normals.push(triangle.map(normal));
            let uv = |i: u32| uvs.as_ref().map_or(Vec2::ZERO, |uvs| uvs[i as usize]);
            any_uvs |= uvs.is_some();
            corner_uvs.push(triangle.map(uv));
        }
    }
    if any_normals {
        mesh.surface.corner_normals = corner_normals;
    }
    if let Some(rest) = &mut rest {
        rest.positions = mesh.positions.clone();
        if !any_normals {
            rest.normals = Vec::new();
        }
    }
    if any_uvs {
        mesh.surface.corner_uvs = corner_uvs;
    }
    mesh.surface.materials = materials.to_vec();
    mesh.surface.materials.push(Material {
        diffuse: Vec3::ONE,
        ..Material::default()
    });
    budget.release(reading);
    Ok((mesh, rest))
}

/// Whether `source` is posed from its rest vertices (it has morph targets or joints): then how
/// many `JOINTS_n` sets its surface primitives have at most.
fn deformable(source: &gltf::Mesh) -> Option<usize> {
    let surfaces = || source.primitives().filter(|p| is_surface(p.mode()));
    let sets = surfaces().map(|p| joint_sets(&p)).max().unwrap_or(0);
    let targets = surfaces().any(|p| p.morph_targets().len() > 0);
    (sets > 0 || targets).then_some(sets)
}

/// `meshes[m].primitives[p]`.
pub(super) fn primitive_path(mesh: &gltf::Mesh, primitive: &gltf::Primitive) -> String {
    format!("meshes[{}].primitives[{}]", mesh.index(), primitive.index())
}

/// Whether primitives of `mode` are surfaces (triangles, strips or fans), which are read.
pub(super) fn is_surface(mode: gltf::mesh::Mode) -> bool {
    use gltf::mesh::Mode;
    matches!(
        mode,
        Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
    )
}

/// The triangles `indices` indices of a surface primitive of `mode` make ([`triangulate`]).
pub(super) fn triangle_count(mode: gltf::mesh::Mode, indices: u64) -> u64 {
    match mode {
        gltf::mesh::Mode::Triangles => indices / 3,
        _ => indices.saturating_sub(2),
    }
}

/// Reserves what reading `source` takes, from its accessors' counts, before any is read: each
/// surface primitive's vertices and triangles with every attribute, in turn (so that an accessor
/// that several primitives share counts once for each), and the mesh's copy of the file's
/// `materials`; then the attributes and indices of its largest primitive as they are read, which
/// are freed once it is added. Returns the mesh's vertex and triangle counts and the bytes of that
/// last reservation.
pub(super) fn reserve_primitives(
    path: &Path,
    source: &gltf::Mesh,
    materials: usize,
    budget: &mut LoadBudget,
) -> Result<(usize, usize, u64), SceneError> {
    use std::mem::size_of;
    let at = format!("meshes[{}]", source.index());
    let copy = ((materials + 1) * size_of::<Material>()) as u64;
    budget.reserve(path, &at, "its copy of the file's materials", copy)?;
    let (mut vertices, mut triangles, mut reading) = (0, 0, 0);
    let deformed = deformable(source);
    for primitive in source.primitives().filter(|p| is_surface(p.mode())) {
        // An accessor without a buffer view is read as its count of zeros (or its sparse values).
        let count = |accessor: Option<gltf::Accessor>| accessor.map(|a| a.count() as u64);
        let corners = count(primitive.get(&gltf::Semantic::Positions)).unwrap_or(0);
        let indices = count(primitive.indices()).unwrap_or(corners);
        let pieces = triangle_count(primitive.mode(), indices);
        let what = format!("its {corners} vertices and {pieces} triangles");
        let at = primitive_path(source, &primitive);
        let kept =
            mesh_bytes(corners, pieces) + corners * rest_bytes_per_vertex(&primitive, deformed);
        budget.reserve(path, at, &what, kept)?;
        vertices += corners;
        triangles += pieces;
        // Positions, normals and texture coordinates; indices; triangles.
        // And a set of joints and weights at a time.
        let per_vertex =
            2 * size_of::<[f32; 3]>() + size_of::<Vec2>() + size_of::<([u16; 4], [f32; 4])>();
        let read = corners * per_vertex as u64
            + indices * size_of::<u32>() as u64
            + pieces * size_of::<[u32; 3]>() as u64;
        reading = reading.max(read);
    }
    let what = "reading its largest primitive's attributes and indices";
    budget.reserve(path, at, what, reading)?;
    Ok((vertices as usize, triangles as usize, reading))
}

/// What the [`Rest`] of a mesh with `sets` sets of joints (`None`: no rest) keeps for each vertex
/// of `primitive`: its position and normal, each morph target's displacements of them, and four
/// joints and weights a set.
fn rest_bytes_per_vertex(primitive: &gltf::Primitive, sets: Option<usize>) -> u64 {
    use std::mem::size_of;
    let Some(sets) = sets else {
        return 0;
    };
    let vectors = 2 + 2 * primitive.morph_targets().len();
    (vectors * size_of::<Vec3>() + 4 * sets * (size_of::<u16>() + size_of::<f32>())) as u64
}

/// A primitive's texture coordinates, as quatrace's `(u, 1 − v)` after the texture's transform
/// ([`stored_uv`]; glTF's `v` points down the image, OBJ's and quatrace's up): the set its
/// material's base colour texture reads, else
/// `TEXCOORD_0` if it has one. A textured primitive without its set is warned about (and sampled
/// at the texture's corner).
pub(super) fn primitive_uvs(
    path: &Path,
    at: &str,
    primitive: &gltf::Primitive,
    buffers: &[Vec<u8>],
    texture: Option<&BaseColorTexture>,
    warnings: &mut Vec<String>,
) -> Result<Option<Vec<Vec2>>, SceneError> {
    let set = texture.map_or(0, |t| t.uv_set);
    let Some(uvs) = primitive.get(&gltf::Semantic::TexCoords(set)) else {
        if texture.is_some() {
            warnings.push(format!(
                "{}: {at}: its material's base colour texture reads TEXCOORD_{set}, which the \
                 primitive does not have",
                path.display()
            ));
        }
        return Ok(None);
    };
    let uvs: Vec<Vec2> = (read_floats(&uvs, buffers).into_iter())
        .map(|uv| stored_uv(texture, uv))
        .collect();
    if let Some(bad) = uvs.iter().find(|uv| !uv.is_finite()) {
        return Err(error(
            path,
            format!("{at}.attributes.TEXCOORD_{set}"),
            format!("holds {:?}, not finite", [bad.x, 1.0 - bad.y]),
        ));
    }
    Ok(Some(uvs))
}

/// What is wrong with a surface primitive of `mode` with `count` corners (its indices, or its
/// vertices without them) that do not all make whole triangles, if something is: a triangle list
/// with a count that is not a multiple of 3, a strip or fan of 1 or 2. Those corners are left out
/// ([`triangulate`]).
pub(super) fn partial_triangle(mode: gltf::mesh::Mode, count: usize) -> Option<String> {
    use gltf::mesh::Mode;
    match mode {
        Mode::Triangles if !count.is_multiple_of(3) => Some(format!(
            "its {count} corners (indices, or vertices without indices) are not a multiple of 3: \
             the last {} make no whole triangle and are left out",
            count % 3
        )),
        Mode::TriangleStrip | Mode::TriangleFan if (1..3).contains(&count) => Some(format!(
            "its {count} corners (indices, or vertices without indices) are fewer than the 3 of \
             a triangle: it has none"
        )),
        _ => None,
    }
}

/// The triangles of a primitive's index list.
pub(super) fn triangulate(mode: gltf::mesh::Mode, indices: &[u32]) -> Vec<[u32; 3]> {
    use gltf::mesh::Mode;
    match mode {
        Mode::Triangles => indices
            .chunks_exact(3)
            .map(|t| [t[0], t[1], t[2]])
            .collect(),
        // glTF: strip triangle i is (i, i+1, i+2), every other one reversed to keep the winding.
        Mode::TriangleStrip => (0..indices.len().saturating_sub(2))
            .map(|i| {
                let (a, b, c) = (indices[i], indices[i + 1], indices[i + 2]);
                if i % 2 == 0 {
                    [a, b, c]
                } else {
                    [b, a, c]
                }
            })
            .collect(),
        Mode::TriangleFan => (1..indices.len().saturating_sub(1))
            .map(|i| [indices[i], indices[i + 1], indices[0]])
            .collect(),
        _ => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gltf::mesh::Mode;

    #[test]
    fn corners_that_make_no_whole_triangle_are_named_and_left_out() {
        for count in [0, 3, 6] {
            assert_eq!(partial_triangle(Mode::Triangles, count), None);
        }
        for (count, left) in [(4, 1), (8, 2)] {
            let warning = partial_triangle(Mode::Triangles, count).unwrap();
            assert!(
                warning.contains(&format!("the last {left} make no")),
                "{warning}"
            );
            let indices: Vec<u32> = (0..count as u32).collect();
            assert_eq!(triangulate(Mode::Triangles, &indices).len(), count / 3);
        }
        for mode in [Mode::TriangleStrip, Mode::TriangleFan] {
            assert!(partial_triangle(mode, 2).is_some());
            assert_eq!(triangulate(mode, &[0, 1]), Vec::<[u32; 3]>::new());
            assert_eq!(partial_triangle(mode, 0), None);
            assert_eq!(partial_triangle(mode, 4), None);
        }
    }
}
