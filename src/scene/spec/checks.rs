//! What a TOML scene must be: every value checked (ranges, unit quaternions, paths, budgets) into
//! the scene's parts, each error naming its field (`instance[3].rotation`).

use super::super::budget::{bytes_of, geometry_bytes, mesh_bytes};
use super::super::inversion::{Inversion, InversionError, MAX_INVERTED_TRIANGLES};
use super::super::{
    builtin, obj, InputFile, Instance, InstanceTracks, Key, LoadBudget, Material, Mesh, SceneError,
    Texture, Track, MAX_COORDINATE,
};
use super::super::{Environment, Light, Lighting};
use super::syntax::*;
use super::{MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE, MAX_SAMPLES_PER_PIXEL};
use crate::camera::{look_at_orientation, Camera, LookAtError};
use crate::quat::Quaternion;
use crate::transform::InstanceTransform;
use glam::{DVec3, Vec3};
use std::collections::HashMap;
use std::path::Path;

/// A number for a message: in scientific notation when plain digits would run long.
pub(super) fn readable(x: f64) -> String {
    if x != 0.0 && !(1e-4..1e6).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// Validation context: the file problems are reported against, and the warnings collected.
pub(super) struct Context<'a> {
    pub(super) file: &'a Path,
    pub(super) warnings: Vec<String>,
    /// The files read so far (the scene first).
    pub(super) inputs: Vec<InputFile>,
    /// What loading the OBJs may still take.
    pub(super) budget: LoadBudget,
    /// `--allow-outside-uris`, for a `[[mesh]]`'s glTF file.
    pub(super) allow_outside_uris: bool,
}

