//! Scene parsing: the documented keys and forms, and errors that name the file and field.

use super::*;
use crate::quat::Quaternion;
use glam::DVec3;

fn parse(text: &str) -> Result<Scene, SceneError> {
    Scene::from_toml(text, Path::new("test.toml"), Path::new("."))
}

fn error(text: &str) -> String {
    parse(text)
        .expect_err("the scene must be refused")
        .to_string()
}

const CUBE: &str = "[[mesh]]\nname = \"c\"\nbuiltin = \"cube\"\n";

#[test]
fn default_scene_parses_without_warnings() {
    let scene = Scene::default_scene().unwrap();
    assert!(scene.instances.len() >= 5);
    assert!(scene.warnings.is_empty(), "{:?}", scene.warnings);
}

#[test]
fn documented_example_parses_with_exact_meanings() {
    let scene = parse(&format!(
        "[camera]\nposition = [0.0, 1.0, 5.0]\nrotation = [0.0, 0.0, 0.0, 1.0]\nfov_y_deg = 45.0\ntheta_deg = 90.0\n\
         [image]\nwidth = 640\nheight = 480\n{CUBE}\
         [[instance]]\nmesh = \"c\"\ntranslation = [1.0, 2.0, 3.0]\nrotation = [0.0, 0.0, 0.0, 1.0]\nscale = [1.0, 2.0, 3.0]\n"
    ))
    .unwrap();
    let c = &scene.camera;
    assert_eq!(c.position, DVec3::new(0.0, 1.0, 5.0));
    assert_eq!((c.width, c.height), (640, 480));
    assert!((c.fov_y - 45f64.to_radians()).abs() < 1e-15);
    assert_eq!(c.view_normal(), DVec3::NEG_Z);
    let t = scene.instances[0].transform;
    assert_eq!(t.translation, DVec3::new(1.0, 2.0, 3.0));
    assert_eq!(t.scale, DVec3::new(1.0, 2.0, 3.0));
}

#[test]
fn three_orientation_forms_agree() {
    let with = |orientation: &str| {
        parse(&format!(
            "[camera]\nposition = [0, 0, 0]\n{orientation}\n{CUBE}"
        ))
        .unwrap()
        .camera
    };
    // A quarter turn about +Y: the camera looks down −X.
    let s = std::f64::consts::FRAC_1_SQRT_2;
    let by_rotation = with(&format!("rotation = [0.0, {s}, 0.0, {s}]"));
    let by_axis = with("axis = [0, 2, 0]\nangle_deg = 90");
    let by_look_at = with("look_at = [-5, 0, 0]\nup = [0, 1, 0]");
    for c in [&by_rotation, &by_axis, &by_look_at] {
        assert!((c.view_normal() - DVec3::NEG_X).length() < 1e-12);
        assert!((c.up() - DVec3::Y).length() < 1e-12);
    }
}

#[test]
fn scale_may_be_one_number_and_integers_are_numbers() {
    let scene = parse(&format!(
        "{CUBE}[[instance]]\nmesh = \"c\"\nscale = 2\ntranslation = [1, 2, 3]\n"
    ))
    .unwrap();
    assert_eq!(scene.instances[0].transform.scale, DVec3::splat(2.0));
    assert_eq!(
        scene.instances[0].transform.translation,
        DVec3::new(1.0, 2.0, 3.0)
    );
}

#[test]
fn non_unit_quaternion_is_renormalised_with_a_warning() {
    let scene = parse(&format!(
        "{CUBE}[[instance]]\nmesh = \"c\"\nrotation = [0, 0, 0, 2]\n"
    ))
    .unwrap();
    assert_eq!(scene.instances[0].transform.rotation, Quaternion::IDENTITY);
    assert_eq!(scene.warnings.len(), 1);
    assert!(
        scene.warnings[0].contains("instance[0].rotation"),
        "{}",
        scene.warnings[0]
    );
}

#[test]
fn missing_camera_frames_the_scene() {
    let scene = parse(&format!(
        "{CUBE}[[instance]]\nmesh = \"c\"\ntranslation = [10, 0, 0]\n"
    ))
    .unwrap();
    let c = &scene.camera;
    let to_centre = (DVec3::new(10.0, 0.0, 0.0) - c.position).normalize();
    assert!(c.view_normal().dot(to_centre) > 0.999_999);
}

