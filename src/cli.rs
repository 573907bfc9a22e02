//! The command line: flags are parsed by clap, validated once into a [`RenderJob`], then run.
//! Exit codes: 0 success, 2 bad usage, 1 any other failure.

use crate::accel::Accel;
use crate::render::render;
use crate::scene::{Scene, MAX_IMAGE_SIDE};
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use obvhs::BvhBuildParams;
use std::path::{Path, PathBuf};
use std::time::Instant;

const CONVENTIONS: &str = "\
Camera convention: right-handed, glTF/OpenGL style. A camera is a position E and a unit quaternion
q (written [x, y, z, w]) that maps camera-local directions to world: right R = qXq*, up U = qYq*,
view normal N = q(-Z)q*. Pixel (i, j) counts i from the left and j from the top; its centre is
(i + 1/2, j + 1/2). A primary ray is the inverse perspective sandwich q(N,θ/2)(O + cotθN + w)q(N,θ/2)
= cscθN + w, and a hit at ray parameter t has mass t and planar depth Z = t/sinθ.";

/// quatrace: an offline ray tracer with quaternion-sandwich cameras and instances.
#[derive(Debug, Parser)]
#[command(name = "quatrace", version, about, after_long_help = CONVENTIONS)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Ray-trace a scene into an OpenEXR file (R, G, B, A, Z as 32-bit float).
    ///
    /// Z is the planar view depth d = t/sinθ (+inf where nothing was hit, with A = 0).
    /// With no arguments, renders the built-in default scene to out/render.exr and
    /// out/render.png.
    #[command(after_long_help = CONVENTIONS)]
    Render(RenderArgs),
}

#[derive(Debug, clap::Args)]
struct RenderArgs {
    /// Scene to render: a TOML scene file, or a bare .obj (framed by an automatic camera).
    /// Omitted: the built-in default scene.
    scene: Option<PathBuf>,

    /// Output OpenEXR file [default: out/render.exr, which also writes out/render.png].
    #[arg(short, long, value_name = "OUT.exr")]
    output: Option<PathBuf>,

    /// Also write a tone-mapped sRGB preview PNG.
    #[arg(long, value_name = "FILE.png")]
    png: Option<PathBuf>,

    /// Also write a depth visualisation PNG (near bright, far dark, misses black).
    #[arg(long, value_name = "FILE.png")]
    depth_png: Option<PathBuf>,

    /// Image width in pixels, overriding the scene's [image] width (1..=32768).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_IMAGE_SIDE)))]
    width: Option<u32>,

    /// Image height in pixels, overriding the scene's [image] height (1..=32768).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_IMAGE_SIDE)))]
    height: Option<u32>,

    /// Worker threads [default: one per core]. The image is identical at any count.
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=1024))]
    threads: Option<u16>,

    /// No progress bar and no summary line (warnings and errors are still printed).
    #[arg(short, long)]
    quiet: bool,

    /// Write statistics as JSON: triangles, instances, width, height, build_ms, trace_ms,
    /// mrays_per_s (and load_ms, write_ms, mesh_triangles, covered_pixels, bvh_bytes).
    #[arg(long, value_name = "FILE.json")]
    stats: Option<PathBuf>,
}

/// A usage error found while validating flags (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct UsageError(String);

/// A render, with every flag validated and every default resolved.
#[derive(Debug)]
pub struct RenderJob {
    scene: Option<PathBuf>,
    output: PathBuf,
    png: Option<PathBuf>,
    depth_png: Option<PathBuf>,
    size: Option<(Option<u32>, Option<u32>)>,
    threads: Option<u16>,
    quiet: bool,
    stats: Option<PathBuf>,
}

/// Runs the command line and returns the process exit code.
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return e.exit_code();
        }
    };
    let result = match cli.command {
        Command::Render(args) => resolve(args).and_then(|job| run(&job)),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.downcast_ref::<UsageError>().is_some() {
                2
            } else {
                1
            }
        }
    }
}

fn usage(message: String) -> anyhow::Error {
    UsageError(message).into()
}

/// Validates flags into a job: output defaults, and outputs that would overwrite the input or
/// land in a missing directory are refused before any work starts.
fn resolve(args: RenderArgs) -> Result<RenderJob> {
    let default_output = args.output.is_none();
    let output = args
        .output
        .unwrap_or_else(|| PathBuf::from("out/render.exr"));
    let png = match (&args.png, default_output) {
        (None, true) => Some(PathBuf::from("out/render.png")),
        _ => args.png,
    };
    if default_output {
        std::fs::create_dir_all("out")
            .context("cannot create the default output directory out/")?;
    }
    let outputs = [
        Some(&output),
        png.as_ref(),
        args.depth_png.as_ref(),
        args.stats.as_ref(),
    ];
    for out in outputs.into_iter().flatten() {
        check_output_path(out, args.scene.as_deref())?;
    }
    let size = (args.width.is_some() || args.height.is_some()).then_some((args.width, args.height));
    Ok(RenderJob {
        scene: args.scene,
        output,
        png,
        depth_png: args.depth_png,
        size,
        threads: args.threads,
        quiet: args.quiet,
        stats: args.stats,
    })
}