impl Context<'_> {
    pub(super) fn error(&self, field: &str, message: impl Into<String>) -> SceneError {
        SceneError::new(self.file, field, message)
    }

    pub(super) fn warn(&mut self, field: &str, message: impl std::fmt::Display) {
        self.warnings
            .push(format!("{}: {field}: {message}", self.file.display()));
    }

    /// A finite number greater than 0.
    pub(super) fn positive(&self, field: &str, value: Number) -> Result<f64, SceneError> {
        let v = self.finite(field, value)?;
        if !(v > 0.0) {
            return Err(self.error(field, format!("must be greater than 0, got {v}")));
        }
        Ok(v)
    }

    pub(super) fn finite(&self, field: &str, value: Number) -> Result<f64, SceneError> {
        let v = f64::from(value);
        if !v.is_finite() {
            return Err(self.error(field, format!("must be a finite number, got {v}")));
        }
        Ok(v)
    }

    pub(super) fn vector(&self, field: &str, value: Vec3Spec) -> Result<DVec3, SceneError> {
        let [x, y, z] = value.map(f64::from);
        let v = DVec3::new(x, y, z);
        if !v.is_finite() {
            return Err(self.error(field, format!("must be finite, got [{x}, {y}, {z}]")));
        }
        if v.abs().max_element() > MAX_COORDINATE {
            return Err(self.error(
                field,
                format!(
                    "[{}, {}, {}] is beyond the supported magnitude {MAX_COORDINATE:e}",
                    readable(x),
                    readable(y),
                    readable(z)
                ),
            ));
        }
        Ok(v)
    }

    pub(super) fn angle_in_open_range(
        &self,
        field: &str,
        value: Option<Number>,
        default_deg: f64,
    ) -> Result<f64, SceneError> {
        let deg = value.map_or(Ok(default_deg), |v| self.finite(field, v))?;
        if !(deg > 0.0 && deg < 180.0) {
            return Err(self.error(
                field,
                format!("must be strictly between 0 and 180 degrees, got {deg}"),
            ));
        }
        Ok(deg.to_radians())
    }

    pub(super) fn color(
        &self,
        field: &str,
        value: Option<Vec3Spec>,
    ) -> Result<Option<Vec3>, SceneError> {
        let Some(value) = value else { return Ok(None) };
        let c = self.vector(field, value)?;
        if c.min_element() < 0.0 {
            return Err(self.error(field, "colour components must not be negative"));
        }
        Ok(Some(c.as_vec3()))
    }

    /// A quaternion from `[x, y, z, w]`: non-finite, zero or denormal is an error; non-unit is
    /// renormalised with a warning.
    pub(super) fn unit_quaternion(
        &mut self,
        field: &str,
        xyzw: [Number; 4],
    ) -> Result<Quaternion, SceneError> {
        let xyzw = xyzw.map(f64::from);
        let q = Quaternion::from_xyzw(xyzw);
        if !xyzw.iter().all(|c| c.is_finite()) {
            return Err(self.error(field, format!("must be finite, got {xyzw:?}")));
        }
        let norm = q.norm();
        if !(norm >= 1e-12) {
            return Err(self.error(
                field,
                format!("{xyzw:?} is (nearly) the zero quaternion and is no rotation"),
            ));
        }
        if (norm - 1.0).abs() > 1e-6 {
            self.warn(
                field,
                format_args!("quaternion {xyzw:?} has norm {norm}; renormalised to unit length"),
            );
        }
        Ok(q * (1.0 / norm))
    }

    /// The key frames under `prefix.keyframes` (`position_name` being `position` or
    /// `translation`), fields left out taking the static pose: at least one key, finite frames in
    /// strictly increasing order, positions and rotations validated like the static ones.
    pub(super) fn track<K: Into<KeySpec>>(
        &mut self,
        prefix: &str,
        position_name: &str,
        keys: Option<Vec<K>>,
        (position, rotation): (DVec3, Quaternion),
    ) -> Result<Option<Track>, SceneError> {
        let Some(keys) = keys else { return Ok(None) };
        let mut parsed: Vec<Key> = Vec::with_capacity(keys.len());
        for (k, spec) in keys.into_iter().map(Into::into).enumerate() {
            let field = |name: &str| format!("{prefix}.keyframes[{k}].{name}");
            let frame = self.finite(&field("frame"), spec.frame)?;
            if let Some(previous) = parsed.last().filter(|p| p.frame >= frame) {
                return Err(self.error(
                    &field("frame"),
                    format!(
                        "{frame} must come after the previous key's frame {}",
                        previous.frame
                    ),
                ));
            }
            parsed.push(Key {
                frame,
                position: match spec.position {
                    Some(p) => self.vector(&field(position_name), p)?,
                    None => position,
                },
                rotation: match spec.rotation {
                    Some(q) => self.unit_quaternion(&field("rotation"), q)?,
                    None => rotation,
                },
                shape: None,
            });
        }
        Track::new(parsed).map(Some).ok_or_else(|| {
            self.error(
                &format!("{prefix}.keyframes"),
                "needs at least one key (or leave it out)",
            )
        })
    }

    pub(super) fn orientation(
        &mut self,
        prefix: &str,
        spec: OrientationSpec,
        position: DVec3,
    ) -> Result<Quaternion, SceneError> {
        let field = |name: &str| format!("{prefix}.{name}");
        let forms = [
            spec.rotation.is_some(),
            spec.look_at.is_some(),
            spec.axis.is_some() || spec.angle_deg.is_some(),
        ];
        if forms.iter().filter(|&&f| f).count() > 1 {
            return Err(self.error(
                prefix,
                "give only one of `rotation`, `look_at` (+ `up`), or `axis` + `angle_deg`",
            ));
        }
        if spec.up.is_some() && spec.look_at.is_none() {
            return Err(self.error(&field("up"), "`up` is only used with `look_at`"));
        }
        if let Some(xyzw) = spec.rotation {
            return self.unit_quaternion(&field("rotation"), xyzw);
        }
        if let Some(target) = spec.look_at {
            let target = self.vector(&field("look_at"), target)?;
            let up = match spec.up {
                Some(up) => self.vector(&field("up"), up)?,
                None => DVec3::Y,
            };
            return look_at_orientation(position, target, up).map_err(|e| match e {
                LookAtError::TargetAtEye => self.error(
                    &field("look_at"),
                    "equals the position: there is no view direction",
                ),
                LookAtError::UpParallelToView => self.error(
                    &field("up"),
                    "is zero or parallel to the view direction (look_at − position)",
                ),
            });
        }
        match (spec.axis, spec.angle_deg) {
            (Some(axis), Some(angle)) => {
                let axis = self.vector(&field("axis"), axis)?;
                let angle = self.finite(&field("angle_deg"), angle)?;
                if !(axis.length() > 1e-12) {
                    return Err(self.error(&field("axis"), "must not be the zero vector"));
                }
                Ok(Quaternion::from_axis_angle(
                    axis.normalize(),
                    angle.to_radians(),
                ))
            }
            (Some(_), None) => Err(self.error(&field("angle_deg"), "`axis` needs `angle_deg`")),
            (None, Some(_)) => Err(self.error(&field("axis"), "`angle_deg` needs `axis`")),
            (None, None) => Ok(Quaternion::IDENTITY),
        }
    }
}

pub(super) fn image_size(
    cx: &Context,
    image: Option<&ImageSpec>,
) -> Result<(u32, u32), SceneError> {
    let Some(image) = image else {
        return Ok((640, 480));
    };
    check_image_size(image.width, image.height)
        .map_err(|(field, message)| cx.error(&format!("image.{field}"), message))?;
    Ok((image.width, image.height))
}

