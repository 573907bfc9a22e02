//! The ray tracer: primary rays from the camera's inverse sandwich, traced in parallel tiles, shaded
//! with a headlight, with planar depth `Z = t/sinθ` (MATH.md).

use crate::accel::{Accel, Hit, WorldRay};
use crate::film::{Film, Sample};
use crate::scene::Scene;
use indicatif::ProgressBar;
use rayon::prelude::*;

/// Side of the square tiles that are rendered in parallel.
const TILE: u32 = 32;

/// Renders the scene's camera view. Each pixel depends on nothing but its own ray, so the image is
/// bit-identical at any thread count. `progress` advances once per tile.
pub fn render(scene: &Scene, accel: &Accel, progress: &ProgressBar) -> Film {
    let camera = &scene.camera;
    let (width, height) = (camera.width, camera.height);
    let tiles: Vec<(u32, u32)> = (0..height.div_ceil(TILE))
        .flat_map(|ty| (0..width.div_ceil(TILE)).map(move |tx| (tx * TILE, ty * TILE)))
        .collect();
    progress.set_length(tiles.len() as u64);
    let rendered: Vec<Vec<Sample>> = tiles
        .par_iter()
        .map(|&(x0, y0)| {
            let tile = render_tile(scene, accel, x0, y0);
            progress.inc(1);
            tile
        })
        .collect();
    let mut samples = vec![Sample::MISS; width as usize * height as usize];
    for (&(x0, y0), tile) in tiles.iter().zip(&rendered) {
        let tile_width = TILE.min(width - x0) as usize;
        for (row, chunk) in tile.chunks(tile_width).enumerate() {
            let start = (y0 as usize + row) * width as usize + x0 as usize;
            samples[start..start + tile_width].copy_from_slice(chunk);
        }
    }
    Film::from_samples(width, height, &samples)
}

fn render_tile(scene: &Scene, accel: &Accel, x0: u32, y0: u32) -> Vec<Sample> {
    let camera = &scene.camera;
    let x1 = (x0 + TILE).min(camera.width);
    let y1 = (y0 + TILE).min(camera.height);
    (y0..y1)
        .flat_map(|j| (x0..x1).map(move |i| (i, j)))
        .map(|(i, j)| {
            let ray = WorldRay {
                origin: camera.position,
                direction: camera.pixel_ray_direction(i, j),
            };
            accel
                .intersect(&ray)
                .map_or(Sample::MISS, |hit| shade(scene, &ray, &hit))
        })
        .collect()
}

/// Headlight shading: base colour × (ambient + diffuse |n·v|), two-sided; depth `d = t/sinθ`.
fn shade(scene: &Scene, ray: &WorldRay, hit: &Hit) -> Sample {
    let instance = &scene.instances[hit.instance as usize];
    let mesh = &scene.meshes[instance.mesh];
    let [a, b, c] = mesh
        .triangle_vertices(hit.primitive as usize)
        .map(|v| v.as_dvec3());
    let normal = instance
        .transform
        .world_from_local_normal((b - a).cross(c - a));
    let facing = normal.dot(ray.direction.normalize()).abs() as f32;
    let light = 0.15 + 0.85 * facing;
    let color = instance
        .color
        .unwrap_or_else(|| mesh.triangle_color(hit.primitive as usize));
    let rgb = (color * light).to_array();
    Sample {
        rgb,
        alpha: 1.0,
        depth: scene.camera.depth_from_mass(f64::from(hit.t)) as f32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;
    use obvhs::BvhBuildParams;
    use std::path::Path;

    fn scene(name: &str) -> Scene {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenes")
            .join(name);
        let mut scene = Scene::load(&path).unwrap();
        scene.set_resolution(120, 80);
        scene
    }

    /// Z is the planar depth `(P − E)·N` of the hit point, where P is rebuilt independently from
    /// the hit's instance, triangle and barycentrics (measured worst: 4.8e-7 of the distance; asserted: 2e-6), for θ far from 90° too.
    #[test]
    fn z_is_the_planar_depth_of_the_hit_point() {
        for name in [
            "theta_20.toml",
            "theta_160.toml",
            "many_instances.toml",
            "rolled_camera.toml",
        ] {
            let scene = scene(name);
            let accel = Accel::build(&scene, BvhBuildParams::very_fast_build());
            let film = render(&scene, &accel, &ProgressBar::hidden());
            let camera = &scene.camera;
            let mut checked = 0;
            for j in 0..camera.height {
                for i in 0..camera.width {
                    let ray = WorldRay {
                        origin: camera.position,
                        direction: camera.pixel_ray_direction(i, j),
                    };
                    let z = film.z[(j * camera.width + i) as usize];
                    let Some(hit) = accel.intersect(&ray) else {
                        assert_eq!(z, f32::INFINITY);
                        continue;
                    };
                    let instance = &scene.instances[hit.instance as usize];
                    let [a, b, c] = scene.meshes[instance.mesh]
                        .triangle_vertices(hit.primitive as usize)
                        .map(|v| instance.transform.world_from_local_point(v.as_dvec3()));
                    let (b1, b2) = (f64::from(hit.barycentrics.x), f64::from(hit.barycentrics.y));
                    let p: DVec3 = a * (1.0 - b1 - b2) + b * b1 + c * b2;
                    let depth = (p - camera.position).dot(camera.view_normal());
                    let scale = (p - camera.position).length();
                    assert!(
                        (f64::from(z) - depth).abs() <= 2e-6 * scale,
                        "{name} ({i}, {j}): Z {z} vs {depth}"
                    );
                    checked += 1;
                }
            }
            assert!(checked > 1000, "{name}: {checked} hits checked");
        }
    }
}
