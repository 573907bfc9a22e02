//! OBJ/MTL meshes through tobj (triangulated, its numbers parsed as `f64`: the `use_f64` feature),
//! with checks that locate problems by file and line.

use super::{
    plain_obj, positions_from_parsed, unreadable_input, without_bom, InputFile, LoadBudget,
    Material, Mesh, SceneError, Surface, Texture, MAX_COORDINATE,
};
use glam::{DVec2, DVec3, Vec3};
use rayon::prelude::*;
use std::cell::RefCell;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// tobj's options: triangulate polygons, keep OBJ face order, drop points and lines.
pub(super) const LOAD_OPTIONS: tobj::LoadOptions = tobj::LoadOptions {
    single_index: false,
    triangulate: true,
    ignore_points: true,
    ignore_lines: true,
};

/// Colour of triangles without a material.
const DEFAULT_COLOR: Vec3 = Vec3::splat(0.8);

/// Loads an OBJ as one mesh (all its objects and groups merged, in file order); each triangle takes
/// the `Kd` of its object's material, else grey. A plain file (positions and faces only) is read
/// in parallel by [`plain_obj::read`], which gives what tobj would; any other file goes to tobj.
/// The OBJ and the MTLs and textures it names are added to `inputs`; each texture's decoding is
/// reserved in `budget` first, and one that would pass it is left out with a warning.
pub fn load(
    path: &Path,
    name: &str,
    warnings: &mut Vec<String>,
    inputs: &mut Vec<InputFile>,
    budget: &mut LoadBudget,
) -> Result<Mesh, SceneError> {
    if let Some(problem) = unreadable_input(path) {
        return Err(SceneError::new(
            path,
            "file",
            format!("mesh '{name}': the OBJ {problem}"),
        ));
    }
    inputs.push(InputFile::new(path, format!("the OBJ of mesh '{name}'")));
    let read = std::fs::read(path).map_err(|e| {
        SceneError::new(
            path,
            "file",
            format!("mesh '{name}': cannot read the OBJ: {e}"),
        )
    })?;
    let bytes = without_bom(&read);
    if let Some((parsed, triangles)) = plain_obj::read(bytes) {
        let (positions, parsed_positions) = positions_from_parsed(parsed);
        return Ok(Mesh {
            name: name.to_string(),
            positions,
            parsed_positions,
            triangles,
            color: DEFAULT_COLOR,
            triangle_colors: Vec::new(),
            surface: Default::default(),
        });
    }
    let directory = path.parent().unwrap_or(Path::new("."));
    let mtl_files = RefCell::new(Vec::new());
    let mtl_problems = RefCell::new(Vec::new());
    let (models, materials) = tobj::load_obj_buf(&mut &bytes[..], &LOAD_OPTIONS, |mtl| {
        let mtl = directory.join(mtl);
        mtl_files.borrow_mut().push(mtl.clone());
        if let Some(problem) = unreadable_input(&mtl) {
            mtl_problems
                .borrow_mut()
                .push(format!("{}: the MTL {problem}", mtl.display()));
            return Err(tobj::LoadError::OpenFileFailed);
        }
        let text = std::fs::read(&mtl).map_err(|_| tobj::LoadError::OpenFileFailed)?;
        tobj::load_mtl_buf(&mut without_bom(&text))
    })
    .map_err(|e| obj_error(path, e))?;
    inputs.extend(
        mtl_files
            .into_inner()
            .iter()
            .map(|mtl| InputFile::new(mtl, format!("an MTL of mesh '{name}'"))),
    );
    let materials = match materials {
        Ok(materials) => {
            let mut textures = HashMap::new();
            let materials = materials
                .iter()
                .map(|m| material(m, path, name, &mut textures, warnings, budget))
                .collect();
            let mut textures: Vec<PathBuf> = textures.into_keys().collect();
            textures.sort();
            inputs.extend(
                textures
                    .iter()
                    .map(|t| InputFile::new(t, format!("a texture of mesh '{name}'"))),
            );
            materials
        }
        Err(e) => {
            let why = mtl_problems.into_inner().join("; ");
            let why = if why.is_empty() { e.to_string() } else { why };
            warnings.push(format!(
                "{}: mesh '{name}': its materials could not be loaded ({why}); it is drawn grey",
                path.display()
            ));
            Vec::new()
        }
    };
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    let mut triangle_colors = Vec::new();
    let mut surface = Surface::default();
    let (mut has_normals, mut has_uvs) = (true, true);
    for model in &models {
        let mesh = &model.mesh;
        let material = mesh.material_id.filter(|&m| m < materials.len());
        let base = positions.len() as u32;
        positions.extend(mesh.positions.chunks_exact(3).map(DVec3::from_slice));
        triangles.extend(
            mesh.indices
                .chunks_exact(3)
                .map(|t| [base + t[0], base + t[1], base + t[2]]),
        );
        let color = material.map_or(DEFAULT_COLOR, |m: usize| materials[m].diffuse);
        triangle_colors.resize(triangles.len(), color);
        surface
            .triangle_materials
            .resize(triangles.len(), material.map_or(u32::MAX, |m| m as u32));
        has_normals &= mesh.normal_indices.len() == mesh.indices.len();
        has_uvs &= mesh.texcoord_indices.len() == mesh.indices.len();
        if has_normals {
            let normal =
                |k: &u32| DVec3::from_slice(&mesh.normals[3 * *k as usize..][..3]).as_vec3();
            let corners = mesh.normal_indices.chunks_exact(3);
            surface
                .corner_normals
                .extend(corners.map(|t| [normal(&t[0]), normal(&t[1]), normal(&t[2])]));
        }
        if has_uvs {
            let uv = |k: &u32| DVec2::from_slice(&mesh.texcoords[2 * *k as usize..][..2]).as_vec2();
            let corners = mesh.texcoord_indices.chunks_exact(3);
            surface
                .corner_uvs
                .extend(corners.map(|t| [uv(&t[0]), uv(&t[1]), uv(&t[2])]));
        }
    }
    // Normals and coordinates count only if every face has them and they are finite.
    let finite_normals = surface
        .corner_normals
        .iter()
        .flatten()
        .all(|n| n.is_finite());
    if !has_normals || !finite_normals {
        surface.corner_normals.clear();
    }
    let finite_uvs = surface.corner_uvs.iter().flatten().all(|uv| uv.is_finite());
    if !has_uvs || !finite_uvs {
        surface.corner_uvs.clear();
    }
    if materials.is_empty() {
        surface.triangle_materials.clear();
    }
    surface.materials = materials;
    if triangle_colors.iter().all(|&c| c == DEFAULT_COLOR) {
        triangle_colors.clear();
    }
    let (positions, parsed_positions) = positions_from_parsed(positions);
    Ok(Mesh {
        name: name.to_string(),
        positions,
        parsed_positions,
        triangles,
        color: DEFAULT_COLOR,
        triangle_colors,
        surface,
    })
}