/// Checks an image size against the documented limits; on failure names the offending field.
pub fn check_image_size(width: u32, height: u32) -> Result<(), (&'static str, String)> {
    for (field, side) in [("width", width), ("height", height)] {
        if side == 0 || side > MAX_IMAGE_SIDE {
            return Err((
                field,
                format!("must be between 1 and {MAX_IMAGE_SIDE} pixels, got {side}"),
            ));
        }
    }
    let pixels = u64::from(width) * u64::from(height);
    if pixels > MAX_IMAGE_PIXELS {
        return Err((
            "width",
            format!("{width}×{height} = {pixels} pixels exceeds the limit of {MAX_IMAGE_PIXELS}"),
        ));
    }
    Ok(())
}

/// The camera and its key frames, if any.
pub(super) fn camera(
    cx: &mut Context,
    c: CameraSpec,
    width: u32,
    height: u32,
) -> Result<(Camera, Option<Track>), SceneError> {
    let position = cx.vector("camera.position", c.position)?;
    let orientation = cx.orientation(
        "camera",
        OrientationSpec {
            rotation: c.rotation,
            look_at: c.look_at,
            up: c.up,
            axis: c.axis,
            angle_deg: c.angle_deg,
        },
        position,
    )?;
    let fov_y = cx.angle_in_open_range("camera.fov_y_deg", c.fov_y_deg, 45.0)?;
    let theta = sandwich_angle(cx, c.theta_deg)?;
    let track = cx.track("camera", "position", c.keyframes, (position, orientation))?;
    let camera = Camera::new(position, orientation, fov_y, theta, width, height);
    Ok((camera, track))
}

/// A camera's numbers as a program gives them (the Python package's `Scene.with_camera`), each
/// `None` left out as in a TOML `[camera]`, which they are checked as.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CameraParts {
    /// The eye.
    pub position: [f64; 3],
    /// `[x, y, z, w]`; or `look_at` (with `up`).
    pub rotation: Option<[f64; 4]>,
    /// A point to look at, in place of `rotation`.
    pub look_at: Option<[f64; 3]>,
    /// The up direction with `look_at` (default +Y).
    pub up: Option<[f64; 3]>,
    /// The vertical field of view, in degrees.
    pub fov_y_deg: Option<f64>,
    /// The sandwich angle θ, in degrees.
    pub theta_deg: Option<f64>,
}

/// The camera of `parts` at `width × height`, checked as a TOML `[camera]` is (errors name
/// `source` and the `camera.*` field), with its warnings (a renormalised rotation).
pub fn camera_from_parts(
    source: &Path,
    parts: &CameraParts,
    width: u32,
    height: u32,
) -> Result<(Camera, Vec<String>), SceneError> {
    let numbers = |v: [f64; 3]| v.map(Number::Float);
    let spec = CameraSpec {
        position: numbers(parts.position),
        rotation: parts.rotation.map(|r| r.map(Number::Float)),
        look_at: parts.look_at.map(numbers),
        up: parts.up.map(numbers),
        axis: None,
        angle_deg: None,
        fov_y_deg: parts.fov_y_deg.map(Number::Float),
        theta_deg: parts.theta_deg.map(Number::Float),
        keyframes: None,
    };
    let mut cx = Context {
        file: source,
        warnings: Vec::new(),
        inputs: Vec::new(),
        budget: LoadBudget::unlimited(),
        allow_outside_uris: false,
    };
    let (camera, _) = camera(&mut cx, spec, width, height)?;
    Ok((camera, cx.warnings))
}

/// The largest light power (colour × intensity, per component) accepted: a `f32` pixel holds up
/// to 3.4e38, and shading multiplies the power by colours (up to 1e15) and divides it by squared
/// distances.
pub(super) const MAX_LIGHT_POWER: f64 = 1e30;

/// θ nearer 0° than this would make masses `d·sinθ` (and the near plane `10⁻⁴·sinθ`) too small for
/// the `f32` traversal.
pub(super) const MIN_THETA_DEG: f64 = 1e-30;

/// θ nearer 180° than this is refused: there the forward sandwich's mass is a difference of terms
/// of the size of `|P − E|` whose exact value is `|P − E|·sinθ`, so its `f64` rounding
/// (~10⁻¹⁶·|P − E|) would reach the precision of the `f32` depth once sinθ falls below ~10⁻⁸
/// (near 0° the same terms are scaled by sin²(θ/2), and the error vanishes with θ).
pub(super) const MIN_THETA_FROM_180_DEG: f64 = 1e-6;

/// `camera.theta_deg` (default 90°) in radians: in (0°, 180°), and within the range where every θ
/// gives the same image and depths.
pub(super) fn sandwich_angle(cx: &Context, value: Option<Number>) -> Result<f64, SceneError> {
    const FIELD: &str = "camera.theta_deg";
    let theta = cx.angle_in_open_range(FIELD, value, 90.0)?;
    let deg = theta.to_degrees();
    if deg < MIN_THETA_DEG {
        return Err(cx.error(
            FIELD,
            format!(
                "{deg:e}° is below {MIN_THETA_DEG:e}°, where the masses d·sinθ leave the range of \
                 32-bit floats (θ changes neither the image nor the depths: any larger θ will do)"
            ),
        ));
    }
    if 180.0 - deg < MIN_THETA_FROM_180_DEG {
        return Err(cx.error(
            FIELD,
            format!(
                "{deg}° is within {MIN_THETA_FROM_180_DEG:e}° of 180°, where the sandwich's mass \
                 loses the precision of the depth (θ changes neither the image nor the depths: any \
                 smaller θ will do)"
            ),
        ));
    }
    Ok(theta)
}

