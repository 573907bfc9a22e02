//! Lights, shadows, mirrors and pixel samples through the CLI, against values computed here.

mod common;
use common::*;
use glam::DVec3;
use quatrace::scene::Scene;
use std::fs;
use std::path::Path;

/// Renders `toml` (written to `dir/s.toml`) with `extra` flags into `dir/NAME` and reads it back.
fn render(dir: &Path, toml: &str, name: &str, extra: &[&str]) -> Exr {
    fs::write(dir.join("s.toml"), toml).unwrap();
    let mut args = vec!["render", "s.toml", "-o", name, "-q"];
    args.extend_from_slice(extra);
    quatrace_ok(dir, &args);
    read_exr(&dir.join(name))
}

/// The pixel whose centre ray sees the world point `p`, from the scene file's own camera.
fn pixel_of(dir: &Path, p: DVec3) -> usize {
    let scene = Scene::load(&dir.join("s.toml")).unwrap();
    let camera = &scene.camera;
    let (x, y) = camera.raster_from_mass_point(camera.project(p)).unwrap();
    y as usize * camera.width as usize + x as usize
}

/// A grey ground seen from straight above, a box standing on it, and a directional light at 45°
/// in the xy plane: no environment, so a shadowed ground pixel is exactly black and a lit one is
/// base × radiance × cos 45°.
const SHADOW_SCENE: &str =
    "[camera]\nposition = [0, 12, 0]\nlook_at = [0, 0, 0]\nup = [0, 0, -1]\n\
    [image]\nwidth = 160\nheight = 120\n\
    [[mesh]]\nname = \"ground\"\nbuiltin = \"plane\"\ncolor = [0.5, 0.5, 0.5]\n\
    [[mesh]]\nname = \"box\"\nbuiltin = \"cube\"\n\
    [[instance]]\nmesh = \"ground\"\nscale = [6, 1, 6]\n\
    [[instance]]\nmesh = \"box\"\ntranslation = [0, 1.5, 0]\nscale = 0.5\n\
    [[light]]\ntype = \"directional\"\ndirection = [1, -1, 0]\nintensity = 2.0\n";

#[test]
fn a_directional_light_shades_by_cosine_and_casts_an_exact_shadow() {
    let dir = tempfile::tempdir().unwrap();
    let exr = render(dir.path(), SHADOW_SCENE, "o.exr", &[]);
    let (r, a) = (exr.channel("R"), exr.channel("A"));
    // The box spans x, z in [-0.5, 0.5] at heights 1..2: its shadow falls on x in [1, 2.5].
    let shadowed = pixel_of(dir.path(), DVec3::new(1.6, 0.0, 0.0));
    let lit = pixel_of(dir.path(), DVec3::new(-2.0, 0.0, 1.0));
    assert_eq!((a[shadowed], a[lit]), (1.0, 1.0));
    assert_eq!(r[shadowed], 0.0, "in the shadow");
    let expected = 0.5 * 2.0 * std::f64::consts::FRAC_1_SQRT_2;
    assert!(
        (f64::from(r[lit]) - expected).abs() < 1e-6,
        "{} vs {expected}",
        r[lit]
    );
}

/// A unit cube about the origin whose faces have material `glass` of `glass.mtl`.
const GLASS_CUBE_OBJ: &str = "mtllib glass.mtl\nusemtl glass\n\
    v -1 -1 -1\nv 1 -1 -1\nv 1 1 -1\nv -1 1 -1\nv -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1\n\
    f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\n\
    f 4 7 3\nf 4 8 7\nf 1 5 8\nf 1 8 4\nf 2 3 7\nf 2 7 6\n";