/// A tobj material as ours; its `map_Kd` (a PNG or JPEG, relative to the OBJ) is loaded once for all the
/// materials that name it (`textures`), or left out with a warning if it cannot be. A value out of range (a negative or non-finite colour, `Ns` < 0, `d`
/// outside [0, 1]) is replaced by the default, with a warning naming its key.
fn material(
    m: &tobj::Material,
    obj: &Path,
    name: &str,
    textures: &mut HashMap<PathBuf, Option<Arc<Texture>>>,
    warnings: &mut Vec<String>,
    budget: &mut LoadBudget,
) -> Material {
    let defaults = Material::default();
    let context = format!("{}: mesh '{name}': material '{}'", obj.display(), m.name);
    let colour = |v: &[f32; 3]| super::material::is_colour(v);
    let diffuse_texture = m.diffuse_texture.as_ref().and_then(|file| {
        let texture_path = obj.parent().unwrap_or(Path::new(".")).join(file);
        let loaded = textures
            .entry(texture_path)
            .or_insert_with_key(|texture_path| {
                let texels = "the texture's texels";
                Texture::load_within(texture_path, budget.remaining())
                    .and_then(|texture| {
                        (budget.reserve(texture_path, "map_Kd", texels, texture.bytes()))
                            .map_err(|e| e.to_string())?;
                        Ok(texture)
                    })
                    .map_err(|e| {
                        warnings.push(format!(
                            "{context}: texture {} left out ({e})",
                            texture_path.display()
                        ))
                    })
                    .ok()
                    .map(Arc::new)
            });
        loaded.clone()
    });
    let mut check = |key: &str, value: Option<[f32; 3]>, default: Vec3| {
        checked(value, colour, key, &context, warnings).map_or(default, Vec3::from)
    };
    // A `map_Kd` without `Kd` is the texture as it is (Kd 1), as Blender writes and reads it.
    let untinted = if diffuse_texture.is_some() {
        Vec3::ONE
    } else {
        defaults.diffuse
    };
    // tobj's f64 values as the f32 they were read as before, checked as such.
    let colour_of = |c: Option<[f64; 3]>| c.map(|c| c.map(|x| x as f32));
    let number_of = |x: Option<f64>| x.map(|x| x as f32);
    let diffuse = check("Kd", colour_of(m.diffuse), untinted);
    let specular = check("Ks", colour_of(m.specular), defaults.specular);
    let emission = check("Ke", colour_of(m.emissive), defaults.emission);
    let shininess = checked(
        number_of(m.shininess),
        |s| s.is_finite() && *s >= 0.0,
        "Ns",
        &context,
        warnings,
    );
    let opacity = checked(
        number_of(m.dissolve),
        |d| (0.0..=1.0).contains(d),
        "d",
        &context,
        warnings,
    );
    Material {
        diffuse,
        specular,
        shininess: shininess.unwrap_or(defaults.shininess),
        emission,
        opacity: opacity.unwrap_or(defaults.opacity),
        illumination: m.illumination_model.unwrap_or(defaults.illumination),
        diffuse_texture,
    }
}