/// A mesh's `texture`: `"checker"` (built in) or a PNG or JPEG relative to the scene file, replacing the
/// diffuse texture of every material (the colour multiplies it: `color`, else white), on the
/// mesh's own UVs, else on a planar projection from above (`u` along x, `v` along −z over the
/// mesh's bounds), repeated `texture_repeat` times.
pub(super) fn texture_mesh(
    cx: &mut Context,
    prefix: &str,
    mesh: &mut Mesh,
    name: &str,
    repeat: Option<Number>,
    base: &Path,
    color: Option<Vec3>,
) -> Result<(), SceneError> {
    let field = |name: &str| format!("{prefix}.{name}");
    let repeat = match repeat {
        Some(r) => cx.finite(&field("texture_repeat"), r)?,
        None => 1.0,
    };
    if !(repeat > 0.0 && repeat <= 1e6) {
        return Err(cx.error(
            &field("texture_repeat"),
            format!("must be in (0, 1e6], got {repeat}"),
        ));
    }
    let texture = if name == "checker" {
        Texture::checker()
    } else {
        let path = base.join(name);
        cx.inputs.push(InputFile::new(
            &path,
            format!("the texture of mesh '{}'", mesh.name),
        ));
        let texture = Texture::load_within(&path, cx.budget.remaining()).map_err(|e| {
            cx.error(
                &field("texture"),
                format!("cannot read the texture {}: {e}", path.display()),
            )
        })?;
        let what = "the texture's texels";
        (cx.budget).reserve(cx.file, field("texture"), what, texture.bytes())?;
        texture
    };
    let texture = Some(std::sync::Arc::new(texture));
    let (lo, hi) = mesh.bounds();
    let surface = &mut mesh.surface;
    // Made below for a mesh without them: texture coordinates, and a material for each triangle.
    let triangles = mesh.triangles.len() as u64;
    let uvs = bytes_of(&surface.corner_uvs, triangles) * u64::from(surface.corner_uvs.is_empty());
    let materials =
        bytes_of(&surface.triangle_materials, triangles) * u64::from(surface.materials.is_empty());
    let what = "the texture coordinates and materials of its triangles";
    (cx.budget).reserve(cx.file, field("texture"), what, uvs + materials)?;
    if surface.materials.is_empty() {
        surface.materials.push(Material::default());
        surface.triangle_materials = vec![0; mesh.triangles.len()];
    }
    for material in &mut surface.materials {
        material.diffuse = color.unwrap_or(Vec3::ONE);
        material.diffuse_texture = texture.clone();
    }
    if surface.corner_uvs.is_empty() {
        let extent = (hi - lo).max(DVec3::splat(1e-12));
        let uv = |v: u32| {
            let p = mesh.positions[v as usize].as_dvec3();
            let u = (p.x - lo.x) / extent.x * repeat;
            let v = (hi.z - p.z) / extent.z * repeat;
            glam::Vec2::new(u as f32, v as f32)
        };
        surface.corner_uvs = mesh.triangles.iter().map(|t| t.map(uv)).collect();
    } else {
        for corners in &mut surface.corner_uvs {
            *corners = corners.map(|uv| uv * repeat as f32);
        }
    }
    Ok(())
}

/// `[[light]]`, `[environment]` and `[render]`.
pub(super) fn lighting(
    cx: &mut Context,
    lights: Vec<LightSpec>,
    environment: Option<EnvironmentSpec>,
    render: Option<RenderSpec>,
) -> Result<Lighting, SceneError> {
    let lights = lights
        .into_iter()
        .enumerate()
        .map(|(i, spec)| light(cx, i, spec))
        .collect::<Result<Vec<Light>, SceneError>>()?;
    let environment = environment
        .map(|e| {
            let color = |name: &str, value| cx.color(&format!("environment.{name}"), value);
            let uniform = color("color", e.color)?;
            let (top, bottom) = (color("top", e.top)?, color("bottom", e.bottom)?);
            match (uniform, top, bottom) {
                (Some(c), None, None) => Ok(Environment { top: c, bottom: c }),
                (None, Some(top), Some(bottom)) => Ok(Environment { top, bottom }),
                _ => Err(cx.error(
                    "environment",
                    "give either `color`, or both `top` and `bottom`",
                )),
            }
        })
        .transpose()?;
    let samples_per_pixel = render.map_or(1, |r| r.spp);
    if !(1..=MAX_SAMPLES_PER_PIXEL).contains(&samples_per_pixel) {
        return Err(cx.error(
            "render.spp",
            format!("must be between 1 and {MAX_SAMPLES_PER_PIXEL}, got {samples_per_pixel}"),
        ));
    }
    Ok(Lighting {
        lights,
        environment,
        samples_per_pixel,
    })
}

