//! The ray tracer as exact as the rasterizer, against an `f64` brute force computed here.
//! - A ground of ±10⁵ units with small rotated cubes sunk into it, a camera 0.5 above it, depths
//!   from 10⁻¹ to 10⁴ in one image. At the contacts the `f32` `t` of the watertight test is off by
//!   up to 1.75·10⁻², so the ray tracer picked the wrong surface (relative depth error 3·10⁻³)
//!   until hits were ordered by their `f64` mass.
//! - A sphere 2·10⁻⁴ across, 10³ away in a generic direction, filling a narrow field of view
//!   (triangles ~7 pixels across): with the `f32` set-up from the eye, 14 % of the image flipped
//!   between hit and miss, until the `f32` tests started at the ray's point nearest the mesh.
//! - An icosphere of radius 48 whose vertices sit at ~10⁶ (on `f32`'s 1/16 grid there), seen from
//!   145 away, baked into the OBJ and instanced there: rounding the ray's shifted `f32` origin at
//!   10⁶ moved the ray off its line by up to 0.03 units (10 pixels flipped between hit and miss,
//!   depths 78 % off), until the `f32` tests ran in the BLAS's own frame, centred on its bounds.
//! - OBJs whose decimals are not `f32`-exact: a bumpy sphere and a ground 10⁻² below the eye. Both
//!   paths took their depths on the vertices rounded to `f32` (relative errors of 10⁻⁶ on the
//!   ground, amplified by 1/cos at grazing pixels), until each mesh kept its positions as parsed
//!   for the depth step.

mod common;
use common::*;
use glam::DVec3;
use quatrace::scene::Scene;
use std::fs;
use std::path::Path;

/// Writes the scene: the ground as an OBJ with vertices at ±10⁵ (in the mesh itself, not by an
/// instance scale, which would keep the triangle small in its own space) and 40 cubes.
fn sunk_cubes(dir: &Path) {
    fs::write(
        dir.join("ground.obj"),
        "v -100000 0 -100000\nv 100000 0 -100000\nv 100000 0 100000\nv -100000 0 100000\n\
         f 1 3 2\nf 1 4 3\n",
    )
    .unwrap();
    let mut scene = String::from(
        "[camera]\nposition = [0.0, 0.5, 0.0]\nlook_at = [0.0, 0.3, -10.0]\nfov_y_deg = 50.0\n\
         [image]\nwidth = 320\nheight = 240\n\
         [[mesh]]\nname = \"ground\"\npath = \"ground.obj\"\n\
         [[mesh]]\nname = \"box\"\nbuiltin = \"cube\"\n\
         [[instance]]\nmesh = \"ground\"\n",
    );
    for k in 0..40 {
        let d = 0.5 * 1.3f64.powi(k);
        let (x, r) = (f64::from(k % 5 - 2) * 0.1 * d, 0.05 * d / 3.0);
        scene += &format!(
            "[[instance]]\nmesh = \"box\"\ntranslation = [{x}, {}, {}]\nscale = {r}\n\
             axis = [0.3, 1, 0.2]\nangle_deg = {}\n",
            0.2 * r,
            -d,
            17 * k
        );
    }
    fs::write(dir.join("sunk.toml"), scene).unwrap();
}

/// The nearest ray parameter in `[near, ∞)` of the ray `o + tD` on the triangle, in `f64`
/// (Möller–Trumbore), or `None`.
fn hit_f64(o: DVec3, d: DVec3, [a, b, c]: [DVec3; 3], near: f64) -> Option<f64> {
    let (e1, e2) = (b - a, c - a);
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det == 0.0 {
        return None;
    }
    let s = o - a;
    let u = s.dot(p) / det;
    let q = s.cross(e1);
    let v = d.dot(q) / det;
    let t = e2.dot(q) / det;
    (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t >= near).then_some(t)
}

/// The planar depth of each pixel's nearest hit by brute force over every triangle as parsed, in
/// `f64`.
fn brute_force_depths(scene: &Scene) -> Vec<Option<f64>> {
    let camera = &scene.camera;
    let triangles: Vec<[DVec3; 3]> = scene
        .instances
        .iter()
        .flat_map(|instance| {
            let mesh = &scene.meshes[instance.mesh];
            (0..mesh.triangles.len()).map(move |i| {
                mesh.parsed_triangle_vertices(i)
                    .map(|v| instance.transform.world_from_local_point(v))
            })
        })
        .collect();
    let near = f64::from(camera.near_mass());
    (0..camera.height)
        .flat_map(|j| (0..camera.width).map(move |i| (i, j)))
        .map(|(i, j)| {
            let d = camera.pixel_ray_direction(i, j);
            let nearest = triangles
                .iter()
                .filter_map(|&t| hit_f64(camera.position, d, t, near))
                .min_by(f64::total_cmp)?;
            Some(camera.depth_from_mass(nearest))
        })
        .collect()
}