/// The box of [`SHADOW_SCENE`] made see-through (`d 0.25`): the shadow ray from the ground
/// crosses two of its faces, so the shadow receives exactly 0.75² of the light; an opaque box
/// (`d 1`) blocks it all.
#[test]
fn a_see_through_surface_lets_one_minus_d_of_the_light_through_each_face() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("glass.obj"), GLASS_CUBE_OBJ).unwrap();
    let scene = SHADOW_SCENE.replace("builtin = \"cube\"", "path = \"glass.obj\"");
    let lit = 0.5 * 2.0 * std::f64::consts::FRAC_1_SQRT_2;
    for (d, share) in [(0.25, 0.75 * 0.75), (1.0, 0.0)] {
        fs::write(
            dir.path().join("glass.mtl"),
            format!("newmtl glass\nKd 1 1 1\nd {d}\n"),
        )
        .unwrap();
        let exr = render(dir.path(), &scene, "o.exr", &[]);
        let shadowed = pixel_of(dir.path(), DVec3::new(1.6, 0.0, 0.0));
        let r = f64::from(exr.channel("R")[shadowed]);
        assert!(
            (r - lit * share).abs() < 1e-6,
            "d {d}: {r} vs {}",
            lit * share
        );
    }
}

/// A perfect mirror (reflectance 1) under an environment only: every pixel that sees the mirror
/// shows the environment in the direction `N d N`, the reflection sandwich of its ray.
#[test]
fn a_perfect_mirror_shows_the_environment_along_the_reflected_ray() {
    let dir = tempfile::tempdir().unwrap();
    let toml =
        "[camera]\nposition = [0, 3, 6]\nlook_at = [0, 0, 0]\n[image]\nwidth = 120\nheight = 80\n\
        [[mesh]]\nname = \"floor\"\nbuiltin = \"plane\"\n\
        [[instance]]\nmesh = \"floor\"\nscale = [50, 1, 50]\nreflectance = 1.0\n\
        [environment]\ntop = [0, 0, 1]\nbottom = [1, 0, 0]\n";
    let exr = render(dir.path(), toml, "o.exr", &[]);
    let scene = Scene::load(&dir.path().join("s.toml")).unwrap();
    let camera = &scene.camera;
    let (mut checked, b, a) = (0, exr.channel("B"), exr.channel("A"));
    for j in 0..camera.height {
        for i in 0..camera.width {
            let k = (j * camera.width + i) as usize;
            let d = camera.pixel_ray_direction(i, j).normalize();
            let reflected = d - 2.0 * d.dot(DVec3::Y) * DVec3::Y;
            let expected = if a[k] == 1.0 {
                (reflected.y + 1.0) / 2.0
            } else {
                (d.y + 1.0) / 2.0
            };
            assert!(
                (f64::from(b[k]) - expected).abs() < 1e-6,
                "({i}, {j}): {} vs {expected}",
                b[k]
            );
            checked += usize::from(a[k] == 1.0);
        }
    }
    assert!(checked > 2000, "{checked} mirror pixels");
}

/// More samples change the colour only: Z, the normal and the ids are the pixel-centre ray's.
/// And the samples are the same at any thread count.
#[test]
fn samples_per_pixel_change_colour_only_and_do_not_depend_on_threads() {
    let dir = tempfile::tempdir().unwrap();
    let lit = quatrace::scene::DEFAULT_SCENE;
    let size = ["--width", "96", "--height", "54"];
    let one = render(
        dir.path(),
        lit,
        "one.exr",
        &[&size[..], &["--spp", "1"]].concat(),
    );
    let many = render(
        dir.path(),
        lit,
        "many.exr",
        &[&size[..], &["--spp", "9", "--threads", "1"]].concat(),
    );
    for channel in ["Z", "A", "N.X", "N.Y", "N.Z"] {
        assert_eq!(one.channel(channel), many.channel(channel), "{channel}");
    }
    for id in ["id.instance", "id.primitive"] {
        assert_eq!(one.id(id), many.id(id), "{id}");
    }
    assert_ne!(
        one.channel("R"),
        many.channel("R"),
        "anti-aliasing and soft shadows"
    );
    render(
        dir.path(),
        lit,
        "seven.exr",
        &[&size[..], &["--spp", "9", "--threads", "7"]].concat(),
    );
    assert_eq!(
        fs::read(dir.path().join("many.exr")).unwrap(),
        fs::read(dir.path().join("seven.exr")).unwrap()
    );
}