pub(super) fn light(cx: &mut Context, i: usize, spec: LightSpec) -> Result<Light, SceneError> {
    let field = |name: &str| format!("light[{i}].{name}");
    let color = cx.color(&field("color"), spec.color)?.unwrap_or(Vec3::ONE);
    let intensity = match spec.intensity {
        Some(x) => cx.finite(&field("intensity"), x)?,
        None => 1.0,
    };
    if intensity < 0.0 {
        return Err(cx.error(&field("intensity"), "must not be negative"));
    }
    let power = color.as_dvec3() * intensity;
    if power.max_element() > MAX_LIGHT_POWER {
        return Err(cx.error(
            &field("intensity"),
            format!(
                "{} × the colour's {:e} is beyond {MAX_LIGHT_POWER:e}, which the 32-bit pixels \
                 cannot carry through shading",
                readable(intensity),
                color.max_element()
            ),
        ));
    }
    let power = power.as_vec3();
    let position = |cx: &Context| match spec.position {
        Some(p) => cx.vector(&field("position"), p),
        None => Err(cx.error(&field("position"), "this light needs a position")),
    };
    let unused = |cx: &Context, name: &str, given: bool| {
        if given {
            Err(cx.error(&field(name), format!("a {} light has no {name}", spec.kind)))
        } else {
            Ok(())
        }
    };
    match spec.kind.as_str() {
        "directional" => {
            unused(cx, "position", spec.position.is_some())?;
            unused(cx, "radius", spec.radius.is_some())?;
            let direction = match spec.direction {
                Some(d) => cx.vector(&field("direction"), d)?,
                None => return Err(cx.error(&field("direction"), "a directional light needs one")),
            };
            let Some(direction) = direction.try_normalize() else {
                return Err(cx.error(&field("direction"), "must not be the zero vector"));
            };
            Ok(Light::Directional {
                direction,
                radiance: power,
            })
        }
        "point" => {
            unused(cx, "direction", spec.direction.is_some())?;
            unused(cx, "radius", spec.radius.is_some())?;
            Ok(Light::Point {
                position: position(cx)?,
                intensity: power,
            })
        }
        "sphere" => {
            unused(cx, "direction", spec.direction.is_some())?;
            let radius = match spec.radius {
                Some(r) => cx.finite(&field("radius"), r)?,
                None => return Err(cx.error(&field("radius"), "a sphere light needs a radius")),
            };
            if !(radius > 0.0) {
                return Err(cx.error(&field("radius"), format!("must be positive, got {radius}")));
            }
            if radius > MAX_COORDINATE {
                return Err(cx.error(
                    &field("radius"),
                    format!(
                        "{} is beyond the supported magnitude {MAX_COORDINATE:e}",
                        readable(radius)
                    ),
                ));
            }
            Ok(Light::Sphere {
                position: position(cx)?,
                radius,
                intensity: power,
            })
        }
        other => Err(cx.error(
            &field("type"),
            format!("unknown light type '{other}' (use \"directional\", \"point\" or \"sphere\")"),
        )),
    }
}