fn check_output_path(out: &Path, scene: Option<&Path>) -> Result<()> {
    let dir = match out.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(usage(format!(
            "{}: the output directory {} does not exist",
            out.display(),
            dir.display()
        )));
    }
    if out.is_dir() {
        return Err(usage(format!(
            "{}: the output path is a directory",
            out.display()
        )));
    }
    if let Some(scene) = scene {
        let same = match (out.canonicalize(), scene.canonicalize()) {
            (Ok(a), Ok(b)) => a == b,
            _ => false,
        };
        if same {
            return Err(usage(format!(
                "{}: the output would overwrite the input scene",
                out.display()
            )));
        }
    }
    Ok(())
}

/// Statistics of one render, written by `--stats`.
#[derive(Debug, serde::Serialize)]
struct Stats {
    triangles: usize,
    mesh_triangles: usize,
    instances: usize,
    width: u32,
    height: u32,
    load_ms: f64,
    build_ms: f64,
    trace_ms: f64,
    write_ms: f64,
    mrays_per_s: f64,
    covered_pixels: usize,
    bvh_bytes: usize,
}

fn milliseconds(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// Runs a render job: load, build, trace, write.
pub fn run(job: &RenderJob) -> Result<()> {
    if let Some(n) = job.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(usize::from(n))
            .build_global()
            .context("cannot set up the worker threads")?;
    }
    let start = Instant::now();
    let mut scene = match &job.scene {
        Some(path) => Scene::load(path)?,
        None => Scene::default_scene()?,
    };
    for warning in &scene.warnings {
        eprintln!("warning: {warning}");
    }
    if let Some((w, h)) = job.size {
        let (w, h) = (
            w.unwrap_or(scene.camera.width),
            h.unwrap_or(scene.camera.height),
        );
        crate::scene::check_image_size(w, h)
            .map_err(|(_, m)| usage(format!("--width/--height: {m}")))?;
        scene.set_resolution(w, h);
    }
    let load_ms = milliseconds(start);

    let start = Instant::now();
    let accel = Accel::build(&scene, BvhBuildParams::very_fast_build());
    let build_ms = milliseconds(start);
    for warning in accel.warnings(&scene) {
        eprintln!("warning: {warning}");
    }

    let progress = if job.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(0).with_style(
            ProgressStyle::with_template(
                "tracing {bar:40} {percent:>3}% {elapsed_precise} (eta {eta})",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        )
    };
    let start = Instant::now();
    let film = render(&scene, &accel, &progress);
    let trace_ms = milliseconds(start);
    progress.finish_and_clear();

    let start = Instant::now();
    film.write_exr(&job.output)?;
    if let Some(png) = &job.png {
        film.write_png(png)?;
    }
    if let Some(depth_png) = &job.depth_png {
        film.write_depth_png(depth_png)?;
    }
    let write_ms = milliseconds(start);

    let rays = f64::from(film.width) * f64::from(film.height);
    let stats = Stats {
        triangles: scene.instanced_triangle_count(),
        mesh_triangles: scene.meshes.iter().map(|m| m.triangles.len()).sum(),
        instances: scene.instances.len(),
        width: film.width,
        height: film.height,
        load_ms,
        build_ms,
        trace_ms,
        write_ms,
        mrays_per_s: rays / (trace_ms * 1e3).max(1e-9),
        covered_pixels: film.covered_pixels(),
        bvh_bytes: accel.memory_bytes(),
    };
    if !job.quiet {
        eprintln!(
            "rendered {}×{}: {} triangles in {} instances; load {:.0} ms, BVH build {:.0} ms, trace {:.0} ms ({:.2} Mrays/s), write {:.0} ms -> {}",
            stats.width,
            stats.height,
            stats.triangles,
            stats.instances,
            stats.load_ms,
            stats.build_ms,
            stats.trace_ms,
            stats.mrays_per_s,
            stats.write_ms,
            job.output.display()
        );
    }
    if let Some(path) = &job.stats {
        let json = serde_json::to_string_pretty(&stats)?;
        crate::film::write_atomically(path, |tmp| Ok(std::fs::write(tmp, json + "\n")?))?;
    }
    if stats.covered_pixels == 0 && !scene.instances.is_empty() && !job.quiet {
        eprintln!(
            "warning: no pixel sees any geometry: is the camera looking away from the scene?"
        );
    }
    Ok(())
}