/// Writes a far, tiny sphere: an instance of the unit sphere scaled by 10⁻⁴, 10³ from the eye.
fn far_tiny_sphere(dir: &Path) {
    fs::write(
        dir.join("far.toml"),
        "[camera]\nposition = [0.0, 0.0, 0.0]\nlook_at = [577.35, 577.35, -577.35]\n\
         fov_y_deg = 0.00002\n[image]\nwidth = 320\nheight = 240\n\
         [[mesh]]\nname = \"ball\"\nbuiltin = \"sphere\"\nsegments = 48\n\
         [[instance]]\nmesh = \"ball\"\ntranslation = [577.35, 577.35, -577.35]\nscale = 0.0001\n\
         axis = [0.3, 0.5, 0.1]\nangle_deg = 33\n",
    )
    .unwrap();
}

/// The centre of the far icosphere, and its radius.
const FAR_CENTRE: DVec3 = DVec3::new(1e6, 1e6, -1e6);
const ICOSPHERE_RADIUS: f64 = 48.0;

/// An icosahedron subdivided three times (1280 triangles), its vertices at `radius` from the
/// origin: `(positions, triangles)`, faces wound outward.
fn icosphere(radius: f64) -> (Vec<DVec3>, Vec<[usize; 3]>) {
    let g = (1.0 + 5f64.sqrt()) / 2.0;
    let mut positions: Vec<DVec3> = [
        (-1.0, g, 0.0),
        (1.0, g, 0.0),
        (-1.0, -g, 0.0),
        (1.0, -g, 0.0),
        (0.0, -1.0, g),
        (0.0, 1.0, g),
        (0.0, -1.0, -g),
        (0.0, 1.0, -g),
        (g, 0.0, -1.0),
        (g, 0.0, 1.0),
        (-g, 0.0, -1.0),
        (-g, 0.0, 1.0),
    ]
    .map(|(x, y, z)| DVec3::new(x, y, z).normalize())
    .to_vec();
    let mut faces = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..3 {
        let mut midpoints = std::collections::HashMap::new();
        let mut midpoint = |a: usize, b: usize, positions: &mut Vec<DVec3>| {
            *midpoints.entry((a.min(b), a.max(b))).or_insert_with(|| {
                positions.push((positions[a] + positions[b]).normalize());
                positions.len() - 1
            })
        };
        faces = faces
            .iter()
            .flat_map(|&[a, b, c]| {
                let ab = midpoint(a, b, &mut positions);
                let bc = midpoint(b, c, &mut positions);
                let ca = midpoint(c, a, &mut positions);
                [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
            })
            .collect();
    }
    (positions.iter().map(|&p| p * radius).collect(), faces)
}

/// The OBJ text of a mesh.
fn obj_text(positions: &[DVec3], faces: &[[usize; 3]]) -> String {
    let mut text = String::new();
    for p in positions {
        text += &format!("v {:?} {:?} {:?}\n", p.x, p.y, p.z);
    }
    for [a, b, c] in faces {
        text += &format!("f {} {} {}\n", a + 1, b + 1, c + 1);
    }
    text
}

/// The TOML scene of a camera 145 from the far icosphere's centre, looking at it, and `meshes`.
fn far_icosphere_scene(meshes: &str) -> String {
    let eye = FAR_CENTRE + 145.0 * DVec3::new(0.36, 0.48, 0.8);
    format!(
        "[camera]\nposition = [{:?}, {:?}, {:?}]\nlook_at = [{:?}, {:?}, {:?}]\nfov_y_deg = 50.0\n\
         [image]\nwidth = 320\nheight = 240\n{meshes}",
        eye.x, eye.y, eye.z, FAR_CENTRE.x, FAR_CENTRE.y, FAR_CENTRE.z
    )
}

/// Writes the icosphere baked at ~10⁶: its OBJ vertices `FAR_CENTRE + p`, each on the 1/16 grid
/// (`f32`'s there, so that the file's decimals are exact in `f32`).
fn far_baked_icosphere(dir: &Path) {
    let (positions, faces) = icosphere(ICOSPHERE_RADIUS);
    let on_grid = |x: f64| (x * 16.0).round() / 16.0;
    let baked: Vec<DVec3> = positions
        .iter()
        .map(|&p| (FAR_CENTRE + p).to_array().map(on_grid).into())
        .collect();
    fs::write(dir.join("far_ball.obj"), obj_text(&baked, &faces)).unwrap();
    let meshes =
        "[[mesh]]\nname = \"ball\"\npath = \"far_ball.obj\"\n[[instance]]\nmesh = \"ball\"\n";
    fs::write(dir.join("far_baked.toml"), far_icosphere_scene(meshes)).unwrap();
}

/// Writes the same icosphere about the origin (its vertices on the 1/16 grid), instanced at
/// `FAR_CENTRE`: the same world triangles as [`far_baked_icosphere`].
fn far_instanced_icosphere(dir: &Path) {
    let (positions, faces) = icosphere(ICOSPHERE_RADIUS);
    let on_grid = |x: f64| (x * 16.0).round() / 16.0;
    let local: Vec<DVec3> = positions
        .iter()
        .map(|p| p.to_array().map(on_grid).into())
        .collect();
    fs::write(dir.join("ball.obj"), obj_text(&local, &faces)).unwrap();
    let c = FAR_CENTRE;
    let meshes = format!(
        "[[mesh]]\nname = \"ball\"\npath = \"ball.obj\"\n[[instance]]\nmesh = \"ball\"\n\
         translation = [{:?}, {:?}, {:?}]\n",
        c.x, c.y, c.z
    );
    fs::write(dir.join("far_instanced.toml"), far_icosphere_scene(&meshes)).unwrap();
}

#[test]
fn a_far_baked_icosphere_is_covered_and_exact_on_both_paths() {
    assert_exact_on_both_paths(far_baked_icosphere, "far_baked.toml");
}

#[test]
fn a_far_instanced_icosphere_is_covered_and_exact_on_both_paths() {
    assert_exact_on_both_paths(far_instanced_icosphere, "far_instanced.toml");
}

/// The bumpy sphere `r = 1 + 0.06 sin5ϑ cos7φ` about `centre`, `rings × 2·rings` segments (as
/// `make_sphere.py` makes the 1M one), its vertices in `f64`.
fn bumpy_sphere(centre: DVec3, rings: usize) -> (Vec<DVec3>, Vec<[usize; 3]>) {
    use std::f64::consts::PI;
    let segments = 2 * rings;
    let mut positions = vec![centre + DVec3::Y];
    for i in 1..rings {
        let polar = PI * i as f64 / rings as f64;
        for j in 0..segments {
            let azimuth = 2.0 * PI * j as f64 / segments as f64;
            let r = 1.0 + 0.06 * (5.0 * polar).sin() * (7.0 * azimuth).cos();
            let (sin, cos) = polar.sin_cos();
            positions.push(centre + r * DVec3::new(sin * azimuth.cos(), cos, -sin * azimuth.sin()));
        }
    }
    positions.push(centre - DVec3::Y);
    let ring = |i: usize, j: usize| 1 + i * segments + j % segments;
    let south = positions.len() - 1;
    let mut faces = Vec::new();
    for j in 0..segments {
        faces.push([0, ring(0, j), ring(0, j + 1)]);
        faces.push([south, ring(rings - 2, j + 1), ring(rings - 2, j)]);
        for i in 0..rings - 2 {
            faces.push([ring(i, j), ring(i + 1, j), ring(i + 1, j + 1)]);
            faces.push([ring(i, j), ring(i + 1, j + 1), ring(i, j + 1)]);
        }
    }
    (positions, faces)
}

/// Writes a bumpy sphere and a ground 10⁻² below the eye as OBJs of 17-digit decimals, none of
/// them exact in `f32` (the ground's height `-0.3` among them); returns the OBJs' triangles.
fn decimal_objs(dir: &Path) -> Vec<Vec<[DVec3; 3]>> {
    let ground = (
        [
            (-1000.3, -999.7),
            (1000.1, -999.9),
            (999.9, 1000.3),
            (-999.7, 1000.1),
        ]
        .map(|(x, z)| DVec3::new(x, -0.3, z))
        .to_vec(),
        vec![[0, 2, 1], [0, 3, 2]],
    );
    let ball = bumpy_sphere(DVec3::new(0.2, 0.8, -3.5), 24);
    let meshes = [("ground", ground), ("ball", ball)];
    let mut scene = String::from(
        "[camera]\nposition = [0.0, -0.29, 0.0]\nlook_at = [0.2, 0.5, -3.5]\nfov_y_deg = 50.0\n\
         [image]\nwidth = 320\nheight = 240\n",
    );
    for (name, (positions, faces)) in &meshes {
        fs::write(dir.join(format!("{name}.obj")), obj_text(positions, faces)).unwrap();
        scene += &format!(
            "[[mesh]]\nname = \"{name}\"\npath = \"{name}.obj\"\n[[instance]]\nmesh = \"{name}\"\n"
        );
    }
    fs::write(dir.join("decimals.toml"), scene).unwrap();
    meshes
        .iter()
        .map(|(_, (positions, faces))| faces.iter().map(|f| f.map(|v| positions[v])).collect())
        .collect()
}

/// The depths of both paths are those of the OBJs' own numbers: the brute force runs on the
/// meshes as loaded, so first their parsed vertices must be the file's, triangle by triangle.
#[test]
fn depths_are_exact_to_the_decimals_of_the_objs() {
    let dir = tempfile::tempdir().unwrap();
    let written = decimal_objs(dir.path());
    let scene = Scene::load(&dir.path().join("decimals.toml")).unwrap();
    for (mesh, triangles) in scene.meshes.iter().zip(&written) {
        let parsed: Vec<[DVec3; 3]> = (0..mesh.triangles.len())
            .map(|i| mesh.parsed_triangle_vertices(i))
            .collect();
        assert_eq!(&parsed, triangles, "mesh '{}'", mesh.name);
        let rounded = (parsed.iter().flatten()).filter(|p| p.as_vec3().as_dvec3() != **p);
        assert_eq!(
            rounded.count(),
            3 * parsed.len(),
            "no vertex is exact in f32"
        );
    }
    assert_exact_on_both_paths(|dir| drop(decimal_objs(dir)), "decimals.toml");
    // Both take the depth of a triangle by the one formula on the same numbers: where they hit
    // the same triangle, the same bits.
    let [ray, raster] = ["render", "raster"].map(|command| {
        let args = [command, "decimals.toml", "-q", "-o", "d.exr"];
        quatrace_ok(dir.path(), &[&args[..], &["--channels", "Z,id"]].concat());
        read_exr(&dir.path().join("d.exr"))
    });
    let ids = |image: &Exr, k: usize| (image.id("id.instance")[k], image.id("id.primitive")[k]);
    let same_triangle: Vec<usize> = (0..ray.channel("Z").len())
        .filter(|&k| ray.channel("Z")[k].is_finite() && ids(&ray, k) == ids(&raster, k))
        .collect();
    assert!(same_triangle.len() > 320 * 240 / 6);
    for k in same_triangle {
        assert_eq!(
            ray.channel("Z")[k].to_bits(),
            raster.channel("Z")[k].to_bits(),
            "pixel {k}"
        );
    }
}

#[test]
fn sunk_cubes_on_a_huge_ground_have_exact_depths_on_both_paths() {
    assert_exact_on_both_paths(sunk_cubes, "sunk.toml");
}

#[test]
fn a_tiny_far_sphere_is_covered_and_exact_on_both_paths() {
    assert_exact_on_both_paths(far_tiny_sphere, "far.toml");
}

/// What one path's image does against the `f64` brute force.
#[derive(Debug, Default)]
struct Agreement {
    /// Pixels covered by the path or by the brute force only.
    edge_pixels: usize,
    /// Pixels covered by both whose depths are further apart than 2 ulps.
    wrong_depths: usize,
    /// The largest relative depth error over the pixels covered by both.
    worst_error: f64,
    /// Pixels covered by both.
    compared: usize,
}

impl Agreement {
    /// The path's `A` and `Z` channels against the brute force's depths.
    fn of(image: &Exr, truth: &[Option<f64>]) -> Self {
        let mut agreement = Self::default();
        for (k, truth) in truth.iter().enumerate() {
            let covered = image.channel("A")[k] == 1.0;
            let Some(truth) = truth.filter(|_| covered) else {
                // A pixel centre exactly on a silhouette edge may count as covered in f32 only.
                agreement.edge_pixels += usize::from(covered || truth.is_some());
                continue;
            };
            let error = (f64::from(image.channel("Z")[k]) - truth).abs() / truth;
            agreement.worst_error = agreement.worst_error.max(error);
            agreement.wrong_depths += usize::from(error > 2.0 * f64::from(f32::EPSILON));
            agreement.compared += 1;
        }
        agreement
    }
}

/// Both paths cover the same pixels as each other and (but for a few silhouette pixels) as the
/// `f64` brute force, with depths within 2 ulps of its.
fn assert_exact_on_both_paths(write: fn(&Path), name: &str) {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path());
    let scene = Scene::load(&dir.path().join(name)).unwrap();
    let truth = brute_force_depths(&scene);
    let [ray, raster] = ["render", "raster"].map(|command| {
        quatrace_ok(
            dir.path(),
            &[command, name, "-q", "-o", "d.exr", "--channels", "A,Z"],
        );
        read_exr(&dir.path().join("d.exr"))
    });
    let differing = (ray.channel("A").iter().zip(raster.channel("A")))
        .filter(|(a, b)| a != b)
        .count();
    let [ray, raster] = [ray, raster].map(|image| Agreement::of(&image, &truth));
    let exact = |a: &Agreement| a.wrong_depths == 0 && a.edge_pixels <= 4;
    assert!(
        differing == 0 && exact(&ray) && exact(&raster),
        "{name}: {differing} pixels covered by one path only; against the f64 brute force, \
         render: {ray:?}, raster: {raster:?}"
    );
    for agreement in [ray, raster] {
        assert!(
            agreement.compared > 320 * 240 / 6,
            "{name}: {} pixels compared",
            agreement.compared
        );
    }
}