pub(super) fn meshes(
    cx: &mut Context,
    specs: &[MeshSpec],
    base: &Path,
) -> Result<Vec<Mesh>, SceneError> {
    let mut seen: HashMap<&str, usize> = HashMap::new();
    let mut meshes = Vec::with_capacity(specs.len());
    for (i, spec) in specs.iter().enumerate() {
        let prefix = format!("mesh[{i}]");
        if spec.name.trim().is_empty() {
            return Err(cx.error(&format!("{prefix}.name"), "must not be empty"));
        }
        if let Some(first) = seen.insert(&spec.name, i) {
            return Err(cx.error(
                &format!("{prefix}.name"),
                format!("'{}' is already the name of mesh[{first}]", spec.name),
            ));
        }
        let mut mesh = match (&spec.path, &spec.builtin) {
            (Some(path), None) => {
                if spec.segments.is_some() || spec.bumpy.is_some() || spec.minor_radius.is_some() {
                    return Err(cx.error(
                        &prefix,
                        "`segments`, `bumpy` and `minor_radius` only apply to built-in meshes",
                    ));
                }
                let full = base.join(path);
                if let Some(problem) = super::super::unreadable_input(&full) {
                    return Err(cx.error(
                        &format!("{prefix}.path"),
                        format!("the OBJ {} {problem}", full.display()),
                    ));
                }
                let bytes = super::super::file_len(&full);
                cx.budget
                    .take(&full, "OBJ", bytes, super::super::LOAD_BYTES_PER_OBJ_BYTE)?;
                let extension = full.extension().map(|e| e.to_ascii_lowercase());
                let mesh = if extension.is_some_and(|e| e == "gltf" || e == "glb") {
                    let (mesh, warnings, inputs) = super::super::gltf::baked_mesh(
                        &full,
                        &spec.name,
                        cx.allow_outside_uris,
                        &mut cx.budget,
                    )?;
                    cx.warnings.extend(warnings);
                    cx.inputs.extend(inputs);
                    mesh
                } else {
                    obj::load(
                        &full,
                        &spec.name,
                        &mut cx.warnings,
                        &mut cx.inputs,
                        &mut cx.budget,
                    )?
                };
                obj::check_mesh(&mesh, &full, &spec.name, &mut cx.warnings)?;
                mesh
            }
            (None, Some(kind)) => builtin_mesh(cx, &prefix, spec, kind)?,
            _ => {
                return Err(cx.error(
                    &prefix,
                    "give exactly one of `path` (an OBJ or glTF file) or `builtin`",
                ));
            }
        };
        let color = cx.color(&format!("{prefix}.color"), spec.color)?;
        if let Some(color) = color {
            mesh.color = color;
            mesh.triangle_colors.clear();
        }
        if let Some(texture) = &spec.texture {
            texture_mesh(
                cx,
                &prefix,
                &mut mesh,
                texture,
                spec.texture_repeat,
                base,
                color,
            )?;
        } else if spec.texture_repeat.is_some() {
            return Err(cx.error(&format!("{prefix}.texture_repeat"), "needs a `texture`"));
        }
        meshes.push(mesh);
    }
    Ok(meshes)
}

pub(super) fn builtin_mesh(
    cx: &mut Context,
    prefix: &str,
    spec: &MeshSpec,
    kind: &str,
) -> Result<Mesh, SceneError> {
    let segments = spec.segments.unwrap_or(48);
    if !(3..=builtin::MAX_SEGMENTS).contains(&segments) {
        return Err(cx.error(
            &format!("{prefix}.segments"),
            format!(
                "must be between 3 and {}, got {segments}",
                builtin::MAX_SEGMENTS
            ),
        ));
    }
    let minor_radius = match spec.minor_radius {
        Some(r) => {
            let r = cx.finite(&format!("{prefix}.minor_radius"), r)?;
            if !(r > 0.0 && r < 1.0) {
                return Err(cx.error(
                    &format!("{prefix}.minor_radius"),
                    format!("must be in (0, 1), got {r}"),
                ));
            }
            r
        }
        None => 0.35,
    };
    let geometry = match kind {
        "cube" => builtin::cube(),
        "plane" => builtin::plane(),
        "sphere" => {
            reserve_round(cx, prefix, kind, segments)?;
            builtin::sphere(segments, spec.bumpy.unwrap_or(false))
        }
        "torus" => {
            reserve_round(cx, prefix, kind, segments)?;
            builtin::torus(segments, minor_radius as f32)
        }
        other => {
            return Err(cx.error(
                &format!("{prefix}.builtin"),
                format!(
                    "unknown built-in mesh '{other}'; expected one of cube, plane, sphere, torus"
                ),
            ));
        }
    };
    Ok(Mesh {
        name: spec.name.clone(),
        positions: geometry.0,
        parsed_positions: Vec::new(),
        triangles: geometry.1,
        color: Vec3::splat(0.8),
        triangle_colors: Vec::new(),
        surface: Default::default(),
    })
}

/// Reserves what a built-in sphere or torus of `segments` takes before it is made: both have
/// `segments` vertices around and at most `max(segments / 2, 3)` rings (the sphere's between its
/// poles, the torus's around its tube), and two triangles for each vertex of a ring.
fn reserve_round(
    cx: &mut Context,
    prefix: &str,
    kind: &str,
    segments: u32,
) -> Result<(), SceneError> {
    let rings = u64::from((segments / 2).max(3));
    let vertices = u64::from(segments) * rings + 2;
    let bytes = geometry_bytes(vertices, 2 * u64::from(segments) * rings);
    let what = format!("a built-in {kind} of {segments} segments");
    (cx.budget).reserve(cx.file, format!("{prefix}.segments"), &what, bytes)
}