#[test]
fn errors_name_file_and_field() {
    let cases: &[(&str, &str)] = &[
        ("[camera]\nposition = [0, 0]\n", "line 2"),
        ("[camera]\nposition = [0, 0, 0]\nfovy = 3\n", "fovy"),
        ("[camera]\nposition = [0, 0, nan]\n", "camera.position"),
        ("[camera]\nposition = [0, 0, 0]\nrotation = [0, 0, 0, 0]\n", "camera.rotation"),
        ("[camera]\nposition = [0, 0, 0]\nrotation = [0, 0, 0, 1e-320]\n", "camera.rotation"),
        ("[camera]\nposition = [0, 0, 0]\nrotation = [0, 0, inf, 1]\n", "camera.rotation"),
        ("[camera]\nposition = [0, 0, 0]\nlook_at = [0, 0, 0]\n", "camera.look_at"),
        ("[camera]\nposition = [0, 0, 0]\nlook_at = [0, 5, 0]\n", "camera.up"),
        ("[camera]\nposition = [0, 0, 0]\ntheta_deg = 0\n", "camera.theta_deg"),
        ("[camera]\nposition = [0, 0, 0]\ntheta_deg = 180\n", "camera.theta_deg"),
        ("[camera]\nposition = [0, 0, 0]\nfov_y_deg = -1\n", "camera.fov_y_deg"),
        ("[camera]\nposition = [0, 0, 0]\nfov_y_deg = 180\n", "camera.fov_y_deg"),
        ("[camera]\nposition = [0, 0, 0]\naxis = [0, 1, 0]\n", "camera.angle_deg"),
        ("[camera]\nposition = [0, 0, 0]\nrotation = [0, 0, 0, 1]\naxis = [0, 1, 0]\nangle_deg = 3\n", "camera"),
        ("[image]\nwidth = 0\nheight = 10\n", "image.width"),
        ("[image]\nwidth = 10\nheight = 99999\n", "image.height"),
        ("[image]\nwidth = 30000\nheight = 30000\n", "image.width"),
        ("[image]\nwidth = -3\nheight = 10\n", "line 2"),
        ("[[instance]]\nmesh = \"nope\"\n", "instance[0].mesh"),
        ("[[mesh]]\nname = \"a\"\nbuiltin = \"cube\"\n[[mesh]]\nname = \"a\"\nbuiltin = \"cube\"\n", "mesh[1].name"),
        ("[[mesh]]\nname = \"a\"\nbuiltin = \"teapot\"\n", "mesh[0].builtin"),
        ("[[mesh]]\nname = \"a\"\n", "mesh[0]"),
        ("[[mesh]]\nname = \"a\"\npath = \"missing.obj\"\n", "missing.obj"),
        ("[[mesh]]\nname = \"a\"\nbuiltin = \"sphere\"\nsegments = 100000\n", "mesh[0].segments"),
        (&format!("{CUBE}[[instance]]\nmesh = \"c\"\nscale = [1, 0, 1]\n"), "instance[0].scale"),
        (&format!("{CUBE}[[instance]]\nmesh = \"c\"\ntranslation = [1e30, 0, 0]\n"), "instance[0].translation"),
        (&format!("{CUBE}[[instance]]\nmesh = \"c\"\nscale = 1e14\ntranslation = [9.5e14, 0, 0]\n"), "instance[0]"),
        (&format!("{CUBE}[[instance]]\nmesh = \"c\"\nup = [0, 1, 0]\n"), "instance[0].up"),
        ("this is not toml", "line 1"),
    ];
    for (text, location) in cases {
        let message = error(text);
        assert!(message.starts_with("test.toml: "), "{message}");
        assert!(
            message.contains(location),
            "expected '{location}' in: {message}"
        );
    }
}