/// The textured floor of `scenes/meshes/floor.obj` (map_Kd tiles checker.png four times each
/// way) seen from straight above under a uniform white sky and no light: each pixel well inside a
/// checker square shows that square's texel colour exactly (sRGB decoded to linear).
#[test]
fn a_texture_is_mapped_through_the_obj_uvs() {
    let dir = tempfile::tempdir().unwrap();
    let floor = scenes_dir().join("meshes/floor.obj");
    let toml = format!(
        "[camera]\nposition = [0, 10, 0]\nlook_at = [0, 0, 0]\nup = [0, 0, -1]\n\
         [image]\nwidth = 200\nheight = 150\n[environment]\ncolor = [1, 1, 1]\n\
         [[mesh]]\nname = \"floor\"\npath = \"{}\"\n[[instance]]\nmesh = \"floor\"\nscale = [3, 1, 3]\n",
        floor.display()
    );
    let exr = render(dir.path(), &toml, "o.exr", &[]);
    let scene = Scene::load(&dir.path().join("s.toml")).unwrap();
    let camera = &scene.camera;
    let linear = |c: f64| {
        let c = c / 255.0;
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    };
    let (r, a) = (exr.channel("R"), exr.channel("A"));
    let mut checked = [0, 0];
    for j in 0..camera.height {
        for i in 0..camera.width {
            let k = (j * camera.width + i) as usize;
            if a[k] != 1.0 {
                continue;
            }
            let d = camera.pixel_ray_direction(i, j);
            let p = camera.position + d * (-camera.position.y / d.y);
            // floor.obj: x, z in [-1, 1] → u = 2(x + 1), v = 2(1 − z); here scaled by 3.
            let (u, v) = (2.0 * (p.x / 3.0 + 1.0), 2.0 * (1.0 - p.z / 3.0));
            let (tx, ty) = ((u.rem_euclid(1.0)) * 64.0, (1.0 - v).rem_euclid(1.0) * 64.0);
            let inside = |t: f64| (t % 8.0) > 1.5 && (t % 8.0) < 6.5;
            if !(inside(tx) && inside(ty)) {
                continue;
            }
            let cream = ((tx / 8.0) as usize + (ty / 8.0) as usize).is_multiple_of(2);
            let expected = linear(if cream { 230.0 } else { 40.0 });
            assert!(
                (f64::from(r[k]) - expected).abs() < 1e-5,
                "({i}, {j}): {} vs {expected}",
                r[k]
            );
            checked[usize::from(cream)] += 1;
        }
    }
    assert!(checked[0] > 1000 && checked[1] > 1000, "{checked:?}");
}

/// One triangle with UVs in material `t`.
const ONE_TEXTURED_TRIANGLE: &str =
    "usemtl t\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n";

/// Writes `dir/m.mtl` and `dir/m.obj`, whose `body` follows its `mtllib m.mtl` line.
fn write_mesh(dir: &Path, mtl: &str, body: &str) {
    fs::write(dir.join("m.mtl"), mtl).unwrap();
    fs::write(dir.join("m.obj"), format!("mtllib m.mtl\n{body}")).unwrap();
}

/// A missing texture is a warning naming it; the surface keeps its `Kd`.
#[test]
fn a_missing_texture_is_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    write_mesh(
        dir.path(),
        "newmtl t\nKd 1 0 0\nmap_Kd nowhere.png\n",
        ONE_TEXTURED_TRIANGLE,
    );
    let stderr = quatrace_ok(dir.path(), &["render", "m.obj", "-o", "m.exr", "-q"]);
    assert!(
        stderr.contains("warning: ") && stderr.contains("nowhere.png"),
        "{stderr}"
    );
}

