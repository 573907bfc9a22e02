//! What every command reads: the scene and how to run it (the flags, their parsers and checks),
//! and loading the scene with them.

use super::{milliseconds, usage};
use crate::accel::BvhQuality;
use crate::film::Tile;
use crate::memory;
use crate::scene::{LoadBudget, Scene, MAX_IMAGE_SIDE, MAX_SAMPLES_PER_PIXEL};
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::time::Instant;

/// What every command reads: the scene and how to run.
#[derive(Debug, clap::Args)]
pub(super) struct SceneArgs {
    /// Scene: a TOML scene file, a glTF 2.0 file (.gltf or .glb), or a bare .obj (framed by an
    /// automatic camera). Omitted: the built-in default scene.
    pub(super) scene: Option<PathBuf>,

    /// A glTF scene's (or a TOML [gltf] file's) camera: a camera or node name, or an index into
    /// cameras[] [default: the TOML's [gltf] camera, else the first camera node of the default
    /// scene, depth first; none: a framing camera].
    #[arg(long, value_name = "NAME|INDEX")]
    pub(super) camera: Option<String>,

    /// Frames per second of a glTF animation (also a TOML scene's [gltf] file): --frame F poses
    /// it at F / fps seconds [default: the TOML's [gltf] fps, else 24].
    #[arg(long, value_name = "FPS", value_parser = positive)]
    pub(super) fps: Option<f64>,

    /// Let a glTF file's buffers and images be files outside its folder (absolute URIs, or ones
    /// climbing out with ..), which are refused otherwise (also a TOML's [gltf]
    /// allow_outside_uris = true).
    #[arg(long)]
    pub(super) allow_outside_uris: bool,

    /// Image width in pixels, overriding the scene's [image] width (1..=32768).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_IMAGE_SIDE)))]
    pub(super) width: Option<u32>,

    /// Image height in pixels, overriding the scene's [image] height (1..=32768).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_IMAGE_SIDE)))]
    pub(super) height: Option<u32>,

    /// Worker threads [default: one per core]. The output is identical at any count.
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=1024))]
    pub(super) threads: Option<u16>,

    /// No progress bar and no summary line (warnings and errors are still printed).
    #[arg(short, long)]
    pub(super) quiet: bool,

    /// Camera rays per pixel for the colour (stratified, the same at any thread count), overriding
    /// the scene's [render] spp; depth, normals and ids always come from the pixel-centre ray.
    /// The ray tracer's only: the rasterizer takes one sample.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_SAMPLES_PER_PIXEL)))]
    pub(super) spp: Option<u32>,

    /// Pose the scene's key-frame animation at this frame (fractions interpolate too)
    /// [default: 0]. Before the first key and after the last, the nearest key holds.
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = finite)]
    pub(super) frame: Option<f64>,

    /// Refuse to start when the estimated memory (meshes, textures, key frames, BVH, raster
    /// triangles, images of the --crop or --tile window) exceeds this many GiB; while loading,
    /// each file, texture, buffer, mesh, track and inversion is reserved against it before it is
    /// read or made [default: three quarters of the machine's physical memory].
    #[arg(long, value_name = "GiB", value_parser = positive)]
    pub(super) memory_limit: Option<f64>,

    /// BVH build quality for the ray tracer [default: fast when only the pixel-centre camera rays
    /// are traced, high when the scene has lights or an environment, or more than one sample per
    /// pixel]. Fast builds about twice as quickly and traces camera rays (coherent packets) as fast
    /// as high; high traces shadow rays, bounces and extra samples (one by one) about 1.2–1.7×
    /// faster. The image is the same either way.
    #[arg(long, value_enum)]
    pub(super) bvh: Option<BvhQuality>,
}

/// The BVH quality to build for `scene`: the user's, else [`SceneArgs::bvh`]'s default.
pub(super) fn bvh_quality(input: &SceneArgs, scene: &Scene) -> BvhQuality {
    input.bvh.unwrap_or_else(|| BvhQuality::default_for(scene))
}

/// The most frames one `--frames` renders.
pub(super) const MAX_FRAMES: i64 = 100_000;

