//! The ray tracer: primary rays from the camera's inverse sandwich, traced in parallel tiles, shaded
//! with a headlight, with planar depth `Z = t/sinθ` (docs/math.md).

use crate::accel::Accel;
use crate::film::{Channel, ChannelSet, Film, Sample, Tile};
use crate::lighting::Tracer;
use crate::scene::{Mesh, Scene};
use glam::{DMat3, DVec3, Vec2, Vec3};
use indicatif::ProgressBar;
use std::sync::atomic::AtomicBool;

/// Renders the scene's camera view into a film of `channels`, tracing each tile's primary rays as
/// coherent packets (whose hits equal single-ray traversal's); what no channel needs (shading,
/// lights, extra samples) is not computed, and each channel is the same whichever others are asked
/// for. Each pixel depends on nothing but its own ray, so the image is bit-identical at any thread
/// count. `progress` advances once per tile.
pub fn render(scene: &Scene, accel: &Accel, progress: &ProgressBar, channels: ChannelSet) -> Film {
    let image = Tile::full(scene.camera.width, scene.camera.height);
    render_window(scene, accel, progress, channels, image)
}

/// [`render`] of only the pixels of `window` (`--crop`, `--tile`): each is the same, bit for bit,
/// as in the whole image.
pub fn render_window(
    scene: &Scene,
    accel: &Accel,
    progress: &ProgressBar,
    channels: ChannelSet,
    window: Tile,
) -> Film {
    let never = AtomicBool::new(false);
    render_window_until(scene, accel, progress, channels, window, &never)
        .expect("a render that is never stopped finishes")
}

/// [`render_window`], stopping once `stop` is set ([`Film::from_tiles_until`]): `None` then.
pub fn render_window_until(
    scene: &Scene,
    accel: &Accel,
    progress: &ProgressBar,
    channels: ChannelSet,
    window: Tile,
    stop: &AtomicBool,
) -> Option<Film> {
    let camera = &scene.camera;
    let shader = Shader::new(scene, channels);
    let tracer = (channels.has_color() && scene.lighting.traces_single_rays())
        .then(|| Tracer::new(scene, accel, &shader));
    Film::from_tiles_until(window, channels, progress, stop, |tile, writer| {
        accel.trace_primary(camera, tile, |hits| {
            if tracer.is_none() && !hits.any() {
                writer.fill(hits.tile(), &Sample::MISS);
                return;
            }
            for (i, j, hit) in hits.iter() {
                let mut sample = hit.map_or(Sample::MISS, |hit| {
                    let direction = camera.pixel_ray_direction(i, j);
                    shader.shade(
                        hit.instance,
                        hit.primitive,
                        || hit.normal,
                        || hit.barycentrics,
                        direction,
                        hit.mass,
                    )
                });
                // Lights, mirrors and extra samples change the colour only: depth, normal and
                // ids stay the pixel-centre ray's.
                if let Some(tracer) = &tracer {
                    sample.rgb = tracer.pixel_color(i, j, hit.copied()).to_array();
                }
                writer.set(i, j, &sample);
            }
        })
    })
}

/// Headlight shading, shared by the ray tracer and the rasterizer so that their images agree
/// where their hits do.
pub struct Shader<'a> {
    scene: &'a Scene,
    /// The channels to fill in (the others keep [`Sample::MISS`]'s values).
    channels: ChannelSet,
    /// Each instance's [`InstanceTransform::normal_matrix`](crate::transform::InstanceTransform::normal_matrix).
    normal_matrices: Vec<DMat3>,
}

impl<'a> Shader<'a> {
    pub fn new(scene: &'a Scene, channels: ChannelSet) -> Self {
        let normal_matrices = scene
            .instances
            .iter()
            .map(|instance| instance.transform.normal_matrix())
            .collect();
        Self {
            scene,
            channels,
            normal_matrices,
        }
    }

    /// The mesh of an instance.
    pub fn mesh_of(&self, instance: u32) -> &Mesh {
        &self.scene.meshes[self.scene.instances[instance as usize].mesh]
    }

    /// Triangle `primitive` of `instance`, whose instance-space face normal is `local_normal()`
    /// ([`face_normal`](crate::scene::face_normal)), seen along `direction` at the barycentrics
    /// `barycentrics()` (read only for a textured surface): base colour ([`Shader::base_color_at`]) ×
    /// (ambient + diffuse |n·v|/(|n||v|)), two-sided, with planar depth `d = m/sinθ` from the mass
    /// (= ray parameter) `mass`, the world normal `n` (the instance's normal matrix applied to the
    /// face normal, made unit) and the distance `m‖D‖` from the eye. Only the shader's channels
    /// are computed (the normal only for colour or the normal channels).
    pub fn shade(
        &self,
        instance: u32,
        primitive: u32,
        local_normal: impl FnOnce() -> DVec3,
        barycentrics: impl FnOnce() -> Vec2,
        direction: DVec3,
        mass: f64,
    ) -> Sample {
        let mut sample = Sample {
            alpha: 1.0,
            depth: self.scene.camera.depth_from_mass(mass) as f32,
            instance,
            primitive,
            ..Sample::MISS
        };
        let direction_length = direction.length();
        if self.channels.needs_normal() {
            let normal = self.world_normal(instance, local_normal());
            sample.normal = normal.as_vec3().to_array();
            if self.channels.has_color() {
                let cosine = normal.dot(direction) / direction_length;
                let light = 0.15 + 0.85 * cosine.abs() as f32;
                let color = self.base_color_at(instance, primitive, barycentrics);
                sample.rgb = (color * light).to_array();
            }
        }
        if self.channels.contains(Channel::Distance) {
            sample.distance = (mass * direction_length) as f32;
        }
        sample
    }

