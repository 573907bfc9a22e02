//! Headlight shading, shared by the ray tracer and the rasterizer so that their images agree where
//! their hits do: base colour (and texture) × (ambient + diffuse), depth from the mass, normals,
//! ids and distance.

use crate::film::{Channel, ChannelSet, Sample};
use crate::scene::{face_normal, plane_hit, Mesh, Scene};
use glam::{DMat3, DVec3, Vec2, Vec3};

/// Headlight shading, shared by the ray tracer and the rasterizer so that their images agree
/// where their hits do.
pub struct Shader<'a> {
    scene: &'a Scene,
    /// The channels to fill in (the others keep [`Sample::MISS`]'s values).
    channels: ChannelSet,
    /// Each instance's [`InstanceTransform::normal_matrix`](crate::transform::InstanceTransform::normal_matrix).
    normal_matrices: Vec<DMat3>,
    /// The eye in the space of each instance whose depths are taken on its mesh's
    /// [`Mesh::parsed_positions`] (none when no channel needs the depth).
    parsed_depth_eyes: Vec<Option<DVec3>>,
}

impl<'a> Shader<'a> {
    /// A shader of `channels` for `scene` (each instance's normal matrix computed once).
    pub fn new(scene: &'a Scene, channels: ChannelSet) -> Self {
        let normal_matrices = scene
            .instances
            .iter()
            .map(|instance| instance.transform.normal_matrix())
            .collect();
        let needs_depth = channels.contains(Channel::Z) || channels.contains(Channel::Distance);
        let parsed_depth_eyes = (scene.instances.iter())
            .map(|instance| {
                let parsed = !scene.meshes[instance.mesh].parsed_positions.is_empty();
                (needs_depth && parsed)
                    .then(|| (instance.transform).local_from_world_point(scene.camera.position))
            })
            .collect();
        Self {
            scene,
            channels,
            normal_matrices,
            parsed_depth_eyes,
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
    /// (= ray parameter) `m` ([`Shader::depth_mass`] of `mass`), the world normal `n` (the
    /// instance's normal matrix applied to the face normal, made unit) and the distance `m‖D‖`
    /// from the eye. Only the shader's channels are computed (the normal only for colour or the
    /// normal channels).
    pub fn shade(
        &self,
        instance: u32,
        primitive: u32,
        local_normal: impl FnOnce() -> DVec3,
        barycentrics: impl FnOnce() -> Vec2,
        direction: DVec3,
        mass: f64,
    ) -> Sample {
        let mass = self.depth_mass(instance, primitive, direction, mass);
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

    /// The mass at which the ray along `direction` from the eye, found to hit triangle `primitive`
    /// of `instance` at `mass`, meets that triangle's plane as parsed: `m = n·(v₀ − e)/n·d`
    /// ([`plane_hit`]) in instance space (`e` the eye and `d` the direction carried there by the
    /// inverse sandwich, the `vᵢ` [`Mesh::parsed_triangle_vertices`], `n` their
    /// [`face_normal`]), for an instance whose mesh keeps [`Mesh::parsed_positions`]; otherwise
    /// `mass` (the `f32` positions it was found on are then the parsed ones), and `mass` too where
    /// the parsed plane is parallel to the ray (a triangle of zero area as parsed, not in `f32`).
    /// Both paths' depths come from here: a depth is that of the file's own surface up to the
    /// output's rounding, the same on both.
    pub fn depth_mass(&self, instance: u32, primitive: u32, direction: DVec3, mass: f64) -> f64 {
        let Some(eye) = self.parsed_depth_eyes[instance as usize] else {
            return mass;
        };
        let entry = &self.scene.instances[instance as usize];
        let vertices = self.scene.meshes[entry.mesh].parsed_triangle_vertices(primitive as usize);
        let local_direction = entry.transform.local_from_world_vector(direction);
        let parsed = plane_hit(vertices[0], face_normal(vertices), eye, local_direction);
        if parsed.is_finite() {
            parsed
        } else {
            mass
        }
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
        let entry = &self.scene.instances[instance as usize];
        let mesh = &self.scene.meshes[entry.mesh];
        let t = primitive as usize;
        if let Some(color) = entry.color {
            return color;
        }
        let (color, surface) = (mesh.triangle_color(t), &mesh.surface);
        if surface.corner_uvs.is_empty() {
            return color;
        }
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