/// The instances of `specs` (in file order, read lazily: batches of a large file are parsed as they
/// are reached), validated against the meshes.
/// An instance with an `inversion` places an inverted copy of its mesh, added to `meshes` once for
/// each distinct mesh and inversion and shared by the instances that ask for the same.
pub(super) fn instances(
    cx: &mut Context,
    specs: impl Iterator<Item = Result<InstanceSpec, SceneError>>,
    meshes: &mut Vec<Mesh>,
) -> Result<(Vec<Instance>, InstanceTracks), SceneError> {
    let mut found = MeshesOf::new(meshes);
    let mut instances = Vec::with_capacity(specs.size_hint().0);
    let mut tracks = Vec::new();
    for (i, spec) in specs.enumerate() {
        let spec = spec?;
        let mesh = found.of_instance(cx, i, &spec)?;
        let (instance, track) = instance(cx, i, spec, mesh, &found.bounds)?;
        instances.push(instance);
        tracks.extend(track.map(|track| (i, track)));
    }
    Ok((instances, tracks))
}

/// An inversion's centre, radius and tolerance, bit for bit: two inversions of one mesh with the
/// same make the same mesh.
type InversionBits = [u64; 5];

/// The scene's meshes, as instances find them by name, with the inverted copies they add.
pub(super) struct MeshesOf<'a> {
    index: HashMap<String, usize>,
    meshes: &'a mut Vec<Mesh>,
    /// Each mesh's bounds.
    bounds: Vec<(DVec3, DVec3)>,
    /// The inverted copy of each mesh and inversion made so far.
    inverted: HashMap<(usize, InversionBits), usize>,
}

impl<'a> MeshesOf<'a> {
    fn new(meshes: &'a mut Vec<Mesh>) -> Self {
        Self {
            index: (meshes.iter().enumerate())
                .map(|(i, m)| (m.name.clone(), i))
                .collect(),
            bounds: meshes.iter().map(Mesh::bounds).collect(),
            meshes,
            inverted: HashMap::new(),
        }
    }

    /// The mesh instance `i` places: the one it names, or that mesh's inverted copy (made by the
    /// first instance that asks for it).
    fn of_instance(
        &mut self,
        cx: &mut Context,
        i: usize,
        spec: &InstanceSpec,
    ) -> Result<usize, SceneError> {
        let field = |name: &str| format!("instance[{i}].{name}");
        let Some(&mesh) = self.index.get(spec.mesh.as_str()) else {
            let mut known: Vec<&str> = self.index.keys().map(String::as_str).collect();
            known.sort_unstable();
            let known = if known.is_empty() {
                "none".to_string()
            } else {
                known.join(", ")
            };
            return Err(cx.error(
                &field("mesh"),
                format!("no mesh is named '{}' (meshes: {known})", spec.mesh),
            ));
        };
        let Some(inversion) = &spec.inversion else {
            return Ok(mesh);
        };
        let inversion = Inversion {
            center: cx.vector(&field("inversion.center"), inversion.center)?,
            radius: cx.positive(&field("inversion.radius"), inversion.radius)?,
            tolerance: cx.positive(&field("inversion.tolerance"), inversion.tolerance)?,
        };
        let [x, y, z] = inversion.center.to_array().map(f64::to_bits);
        let bits = [
            x,
            y,
            z,
            inversion.radius.to_bits(),
            inversion.tolerance.to_bits(),
        ];
        if let Some(&shared) = self.inverted.get(&(mesh, bits)) {
            return Ok(shared);
        }
        let inverted = inverted_mesh(cx, i, &self.meshes[mesh], &inversion)?;
        self.bounds.push(inverted.bounds());
        self.meshes.push(inverted);
        self.inverted.insert((mesh, bits), self.meshes.len() - 1);
        Ok(self.meshes.len() - 1)
    }
}

/// Bytes that inverting a mesh takes per triangle it makes, at most, while it subdivides: the
/// pieces of the last round and those done (40 bytes each, in vectors that may have doubled), the
/// midpoints of the edges examined (about two per piece, in a hash map), the new points, then the
/// mapped mesh (measured, peak resident memory of the whole load: 188 for a plane subdivided into
/// 963,790 triangles, 123 for a sphere of 4.2M triangles that needs no subdivision).
pub(super) const INVERSION_BYTES_PER_TRIANGLE: u64 = 320;