pub(super) fn frame_range(text: &str) -> Result<(i64, i64), String> {
    let parse = |s: &str| s.trim().parse::<i64>().ok();
    match text.split_once("..").map(|(a, b)| (parse(a), parse(b))) {
        Some((Some(a), Some(b))) if a <= b && b.checked_sub(a).is_some_and(|n| n < MAX_FRAMES) => {
            Ok((a, b))
        }
        Some((Some(a), Some(b))) if a <= b => {
            Err(format!("'{text}' is more than {MAX_FRAMES} frames"))
        }
        Some((Some(_), Some(_))) => Err(format!("'{text}': the first frame comes after the last")),
        _ => Err(format!(
            "'{text}' is not a range of whole frames like 0..24"
        )),
    }
}

/// `--miss-value`: `inf` (or `+inf`, `-inf`), or a number representable as a 32-bit float; NaN is
/// refused (it would make every comparison with the depth false).
pub(super) fn miss_value(text: &str) -> Result<f32, String> {
    let value = text
        .trim()
        .parse::<f64>()
        .map_err(|_| format!("'{text}' is neither inf nor a number"))?;
    if value.is_nan() {
        return Err(format!(
            "'{text}': NaN cannot mark a miss (use inf or a number)"
        ));
    }
    if value.is_finite() && !(value as f32).is_finite() {
        return Err(format!(
            "'{text}' is beyond the range of the 32-bit float depth (±3.4e38)"
        ));
    }
    Ok(value as f32)
}

pub(super) fn finite(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        _ => Err(format!("'{text}' is not a finite number")),
    }
}

pub(super) fn positive(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x > 0.0 && x.is_finite() => Ok(x),
        _ => Err(format!("'{text}' is not a finite number > 0")),
    }
}

pub(super) fn non_negative(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x >= 0.0 && x.is_finite() => Ok(x),
        _ => Err(format!("'{text}' is not a finite number ≥ 0")),
    }
}

pub(super) fn set_threads(threads: Option<u16>) -> Result<()> {
    if let Some(n) = threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(usize::from(n))
            .build_global()
            .context("cannot set up the worker threads")?;
    }
    Ok(())
}

/// Loads the scene (or the default one), prints its warnings, applies the size flags and the
/// thread count, and checks that running `paths` on it fits the memory limit, with films of the
/// pixels that `window` (given the image's width and height) asks for, else of the whole image.
/// Returns the scene, the load time in ms, the memory estimate in bytes and the window.
pub(super) fn load(
    input: &SceneArgs,
    paths: memory::Paths,
    window: impl FnOnce(u32, u32) -> Result<Option<Tile>>,
) -> Result<(Scene, f64, u64, Option<Tile>)> {
    set_threads(input.threads)?;
    let start = Instant::now();
    let limit = input
        .memory_limit
        .map_or_else(memory::default_limit, memory::bytes_from_gib);
    let gltf = crate::scene::gltf::GltfOptions {
        camera: match &input.camera {
            Some(name) => crate::scene::gltf::CameraChoice::Named(name.clone()),
            None => crate::scene::gltf::CameraChoice::First,
        },
        fps: input.fps,
        allow_outside_uris: input.allow_outside_uris,
    };
    let mut scene = match &input.scene {
        Some(path) => Scene::load_with(path, LoadBudget::new(limit), &gltf)?,
        None => Scene::default_scene()?,
    };
    for warning in &scene.warnings {
        eprintln!("warning: {warning}");
    }
    if input.width.is_some() || input.height.is_some() {
        let w = input.width.unwrap_or(scene.camera.width);
        let h = input.height.unwrap_or(scene.camera.height);
        crate::scene::check_image_size(w, h)
            .map_err(|(_, m)| usage(format!("--width/--height: {m}")))?;
        scene.set_resolution(w, h);
    }
    if let Some(frame) = input.frame {
        scene.set_frame(frame);
    }
    if let Some(spp) = input.spp {
        scene.lighting.samples_per_pixel = spp;
    }
    let window = window(scene.camera.width, scene.camera.height)?;
    let full = Tile::full(scene.camera.width, scene.camera.height);
    let pixels = window.unwrap_or(full).pixel_count() as u64;
    let estimate = memory::estimate_window(&scene, paths, pixels);
    memory::check(&estimate, limit).map_err(|message| {
        let file = input
            .scene
            .as_ref()
            .map_or("<built-in default scene>".into(), |p| {
                p.display().to_string()
            });
        anyhow::anyhow!("{file}: {message}")
    })?;
    Ok((scene, milliseconds(start), estimate.total(), window))
}