/// A file large enough to have its `[[instance]]` tables (or the elements of its inline array)
/// parsed in batches gives exactly the scene of the same instances as one inline array under a
/// quoted key (which is parsed whole), key frames and all; and an error deep in it keeps its line,
/// column and instance index.
#[test]
fn large_files_parsed_in_batches_equal_whole_parses() {
    let count = 20_000;
    let (mut tables, mut inline) = (String::from(CUBE), String::from("\"instance\" = [\n"));
    for k in 0..count {
        let t = format!("[{}.5, {}, -{}]", k % 97, k % 13, k / 97);
        tables += &format!(
            "[[instance]]\nmesh = \"c\"\ntranslation = {t}\nangle_deg = {k}\naxis = [0, 1, 0]\n"
        );
        inline +=
            &format!("  {{ mesh = \"c\", translation = {t}, angle_deg = {k}, axis = [0, 1, 0]");
        if k % 1000 == 0 {
            tables += "[[instance.keyframes]]\nframe = 0\ntranslation = [0, 0, 0]\n\
                       [[instance.keyframes]]\nframe = 10\ntranslation = [1, 2, 3]\n";
            inline += ", keyframes = [{ frame = 0, translation = [0, 0, 0] }, \
                       { frame = 10, translation = [1, 2, 3] }]";
        }
        inline += " },\n";
    }
    inline += "]\n[camera]\nposition = [0, 0, 50]\n";
    inline += CUBE;
    tables += "[camera]\nposition = [0, 0, 50]\n";
    assert!(tables.len() > super::toml_batches::SPLIT_ABOVE_BYTES);
    let unquoted = inline.replacen("\"instance\"", "instance", 1);
    let batched_inline = super::toml_batches::split(&unquoted, "instance").unwrap();
    assert_eq!(batched_inline.blocks.len(), count);
    assert!(super::toml_batches::split(&inline, "instance")
        .unwrap()
        .blocks
        .is_empty());
    let (batched, whole) = (parse(&tables).unwrap(), parse(&inline).unwrap());
    assert_eq!(batched.instances.len(), count);
    assert_eq!(batched.instances, whole.instances);
    let batched_inline = parse(&unquoted).unwrap();
    assert_eq!(batched_inline.instances, whole.instances);
    assert_eq!(
        format!("{:?}", batched_inline.animation),
        format!("{:?}", whole.animation)
    );
    assert_eq!(batched.animation.instances.len(), 20);
    assert_eq!(
        format!("{:?}", batched.animation),
        format!("{:?}", whole.animation)
    );
    assert_eq!(batched.camera, whole.camera);
    // A type error in the 15 000th table, and an unknown mesh in the 17 000th.
    let bad = tables.replacen(
        "[[instance]]\nmesh = \"c\"\ntranslation = [62.5, 11, -154]",
        "[[instance]]\nmesh = 3\ntranslation = [62.5, 11, -154]",
        1,
    );
    let line = bad[..bad.find("mesh = 3").unwrap()].matches('\n').count() + 1;
    let message = parse(&bad).unwrap_err().to_string();
    assert!(
        message.contains(&format!("line {line}, column 8")),
        "{message}"
    );
    let unknown = tables.replacen(
        "[[instance]]\nmesh = \"c\"\ntranslation = [25.5, 9, -175]",
        "[[instance]]\nmesh = \"nothing\"\ntranslation = [25.5, 9, -175]",
        1,
    );
    let message = parse(&unknown).unwrap_err().to_string();
    assert!(message.contains("instance[17000].mesh"), "{message}");
}

/// Camera key frames of a large file, tables or an inline array, parsed in batches, equal the same
/// keys as an inline array under a quoted key (parsed whole); an error in either keeps its line
/// and column.
#[test]
fn large_files_of_camera_keys_parsed_in_batches_equal_whole_parses() {
    let mut tables = format!("{CUBE}[[instance]]\nmesh = \"c\"\n[camera]\nposition = [0, 0, 5]\n");
    let mut inline = tables.clone() + "\"keyframes\" = [\n";
    for k in 0..30_000 {
        let p = format!("[{}, 0.5, 5]", k % 7);
        tables += &format!("[[camera.keyframes]]\nframe = {k}\nposition = {p}\n");
        inline += &format!("  {{ frame = {k}, position = {p} }},\n");
    }
    inline += "]\n";
    assert!(tables.len() > super::toml_batches::SPLIT_ABOVE_BYTES);
    let unquoted = inline.replacen("\"keyframes\"", "keyframes", 1);
    let (batched, whole) = (parse(&tables).unwrap(), parse(&inline).unwrap());
    assert_eq!(batched.animation.frames(), Some((0.0, 29_999.0)));
    let batched_inline = parse(&unquoted).unwrap();
    for scene in [&batched, &batched_inline] {
        assert_eq!(
            format!("{:?}", scene.animation),
            format!("{:?}", whole.animation)
        );
    }
    for (text, bad_key, column) in [
        (&tables, "frame = 20000\n", 9),
        (&unquoted, "{ frame = 20000,", 13),
    ] {
        let bad = text.replacen(bad_key, &bad_key.replace("20000", "\"x\""), 1);
        let line = bad[..bad.find("\"x\"").unwrap()].matches('\n').count() + 1;
        let message = parse(&bad).unwrap_err().to_string();
        assert!(
            message.contains(&format!("line {line}, column {column}")),
            "{message}"
        );
    }
}