/// `source` inverted by `inversion` for instance `i`: subdivided into no more triangles than
/// [`MAX_INVERTED_TRIANGLES`] and what the memory limit leaves room for (at
/// [`INVERSION_BYTES_PER_TRIANGLE`]), refused before it subdivides further, and reserved once made.
fn inverted_mesh(
    cx: &mut Context,
    i: usize,
    source: &Mesh,
    inversion: &Inversion,
) -> Result<Mesh, SceneError> {
    let field = |name: &str| format!("instance[{i}].{name}");
    let room = cx.budget.remaining() / INVERSION_BYTES_PER_TRIANGLE;
    let max_triangles = room.min(MAX_INVERTED_TRIANGLES as u64) as usize;
    let mut inverted = inversion
        .apply(source, max_triangles)
        .map_err(|e| match e {
            InversionError::ThroughCenter { triangle } => cx.error(
                &field("inversion.center"),
                format!(
                    "mesh '{}' passes through the inversion centre (its triangle {triangle}): \
                 its image would reach infinity",
                    source.name
                ),
            ),
            InversionError::TooFine if max_triangles < MAX_INVERTED_TRIANGLES => cx.error(
                &field("inversion.tolerance"),
                format!(
                "inverting mesh '{}' within {:?} needs more than the {max_triangles} triangles \
                 that the memory limit of {} leaves room for ({INVERSION_BYTES_PER_TRIANGLE} \
                 bytes each while subdividing; refused before making more): use a larger \
                 tolerance or raise --memory-limit",
                source.name,
                inversion.tolerance,
                super::super::budget::size(cx.budget.limit)
            ),
            ),
            InversionError::TooFine => cx.error(
                &field("inversion.tolerance"),
                format!(
                    "inverting mesh '{}' within {:?} needs more than {MAX_INVERTED_TRIANGLES} \
                 triangles: use a larger tolerance",
                    source.name, inversion.tolerance
                ),
            ),
        })?;
    if let Some(p) = (inverted.positions.iter())
        .find(|p| !p.is_finite() || f64::from(p.abs().max_element()) > MAX_COORDINATE)
    {
        return Err(cx.error(
            &field("inversion"),
            format!(
                "the inverted mesh '{}' reaches {p}, beyond the supported coordinate magnitude \
                 {MAX_COORDINATE:e}: it passes too near the centre",
                source.name
            ),
        ));
    }
    inverted.name = format!("{} inverted by instance[{i}]", source.name);
    let bytes = mesh_bytes(
        inverted.positions.len() as u64,
        inverted.triangles.len() as u64,
    );
    cx.budget
        .reserve(cx.file, field("inversion"), "the inverted mesh", bytes)?;
    Ok(inverted)
}

pub(super) fn instance(
    cx: &mut Context,
    i: usize,
    spec: InstanceSpec,
    mesh: usize,
    mesh_bounds: &[(DVec3, DVec3)],
) -> Result<(Instance, Option<Track>), SceneError> {
    let prefix = format!("instance[{i}]");
    let field = |name: &str| format!("{prefix}.{name}");
    let translation = match spec.translation {
        Some(t) => cx.vector(&field("translation"), t)?,
        None => DVec3::ZERO,
    };
    let rotation = cx.orientation(
        &prefix,
        OrientationSpec {
            rotation: spec.rotation,
            look_at: spec.look_at,
            up: spec.up,
            axis: spec.axis,
            angle_deg: spec.angle_deg,
        },
        translation,
    )?;
    let scale = match spec.scale {
        Some(ScaleSpec::Uniform(s)) => DVec3::splat(cx.finite(&field("scale"), s)?),
        Some(ScaleSpec::PerAxis(s)) => cx.vector(&field("scale"), s)?,
        None => DVec3::ONE,
    };
    if !(scale.abs().min_element() >= 1e-12) {
        return Err(cx.error(
            &field("scale"),
            format!(
                "every scale factor must be non-zero (at least 1e-12 in magnitude), got {scale}"
            ),
        ));
    }
    let mirror = match spec.mirror {
        Some(m) => match cx.vector(&field("mirror"), m)?.try_normalize() {
            Some(m) => Some(m),
            None => {
                return Err(cx.error(
                    &field("mirror"),
                    "the mirror plane's normal must not be the zero vector",
                ))
            }
        },
        None => None,
    };
    let transform = InstanceTransform {
        translation,
        rotation,
        scale,
        mirror,
        inner: None,
    };
    let color = cx.color(&field("color"), spec.color)?;
    let track = cx.track(
        &prefix,
        "translation",
        spec.keyframes,
        (translation, rotation),
    )?;
    // Every pose lies within the keys' (and the static pose's) placements: positions interpolate
    // between keys, and a rotation moves no point farther from the translation.
    let (lo, hi) = mesh_bounds[mesh];
    let radius = lo.abs().max(hi.abs()).length() * scale.abs().max_element();
    let key_translations = track.iter().flat_map(Track::positions);
    for t in std::iter::once(translation).chain(key_translations) {
        if t.abs().max_element() + radius > MAX_COORDINATE {
            return Err(cx.error(
                &prefix,
                format!(
                    "places mesh '{}' beyond the supported coordinate magnitude {MAX_COORDINATE:e}",
                    spec.mesh
                ),
            ));
        }
    }
    let reflectance = match spec.reflectance {
        Some(r) => cx.finite(&field("reflectance"), r)?,
        None => 0.0,
    };
    if !(0.0..=1.0).contains(&reflectance) {
        return Err(cx.error(
            &field("reflectance"),
            format!("must be between 0 and 1, got {reflectance}"),
        ));
    }
    let placed = Instance {
        mesh,
        transform,
        color,
        reflectance: reflectance as f32,
    };
    Ok((placed, track))
}
