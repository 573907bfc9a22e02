//! The lit integrator: direct light with any-hit shadow rays, mirror bounces by the reflection
//! sandwich `N d N` (docs/math.md, Theorem 2), and stratified pixel samples that are the same at
//! any thread count.

use super::Shader;
use crate::accel::{splitmix64, Accel, Hit, WorldRay};
use crate::quat::Quaternion;
use crate::scene::{Light, Material, Scene};
use glam::{DVec3, Vec3};

/// Mirror bounces followed at most.
pub const MAX_BOUNCES: u32 = 4;

/// Secondary rays start this far (relative to the hit point's magnitude) off the surface.
const SURFACE_OFFSET: f64 = 1e-6;

/// See-through surfaces a shadow ray passes at most; behind more, the light counts as blocked.
const MAX_SHADOW_LAYERS: usize = 16;

/// Two hits of one instance this close (relative to the distance) are one surface crossing.
const SAME_CROSSING: f32 = 1e-5;

/// Sample `s` of `n` of pixel `(i, j)`: stratified over a ⌈√n⌉ × ⌈√n⌉ grid, jittered in its cell
/// by a hash of the pixel and the sample (never by a thread's state); one sample is the centre.
pub fn pixel_sample(i: u32, j: u32, s: u32, n: u32) -> (f64, f64) {
    if n == 1 {
        return (f64::from(i) + 0.5, f64::from(j) + 0.5);
    }
    let side = (f64::from(n).sqrt().ceil()) as u32;
    let (u, v) = random_pair(i, j, s, 0);
    let (cx, cy) = (f64::from(s % side), f64::from(s / side % side));
    (
        f64::from(i) + (cx + u) / f64::from(side),
        f64::from(j) + (cy + v) / f64::from(side),
    )
}

/// Two uniform numbers in [0, 1) for pixel `(i, j)`, sample `s`, purpose `stream`.
fn random_pair(i: u32, j: u32, s: u32, stream: u32) -> (f64, f64) {
    let key = (u64::from(i) << 40) ^ (u64::from(j) << 16) ^ (u64::from(s) << 4) ^ u64::from(stream);
    let bits = splitmix64(key);
    let unit = |b: u64| (b >> 11) as f64 / (1u64 << 53) as f64;
    (unit(bits), unit(splitmix64(bits)))
}

/// `intensity / ‖v‖²`, in `f64` and saturated at the largest `f32`.
fn inverse_square(intensity: Vec3, v: DVec3) -> Vec3 {
    (intensity.as_dvec3() / v.length_squared())
        .min(DVec3::splat(f64::from(f32::MAX)))
        .as_vec3()
}

/// A uniform point of the unit sphere from two uniform numbers.
fn sphere_point((u, v): (f64, f64)) -> DVec3 {
    let z = 2.0 * u - 1.0;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = std::f64::consts::TAU * v;
    DVec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Traces colour for the ray tracer: direct light with shadows, environment, mirror bounces.
pub struct Tracer<'a> {
    scene: &'a Scene,
    accel: &'a Accel,
    shader: &'a Shader<'a>,
    /// Whether any material lets light through (`d < 1`): only then do shadow rays look at what
    /// they hit instead of stopping at the first hit.
    see_through: bool,
}

impl<'a> Tracer<'a> {
    /// The integrator of `scene`, tracing through `accel`, shading with `shader`.
    pub fn new(scene: &'a Scene, accel: &'a Accel, shader: &'a Shader<'a>) -> Self {
        let see_through = scene
            .meshes
            .iter()
            .flat_map(|m| &m.surface.materials)
            .any(|m| m.opacity < 1.0);
        Self {
            scene,
            accel,
            shader,
            see_through,
        }
    }