/// The key frames of an `[[instance]]` table larger than a batch, as `[[instance.keyframes]]`
/// tables or an inline array, are parsed in batches of their own and equal the same keys under a
/// quoted key (parsed whole with their table); an error among them keeps its line and column, and
/// a bad key its index.
#[test]
fn the_keys_of_a_large_instance_parsed_in_batches_equal_whole_parses() {
    let head = format!("{CUBE}[camera]\nposition = [0, 0, 50]\n[[instance]]\nmesh = \"c\"\n");
    let second = "[[instance]]\nmesh = \"c\"\ntranslation = [2, 0, 0]\n";
    let (mut tables, mut inline) = (head.clone(), head + "keyframes = [\n");
    for k in 0..30_000 {
        let t = format!("[{}, 0.5, {}]", k % 7, k % 3);
        tables += &format!("[[instance.keyframes]]\nframe = {k}\ntranslation = {t}\n");
        inline += &format!("  {{ frame = {k}, translation = {t} }},\n");
    }
    tables += second;
    inline += "]\n";
    inline += second;
    assert!(tables.len() > super::toml_batches::SPLIT_ABOVE_BYTES);
    let whole = parse(&inline.replacen("keyframes = [", "\"keyframes\" = [", 1)).unwrap();
    assert_eq!(whole.animation.frames(), Some((0.0, 29_999.0)));
    for text in [&tables, &inline] {
        let batched = parse(text).unwrap();
        assert_eq!(batched.instances, whole.instances);
        assert_eq!(
            format!("{:?}", batched.animation),
            format!("{:?}", whole.animation)
        );
    }
    for (text, bad_key, column) in [
        (&tables, "frame = 20000\n", 9),
        (&inline, "{ frame = 20000,", 13),
    ] {
        let bad = text.replacen(bad_key, &bad_key.replace("20000", "\"x\""), 1);
        let line = bad[..bad.find("\"x\"").unwrap()].matches('\n').count() + 1;
        let message = parse(&bad).unwrap_err().to_string();
        assert!(
            message.contains(&format!("line {line}, column {column}")),
            "{message}"
        );
        let late = text.replacen(bad_key, &bad_key.replace("20000", "2"), 1);
        let message = parse(&late).unwrap_err().to_string();
        assert!(
            message.contains("instance[0].keyframes[20000].frame"),
            "{message}"
        );
    }
}

/// The `f32` of a parsed `f64` is the `f32` parse of the decimal itself ([`positions_from_parsed`]'s
/// claim), on decimals of 1 to 8 significant digits at every scale and on the shortest decimals of
/// `f32`s, near halfway points between `f32`s too.
#[test]
fn positions_from_parsed_round_as_an_f32_parse_does() {
    use proptest::test_runner::{RngAlgorithm, TestRng};
    use rand::RngExt;
    let mut rng = TestRng::deterministic_rng(RngAlgorithm::ChaCha);
    let mut decimals = Vec::new();
    for _ in 0..200_000 {
        let bits: u64 = rng.random();
        let digits = 1 + (bits % 8) as u32;
        let mantissa = (bits >> 8) % 10u64.pow(digits);
        let exponent = ((bits >> 40) % 80) as i32 - 45;
        decimals.push(format!("{mantissa}e{exponent}"));
        let float = f32::from_bits((bits >> 32) as u32 & 0x7f7f_ffff);
        decimals.push(format!("{float:?}"));
        // An f32 halfway point, rounded to 8 digits.
        let halfway = (f64::from(float) + f64::from(float.next_up())) / 2.0;
        decimals.push(format!("{halfway:.7e}"));
    }
    let parsed: Vec<DVec3> = (decimals.iter())
        .map(|d| DVec3::splat(d.parse().unwrap()))
        .collect();
    let (positions, _) = positions_from_parsed(parsed);
    for (decimal, position) in decimals.iter().zip(positions) {
        assert_eq!(position.x, decimal.parse::<f32>().unwrap(), "{decimal}");
    }
}

/// A mesh keeps no `f64` copy when every parsed position is exactly an `f32`.
#[test]
fn exact_positions_are_kept_once() {
    let exact = vec![
        DVec3::new(0.5, -3.0, 1e6),
        DVec3::new(0.1f32 as f64, 0.0, -0.0),
    ];
    let (positions, parsed) = positions_from_parsed(exact);
    assert_eq!(
        positions,
        [Vec3::new(0.5, -3.0, 1e6), Vec3::new(0.1, 0.0, -0.0)]
    );
    assert!(parsed.is_empty());
    let (_, parsed) = positions_from_parsed(vec![DVec3::new(0.1, 0.0, 0.0)]);
    assert_eq!(parsed, [DVec3::new(0.1, 0.0, 0.0)]);
}