/// An MTL value that passes `valid`; one that does not is dropped (the caller's default takes its
/// place) with a warning naming `key`.
fn checked<T: std::fmt::Debug>(
    value: Option<T>,
    valid: impl Fn(&T) -> bool,
    key: &str,
    context: &str,
    warnings: &mut Vec<String>,
) -> Option<T> {
    let value = value?;
    if valid(&value) {
        return Some(value);
    }
    warnings.push(format!(
        "{context}: {key} {value:?} is out of range; the default is used"
    ));
    None
}

/// Validates a loaded mesh: not empty, finite coordinates within range, indices in range, and
/// something to draw: degenerate (zero-area) triangles are counted in a warning naming the file,
/// and a mesh of nothing else is an error, like an empty one.
pub fn check_mesh(
    mesh: &Mesh,
    path: &Path,
    name: &str,
    warnings: &mut Vec<String>,
) -> Result<(), SceneError> {
    if mesh.triangles.is_empty() {
        return Err(SceneError::new(
            path,
            "file",
            format!("mesh '{name}' has no triangles (faces need at least 3 vertices)"),
        ));
    }
    if let Some(v) = mesh
        .positions
        .iter()
        .position(|p| !p.is_finite() || f64::from(p.abs().max_element()) > MAX_COORDINATE)
    {
        let line = locate_vertex_line(path, v);
        return Err(SceneError::new(
            path,
            line.map_or(format!("vertex {}", v + 1), |l| format!("line {l}")),
            format!(
                "vertex {} is {}: coordinates must be finite and at most {MAX_COORDINATE:e} in magnitude",
                v + 1,
                mesh.positions[v]
            ),
        ));
    }
    if let Some(t) = mesh
        .triangles
        .iter()
        .position(|t| t.iter().any(|&i| i as usize >= mesh.positions.len()))
    {
        return Err(SceneError::new(
            path,
            format!("triangle {t}"),
            "refers to a vertex that does not exist",
        ));
    }
    let degenerate = (0..mesh.triangles.len())
        .into_par_iter()
        .filter(|&i| mesh.is_degenerate(i))
        .count();
    let total = mesh.triangles.len();
    if degenerate == total {
        return Err(SceneError::new(
            path,
            "file",
            format!(
                "mesh '{name}': all {total} of its triangles are degenerate (zero area): \
                 nothing to draw"
            ),
        ));
    }
    if degenerate > 0 {
        warnings.push(format!(
            "{}: mesh '{name}': {degenerate} of its {total} triangles are degenerate (zero area) \
             and are not drawn",
            path.display()
        ));
    }
    Ok(())
}

/// Turns a tobj error into one that names the line, found by rescanning the file for the first
/// line of the kind the error concerns.
fn obj_error(path: &Path, error: tobj::LoadError) -> SceneError {
    let text = std::fs::read(path).unwrap_or_default();
    let text = String::from_utf8_lossy(without_bom(&text));
    let line = first_bad_line(&text, error);
    let location = line.map_or("file".to_string(), |(n, _)| format!("line {n}"));
    let shown = line.map_or(String::new(), |(_, l)| {
        let l: String = l.chars().take(80).collect();
        format!(": `{l}`")
    });
    SceneError::new(path, location, format!("invalid OBJ ({error}){shown}"))
}

/// The first line (1-based, with its text) that explains a tobj error, if one can be found.
fn first_bad_line(text: &str, error: tobj::LoadError) -> Option<(usize, &str)> {
    use tobj::LoadError as E;
    let mut counts = [0usize; 3]; // v, vt, vn seen so far
    for (n, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        let keyword = words.next().unwrap_or("");
        let bad = match (keyword, error) {
            ("v", E::PositionParseError) => !floats_ok(words, 3, 7),
            ("vt", E::TexcoordParseError) => !floats_ok(words, 1, 3),
            ("vn", E::NormalParseError) => !floats_ok(words, 3, 3),
            ("f", E::FaceParseError | E::InvalidPolygon)
            | (
                "f",
                E::FaceVertexOutOfBounds | E::FaceTexCoordOutOfBounds | E::FaceNormalOutOfBounds,
            ) => !face_ok(words, &counts),
            ("v" | "vt" | "vn" | "f", _) => false,
            (_, E::UnrecognizedCharacter) => {
                !keyword.is_empty()
                    && !keyword.starts_with('#')
                    && !KNOWN_KEYWORDS.contains(&keyword)
            }
            _ => false,
        };
        if bad {
            return Some((n + 1, line));
        }
        match keyword {
            "v" => counts[0] += 1,
            "vt" => counts[1] += 1,
            "vn" => counts[2] += 1,
            _ => {}
        }
    }
    None
}