    /// The colour of pixel `(i, j)`: the mean over its samples; sample 0 of a one-sample pixel is
    /// the centre ray, whose hit `centre_hit` the caller has already traced. Light beyond the
    /// largest `f32` (a strong light a hair off a surface) saturates there: a pixel is never
    /// infinite.
    pub fn pixel_color(&self, i: u32, j: u32, centre_hit: Option<Hit>) -> Vec3 {
        let camera = &self.scene.camera;
        let n = self.scene.lighting.samples_per_pixel;
        let total: Vec3 = (0..n)
            .map(|s| {
                let (x, y) = pixel_sample(i, j, s, n);
                let ray = WorldRay::from_camera(camera, camera.ray_direction(x, y));
                let hit = if n == 1 {
                    centre_hit
                } else {
                    self.accel.intersect(&ray)
                };
                self.color(&ray, hit, 0, (i, j, s))
            })
            .map(|c: Vec3| c.min(Vec3::splat(f32::MAX)))
            .sum();
        (total / n as f32).min(Vec3::splat(f32::MAX))
    }

    /// The colour seen along `ray`, which hits `hit`, after `bounces` bounces (mirror or
    /// see-through).
    fn color(
        &self,
        ray: &WorldRay,
        hit: Option<Hit>,
        bounces: u32,
        sample: (u32, u32, u32),
    ) -> Vec3 {
        let lighting = &self.scene.lighting;
        let Some(hit) = hit else {
            return lighting
                .environment
                .map_or(Vec3::ZERO, |e| e.along(ray.direction));
        };
        if !lighting.is_lit() {
            let shaded = self.shader.shade(
                hit.instance,
                hit.primitive,
                || hit.normal,
                || hit.barycentrics,
                ray.direction,
                hit.mass,
            );
            return Vec3::from(shaded.rgb);
        }
        let surface = self.surface_at(ray, &hit);
        let view = -ray.direction.normalize();
        let mut local = surface.emission
            + surface.base
                * lighting
                    .environment
                    .map_or(Vec3::ZERO, |e| e.along(surface.normal));
        for (k, light) in lighting.lights.iter().enumerate() {
            let Some((received, to_light)) =
                self.direct(light, surface.origin, surface.normal, (sample, k as u32))
            else {
                continue;
            };
            let cosine = surface.normal.dot(to_light) as f32;
            local += surface.base * received * cosine;
            if let Some(m) = surface.material.filter(|m| m.specular != Vec3::ZERO) {
                // Blinn–Phong: the half vector between the light and the eye.
                let half = (to_light + view).normalize_or_zero();
                let highlight = surface
                    .normal
                    .dot(half)
                    .max(0.0)
                    .powf(f64::from(m.shininess)) as f32;
                local += m.specular * received * highlight;
            }
        }
        if bounces >= MAX_BOUNCES {
            return local;
        }
        if surface.reflectance > 0.0 {
            // Theorem 2: N d N is d mirrored in the plane ⊥ N, the bounce direction.
            let bounce = WorldRay::secondary(
                surface.origin,
                Quaternion::reflect(surface.normal, ray.direction),
            );
            let reflected = self.color(&bounce, self.accel.intersect(&bounce), bounces + 1, sample);
            local = local * (1.0 - surface.reflectance) + reflected * surface.reflectance;
        }
        if surface.opacity < 1.0 {
            let through = WorldRay::secondary(surface.behind, ray.direction);
            let behind = self.color(
                &through,
                self.accel.intersect(&through),
                bounces + 1,
                sample,
            );
            local = local * surface.opacity + behind * (1.0 - surface.opacity);
        }
        local
    }