/// An MTL value out of range is a warning naming the file, the material and the key; the default
/// takes its place and the render goes on.
#[test]
fn an_out_of_range_material_value_is_a_warning_naming_its_key() {
    let dir = tempfile::tempdir().unwrap();
    write_mesh(
        dir.path(),
        "newmtl odd\nKd nan 0 0\nKs -1 0 0\nNs -3\nd 1.5\n",
        "usemtl odd\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    );
    let stderr = quatrace_ok(dir.path(), &["render", "m.obj", "-o", "m.exr", "-q"]);
    for key in ["Kd [NaN", "Ks [-1.0", "Ns -3.0", "d 1.5"] {
        assert!(
            stderr.contains(&format!("m.obj: mesh 'm': material 'odd': {key}")),
            "{key}: {stderr}"
        );
    }
}

/// A PNG whose header claims 60000 × 60000 texels (a few hundred bytes on disk) is refused before
/// anything that size is allocated: an error naming the scene's field when a mesh's `texture`, a
/// warning when an MTL's `map_Kd`.
#[test]
fn an_absurdly_large_texture_is_refused_by_its_header() {
    let dir = tempfile::tempdir().unwrap();
    let file = fs::File::create(dir.path().join("huge.png")).unwrap();
    let mut encoder = png::Encoder::new(file, 60000, 60000);
    encoder.set_color(png::ColorType::Rgb);
    let mut writer = encoder.write_header().unwrap();
    // An empty zlib stream for image data: readers learn the size from the header alone.
    let empty_zlib = [0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01];
    writer.write_chunk(png::chunk::IDAT, &empty_zlib).unwrap();
    drop(writer);
    let toml = "[[mesh]]\nname = \"p\"\nbuiltin = \"plane\"\ntexture = \"huge.png\"\n\
        [[instance]]\nmesh = \"p\"\n";
    fs::write(dir.path().join("s.toml"), toml).unwrap();
    let out = quatrace(dir.path(), &["render", "s.toml", "-o", "o.exr", "-q"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("s.toml: mesh[0].texture") && stderr.contains("60000 × 60000 texels"),
        "{stderr}"
    );
    write_mesh(
        dir.path(),
        "newmtl t\nmap_Kd huge.png\n",
        ONE_TEXTURED_TRIANGLE,
    );
    let stderr = quatrace_ok(dir.path(), &["render", "m.obj", "-o", "m.exr", "-q"]);
    assert!(stderr.contains("60000 × 60000 texels"), "{stderr}");
}

/// Materials naming the same `map_Kd` share one loaded texture (and a missing one is one warning).
#[test]
fn a_texture_named_by_several_materials_is_loaded_once() {
    let dir = tempfile::tempdir().unwrap();
    fs::copy(
        scenes_dir().join("meshes/checker.png"),
        dir.path().join("c.png"),
    )
    .unwrap();
    write_mesh(
        dir.path(),
        "newmtl a\nmap_Kd c.png\nnewmtl b\nKd 1 0 0\nmap_Kd c.png\n\
         newmtl x\nmap_Kd gone.png\nnewmtl y\nmap_Kd gone.png\n",
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\n\
         usemtl a\nf 1/1 2/2 3/3\nusemtl b\nf 1/1 3/3 2/2\n\
         usemtl x\nf 1/1 2/2 3/3\nusemtl y\nf 1/1 3/3 2/2\n",
    );
    let scene = Scene::load(&dir.path().join("m.obj")).unwrap();
    // In the MTL's order: a, b, x, y.
    let textures: Vec<_> = scene.meshes[0]
        .surface
        .materials
        .iter()
        .map(|m| m.diffuse_texture.clone())
        .collect();
    let (a, b) = (textures[0].as_ref().unwrap(), textures[1].as_ref().unwrap());
    assert!(std::sync::Arc::ptr_eq(a, b));
    assert!(textures[2].is_none() && textures[3].is_none());
    let warnings: Vec<_> = scene
        .warnings
        .iter()
        .filter(|w| w.contains("gone.png"))
        .collect();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
}

/// `raster` says, once, that a lit scene's lights, mirrors and samples are the ray tracer's; an
/// unlit scene, or `-q`, gets no note.
#[test]
fn raster_notes_that_lights_are_the_ray_tracers() {
    let dir = tempfile::tempdir().unwrap();
    let size = ["--width", "32", "--height", "16"];
    let note = "note: the rasterizer shades with the headlight";
    let lit = scenes_dir().join("materials.toml");
    let unlit = scenes_dir().join("watertight.toml");
    for (scene, quiet, expected) in [(&lit, false, 1), (&lit, true, 0), (&unlit, false, 0)] {
        let mut args = vec!["raster", scene.to_str().unwrap(), "-o", "r.exr"];
        args.extend_from_slice(&size);
        if quiet {
            args.push("-q");
        }
        let stderr = quatrace_ok(dir.path(), &args);
        assert_eq!(stderr.matches(note).count(), expected, "{args:?}: {stderr}");
    }
}
