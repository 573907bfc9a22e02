//! The ray tracer: primary rays from the camera's inverse sandwich, traced in parallel tiles, shaded
//! with a headlight, with planar depth `Z = t/sinθ` (docs/math.md).

mod shader;
mod tracer;

pub use shader::Shader;
pub use tracer::{pixel_sample, Tracer, MAX_BOUNCES};

use crate::accel::Accel;
use crate::film::{ChannelSet, Film, Sample, Tile};
use crate::scene::Scene;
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

    /// Depths are taken on the positions as parsed ([`Shader::depth_mass`]): a plane at the
    /// decimal −0.3 is met at 0.3, not at its `f32` (an instance's translation in between); a
    /// triangle of zero area as parsed but not in `f32` keeps the depth it was found at; and
    /// nothing is recomputed when no channel needs a depth.
    #[test]
    fn depths_are_taken_on_the_positions_as_parsed() {
        use crate::film::Channel;
        let dir = tempfile::tempdir().unwrap();
        // 3b = a exactly in f64; in f32, b rounds to 1 and a to 3 + 2⁻²².
        let (a, b) = (3.0 + 9.0 * 2f64.powi(-25), 1.0 + 3.0 * 2f64.powi(-25));
        let obj = format!(
            "v -1 -1 -0.3\nv 1 -1 -0.3\nv 0 1 -0.3\nv 0 0 -2\nv 3 {a:?} -2\nv 1 {b:?} -2\n\
             f 1 2 3\nf 4 5 6\n"
        );
        std::fs::write(dir.path().join("m.obj"), obj).unwrap();
        let toml = "[camera]\nposition = [0.0, 0.0, 0.0]\nlook_at = [0.0, 0.0, -1.0]\n\
                    [[mesh]]\nname = \"m\"\npath = \"m.obj\"\n\
                    [[instance]]\nmesh = \"m\"\ntranslation = [0.5, 0.25, 0.0]\n";
        let scene = Scene::from_toml(toml, &dir.path().join("s.toml"), dir.path()).unwrap();
        let mesh = &scene.meshes[0];
        assert_ne!(mesh.triangle_normal(1), glam::DVec3::ZERO);
        let parsed_normal = crate::scene::face_normal(mesh.parsed_triangle_vertices(1));
        assert_eq!(parsed_normal, glam::DVec3::ZERO);
        let shader = Shader::new(&scene, ChannelSet::ALL);
        let forward = glam::DVec3::NEG_Z;
        let rounded = f64::from(0.3f32);
        let parsed = shader.depth_mass(0, 0, forward, rounded);
        assert!((parsed - 0.3).abs() <= 1e-16, "{parsed}");
        assert_eq!(shader.depth_mass(0, 1, forward, 2.0), 2.0);
        let colour = Shader::new(&scene, ChannelSet::of(&[Channel::R]));
        assert_eq!(colour.depth_mass(0, 0, forward, rounded), rounded);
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