    /// What the ray sees at its hit: the shading point just off the surface on both sides, the
    /// unit shading normal facing the ray (the OBJ's interpolated vertex normal if it has them,
    /// else the face's), and the material's values there.
    fn surface_at(&self, ray: &WorldRay, hit: &Hit) -> SurfacePoint<'a> {
        let point = ray.origin + hit.mass * ray.direction;
        let geometric = self.shader.world_normal(hit.instance, hit.normal);
        let facing = if geometric.dot(ray.direction) > 0.0 {
            -geometric
        } else {
            geometric
        };
        let instance = &self.scene.instances[hit.instance as usize];
        let surface = &self.scene.meshes[instance.mesh].surface;
        let t = hit.primitive as usize;
        let normal = surface
            .normal_at(t, hit.barycentrics)
            .map(|n| self.shader.world_normal(hit.instance, n.as_dvec3()))
            .filter(|n| *n != DVec3::ZERO)
            .map_or(facing, |n| if n.dot(facing) < 0.0 { -n } else { n });
        let material = surface.material(t);
        let uv = surface.uv_at(t, hit.barycentrics);
        let base = instance.color.unwrap_or_else(|| {
            material.map_or_else(
                || self.shader.base_color(hit.instance, hit.primitive),
                |m| m.diffuse_at(uv),
            )
        });
        let offset = off_surface(point, facing);
        SurfacePoint {
            origin: point + offset,
            behind: point - offset,
            normal,
            base,
            emission: material.map_or(Vec3::ZERO, |m| m.emission),
            opacity: material.map_or(1.0, |m| m.opacity),
            reflectance: instance
                .reflectance
                .max(material.map_or(0.0, Material::mirror_reflectance)),
            material,
        }
    }

    /// Light `light` arriving at `origin` (just off a surface with unit `normal`): the light
    /// received by a surface facing it and the unit direction towards it, or `None` if it is
    /// behind the surface or the shadow ray is blocked ([`Tracer::transmittance`]).
    fn direct(
        &self,
        light: &Light,
        origin: DVec3,
        normal: DVec3,
        ((i, j, s), k): ((u32, u32, u32), u32),
    ) -> Option<(Vec3, DVec3)> {
        let (to_light, t_max, received) = match *light {
            Light::Directional {
                direction,
                radiance,
            } => (-direction, f32::INFINITY, radiance),
            Light::Point {
                position,
                intensity,
            } => {
                let v = position - origin;
                (v, 1.0, inverse_square(intensity, v))
            }
            Light::Sphere {
                position,
                radius,
                intensity,
            } => {
                let on_surface = position + radius * sphere_point(random_pair(i, j, s, 1 + k));
                let v = on_surface - origin;
                (v, 1.0, inverse_square(intensity, v))
            }
        };
        let unit = to_light.normalize_or_zero();
        if normal.dot(unit) <= 0.0 {
            return None;
        }
        let shadow = WorldRay::secondary(origin, to_light);
        let transmitted = self.transmittance(shadow, t_max * (1.0 - 1e-4));
        (transmitted > 0.0).then_some((received * transmitted, unit))
    }

    /// The share of light that reaches along `shadow` up to `t_max`: 1 if nothing is in between,
    /// the product of `1 − d` over the see-through surfaces it crosses, 0 if it meets an opaque
    /// one (or more than [`MAX_SHADOW_LAYERS`] see-through ones). One any-hit traversal answers
    /// it, stopping at the first opaque hit; the see-through hits are gathered on the way, and a
    /// crossing that two triangles of one instance report (a ray through their shared edge) counts
    /// once.
    fn transmittance(&self, shadow: WorldRay, t_max: f32) -> f32 {
        if !self.see_through {
            return if self.accel.occluded(&shadow, t_max) {
                0.0
            } else {
                1.0
            };
        }
        let mut crossed = [(0.0f32, 0u32, 0.0f32); MAX_SHADOW_LAYERS];
        let mut count = 0;
        let blocked = self
            .accel
            .blocked(&shadow, t_max, |instance, primitive, t| {
                let opacity = self.opacity(instance, primitive);
                if opacity >= 1.0 || count == MAX_SHADOW_LAYERS {
                    return true;
                }
                crossed[count] = (t, instance, opacity);
                count += 1;
                false
            });
        if blocked {
            return 0.0;
        }
        share_through(&mut crossed[..count])
    }

    /// The `d` of the material of triangle `primitive` of `instance` (1 without a material).
    fn opacity(&self, instance: u32, primitive: u32) -> f32 {
        let mesh = &self.scene.meshes[self.scene.instances[instance as usize].mesh];
        mesh.surface
            .material(primitive as usize)
            .map_or(1.0, |m| m.opacity)
    }
}