const KNOWN_KEYWORDS: [&str; 12] = [
    "v", "vt", "vn", "f", "l", "p", "o", "g", "s", "mtllib", "usemtl", "vp",
];

fn floats_ok<'a>(words: impl Iterator<Item = &'a str>, min: usize, max: usize) -> bool {
    let mut count = 0;
    for w in words {
        if w.parse::<f32>().is_err() {
            return false;
        }
        count += 1;
    }
    (min..=max).contains(&count)
}

/// A face has at least 3 corners, each `v`, `v/vt`, `v//vn` or `v/vt/vn` with in-range indices
/// (1-based, or negative counting back from the last one defined).
fn face_ok<'a>(words: impl Iterator<Item = &'a str>, counts: &[usize; 3]) -> bool {
    let mut corners = 0;
    for corner in words {
        corners += 1;
        for (k, index) in corner.split('/').enumerate() {
            if k > 2 {
                return false;
            }
            if index.is_empty() && k > 0 {
                continue;
            }
            let Ok(i) = index.parse::<i64>() else {
                return false;
            };
            let in_range = if i > 0 {
                (i as usize) <= counts[k]
            } else {
                i < 0 && i.unsigned_abs() as usize <= counts[k]
            };
            if !in_range {
                return false;
            }
        }
    }
    corners >= 3
}

/// The line of the `index`-th (0-based) `v` statement, for errors about a vertex.
fn locate_vertex_line(path: &Path, index: usize) -> Option<usize> {
    let text = std::fs::read(path).ok()?;
    String::from_utf8_lossy(without_bom(&text))
        .lines()
        .enumerate()
        .filter(|(_, l)| l.split_whitespace().next() == Some("v"))
        .nth(index)
        .map(|(n, _)| n + 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The mesh of an OBJ text, through [`load`].
    fn loaded(text: &str) -> Mesh {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.obj");
        std::fs::write(&path, text).unwrap();
        load(
            &path,
            "m",
            &mut Vec::new(),
            &mut Vec::new(),
            &mut LoadBudget::unlimited(),
        )
        .unwrap()
    }

    /// Both readers keep the positions as parsed, in `f64`, when some decimals are not exact in
    /// `f32` (each `f32` position the nearest to its parsed one), and no copy when all are.
    #[test]
    fn positions_are_kept_as_parsed_by_both_readers() {
        let faces = "f 1 2 3\nf 1 3 4\n";
        let decimals = "v 0.1 -0.3 1e-7\nv 1000.3 0 2\nv 1 2.5 0.7\nv -4 0 0\n";
        let parsed = [
            DVec3::new(0.1, -0.3, 1e-7),
            DVec3::new(1000.3, 0.0, 2.0),
            DVec3::new(1.0, 2.5, 0.7),
            DVec3::new(-4.0, 0.0, 0.0),
        ];
        let plain = loaded(&format!("{decimals}{faces}"));
        let with_normals = loaded(&format!(
            "{decimals}vn 0 0 1\nf 1//1 2//1 3//1\nf 1//1 3//1 4//1\n"
        ));
        for mesh in [&plain, &with_normals] {
            assert_eq!(mesh.parsed_positions, parsed);
            let rounded: Vec<Vec3> = parsed.iter().map(|p| p.as_vec3()).collect();
            assert_eq!(mesh.positions, rounded);
        }
        assert!(with_normals.surface.corner_normals.len() == 2);
        let exact = loaded(&format!(
            "v 0.5 -0.25 0.125\nv 1 0 2\nv 1 2.5 7\nv -4 0 0\n{faces}"
        ));
        assert_eq!(exact.parsed_positions, Vec::new());
        assert_eq!(exact.positions[0], Vec3::new(0.5, -0.25, 0.125));
    }

    #[test]
    fn bad_lines_are_located() {
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n";
        assert_eq!(
            first_bad_line(text, tobj::LoadError::FaceVertexOutOfBounds).map(|l| l.0),
            Some(5)
        );
        let text = "v 0 0 0\nv 1 x 0\n";
        assert_eq!(
            first_bad_line(text, tobj::LoadError::PositionParseError).map(|l| l.0),
            Some(2)
        );
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n";
        assert_eq!(
            first_bad_line(text, tobj::LoadError::FaceVertexOutOfBounds).map(|l| l.0),
            Some(4)
        );
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n";
        assert_eq!(
            first_bad_line(text, tobj::LoadError::FaceVertexOutOfBounds).map(|l| l.0),
            Some(4)
        );
    }
}