    /// The unit world normal of a face whose instance-space normal is `local_normal`: the
    /// instance's normal matrix applied, then normalised (outward stays outward under mirroring).
    pub fn world_normal(&self, instance: u32, local_normal: DVec3) -> DVec3 {
        (self.normal_matrices[instance as usize] * local_normal).normalize_or_zero()
    }

    /// The base colour of triangle `primitive` of `instance`: the instance's override, else the
    /// mesh's (per-triangle material) colour.
    pub fn base_color(&self, instance: u32, primitive: u32) -> Vec3 {
        let entry = &self.scene.instances[instance as usize];
        entry
            .color
            .unwrap_or_else(|| self.scene.meshes[entry.mesh].triangle_color(primitive as usize))
    }

    /// [`Shader::base_color`] times the triangle's material texture (OBJ `map_Kd`, glTF
    /// `baseColorTexture`, a TOML `texture`) at the interpolated texture coordinates of
    /// `barycentrics()`, when the instance does not override the colour and the mesh has both.
    pub fn base_color_at(
        &self,
        instance: u32,
        primitive: u32,
        barycentrics: impl FnOnce() -> Vec2,
    ) -> Vec3 {
        let color = self.base_color(instance, primitive);
        let entry = &self.scene.instances[instance as usize];
        let surface = &self.scene.meshes[entry.mesh].surface;
        if entry.color.is_some() || surface.corner_uvs.is_empty() {
            return color;
        }
        let t = primitive as usize;
        match surface
            .material(t)
            .and_then(|m| m.diffuse_texture.as_deref())
        {
            Some(texture) => {
                (surface.uv_at(t, barycentrics())).map_or(color, |uv| color * texture.sample(uv))
            }
            None => color,
        }
    }

    /// The barycentrics on triangle `primitive` of `instance` of the world point `point`
    /// ([`Mesh::barycentrics_at`] in the instance's space).
    pub fn barycentrics_at(&self, instance: u32, primitive: u32, point: DVec3) -> Vec2 {
        let entry = &self.scene.instances[instance as usize];
        let local = entry.transform.local_from_world_point(point);
        self.mesh_of(instance)
            .barycentrics_at(primitive as usize, local)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::accel::BvhQuality;
    use crate::accel::WorldRay;
    use std::path::Path;

    fn scene(name: &str) -> Scene {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenes")
            .join(name);
        let mut scene = Scene::load(&path).unwrap();
        scene.set_resolution(120, 80);
        scene
    }

    /// Z is the planar depth `(P − E)·N` of the hit point `P = E + t·D`, and that point lies on
    /// the hit triangle (placed in the world independently, by the instance's forward transform):
    /// on its plane to 1e-9 of the distance, and inside it up to the f32 barycentrics' rounding.
    #[test]
    fn z_is_the_planar_depth_of_the_hit_point() {
        for name in [
            "theta_20.toml",
            "theta_160.toml",
            "many_instances.toml",
            "rolled_camera.toml",
        ] {
            let scene = scene(name);
            let accel = Accel::build(&scene, BvhQuality::Fast.settings());
            let film = render(&scene, &accel, &ProgressBar::hidden(), ChannelSet::ALL);
            let camera = &scene.camera;
            let mut checked = 0;
            for j in 0..camera.height {
                for i in 0..camera.width {
                    let direction = camera.pixel_ray_direction(i, j);
                    let ray = WorldRay::from_camera(camera, direction);
                    let z = film.z[(j * camera.width + i) as usize];
                    let Some(hit) = accel.intersect(&ray) else {
                        assert_eq!(z, f32::INFINITY);
                        continue;
                    };
                    let instance = &scene.instances[hit.instance as usize];
                    let [a, b, c] = scene.meshes[instance.mesh]
                        .triangle_vertices(hit.primitive as usize)
                        .map(|v| instance.transform.world_from_local_point(v.as_dvec3()));
                    let p = camera.position + hit.mass * direction;
                    let distance = (p - camera.position).length();
                    let normal = (b - a).cross(c - a).normalize();
                    assert!(
                        (p - a).dot(normal).abs() <= 1e-9 * distance,
                        "{name} ({i}, {j}): off the plane"
                    );
                    let (b1, b2) = (f64::from(hit.barycentrics.x), f64::from(hit.barycentrics.y));
                    assert!(
                        b1 >= -1e-5 && b2 >= -1e-5 && b1 + b2 <= 1.0 + 1e-5,
                        "{name} ({i}, {j}): outside"
                    );
                    let depth = (p - camera.position).dot(camera.view_normal());
                    assert!(
                        (f64::from(z) - depth).abs() <= 1e-7 * depth,
                        "{name} ({i}, {j}): Z {z} vs {depth}"
                    );
                    checked += 1;
                }
            }
            assert!(checked > 1000, "{name}: {checked} hits checked");
        }
    }
}