/// The share of light through the see-through hits `(t, instance, d)` of one shadow ray: the
/// product of `1 − d`, hits of one instance at the same distance (within [`SAME_CROSSING`])
/// counting once. Sorted by instance and distance first, so the traversal order does not matter.
fn share_through(crossed: &mut [(f32, u32, f32)]) -> f32 {
    crossed.sort_by(|a, b| {
        (a.1.cmp(&b.1))
            .then(a.0.total_cmp(&b.0))
            .then(a.2.total_cmp(&b.2))
    });
    let mut transmitted = 1.0;
    for (k, &(t, instance, opacity)) in crossed.iter().enumerate() {
        let repeat = k > 0 && {
            let (t0, instance0, _) = crossed[k - 1];
            instance == instance0 && t - t0 <= SAME_CROSSING * t0
        };
        if !repeat {
            transmitted *= 1.0 - opacity;
        }
    }
    transmitted
}

/// How far a secondary ray from `point` starts off the surface, towards the unit `side`.
fn off_surface(point: DVec3, side: DVec3) -> DVec3 {
    side * (SURFACE_OFFSET * (1.0 + point.abs().max_element()))
}

/// A shaded point: see [`Tracer::surface_at`].
struct SurfacePoint<'a> {
    /// Just off the surface on the ray's side, where secondary rays start …
    origin: DVec3,
    /// … and just behind it, where a see-through ray goes on.
    behind: DVec3,
    normal: DVec3,
    base: Vec3,
    emission: Vec3,
    opacity: f32,
    reflectance: f32,
    material: Option<&'a Material>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Environment;

    #[test]
    fn samples_are_stratified_inside_the_pixel_and_reproducible() {
        assert_eq!(pixel_sample(3, 4, 0, 1), (3.5, 4.5));
        let n = 16;
        let mut cells = [false; 16];
        for s in 0..n {
            let (x, y) = pixel_sample(7, 2, s, n);
            assert!((7.0..8.0).contains(&x) && (2.0..3.0).contains(&y));
            let cell = ((y - 2.0) * 4.0) as usize * 4 + ((x - 7.0) * 4.0) as usize;
            assert!(!cells[cell], "two samples in cell {cell}");
            cells[cell] = true;
            assert_eq!(pixel_sample(7, 2, s, n), (x, y));
        }
        assert_ne!(pixel_sample(7, 2, 1, n), pixel_sample(8, 2, 1, n));
    }

    #[test]
    fn a_crossing_reported_twice_by_one_instance_counts_once() {
        // Out of order, as any-hit traversal finds them: instance 2 twice at the same distance
        // (a shared edge), instance 3 at that distance too, instance 2 again farther on.
        let mut crossed = [
            (2.0, 2, 0.5),
            (1.0, 2, 0.5),
            (1.0, 3, 0.5),
            (1.0 + 1e-6, 2, 0.5),
        ];
        assert_eq!(share_through(&mut crossed), 0.125);
        assert_eq!(share_through(&mut []), 1.0);
    }

    #[test]
    fn sphere_points_are_unit() {
        for s in 0..100 {
            let p = sphere_point(random_pair(1, 2, s, 3));
            assert!((p.length() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn the_environment_blends_from_bottom_to_top() {
        let e = Environment {
            top: Vec3::ONE,
            bottom: Vec3::ZERO,
        };
        assert_eq!(e.along(DVec3::Y), Vec3::ONE);
        assert_eq!(e.along(-DVec3::Y * 3.0), Vec3::ZERO);
        assert_eq!(e.along(DVec3::X), Vec3::splat(0.5));
    }
}
