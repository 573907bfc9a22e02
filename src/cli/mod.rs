//! The command line: flags are parsed by clap and validated (outputs, sizes) before any work
//! starts, then the command runs. Exit codes: 0 success, 2 bad usage, 3 depth-check disagreement,
//! 130 interrupted (SIGINT, SIGTERM or SIGHUP; unfinished outputs are removed), 1 any other failure.

use crate::outputs::{check_output_location, check_outputs, OutputFile};
use crate::scene::Scene;
use anyhow::Result;
use clap::{Parser, Subcommand};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

mod args;
mod bench;
mod check;
mod farm;
mod image;

use bench::{run_bench, BenchArgs};
use check::{run_check, CheckArgs};
use image::{run_image, Method, OutputArgs};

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
    /// Ray-trace a scene into an OpenEXR file (R G B A Z N.X N.Y N.Z id.instance id.primitive, or
    /// the --channels asked for).
    ///
    /// Z is the planar view depth d = t/sinθ (+inf, or --miss-value, where nothing was hit, with
    /// A = 0). No output may be a file the run reads (by file identity) or another output.
    /// With no arguments, renders the built-in default scene to out/render.exr and
    /// out/render.png.
    #[command(after_long_help = CONVENTIONS)]
    Render(OutputArgs),

    /// Rasterize a scene with the forward perspective sandwich into the same EXR layout.
    ///
    /// Vertices become mass-points q(N,−θ/2)(P−E)q(N,−θ/2); triangles are clipped at mass
    /// 1e-4·sinθ (a planar depth of 1e-4, the ray tracer's near plane), pixel centres follow the top-left fill rule, the smaller
    /// mass wins, and Z = m/sinθ. Colour is headlight shading: the scene's lights, mirrors,
    /// textures and --spp are the ray tracer's (render). With no arguments: the default scene to
    /// out/raster.exr and out/raster.png. In --stats, build_ms is 0 (no BVH) and trace_ms equals
    /// raster_ms.
    #[command(after_long_help = CONVENTIONS)]
    Raster(OutputArgs),

    /// Render a scene with both paths and compare their depths pixel by pixel.
    ///
    /// Reports the pixels covered by both, by the ray tracer only and by the rasterizer only, the
    /// largest and mean absolute and relative depth errors over pixels both cover, and the worst
    /// pixel. Exits 0 when the paths agree within the tolerances, 3 when they do not.
    #[command(after_long_help = CONVENTIONS)]
    DepthCheck(CheckArgs),

    /// Assemble parts of one image (render or raster with --crop or --tile) into the whole EXR.
    ///
    /// The result is the same file, byte for byte, as the whole render with the same options. Parts
    /// are refused (exit 2, naming the files) when they overlap, leave a gap, come from different
    /// scenes, frames or options (their headers' image_hash differ), or were not written by
    /// quatrace.
    Merge(farm::MergeArgs),

    /// Hand a frame range, split into bands, to a render farm's scheduler.
    #[command(subcommand)]
    Farm(farm::FarmCommand),

    /// Measure BVH build, primary-ray trace and raster on procedural scenes or scene files.
    ///
    /// Built-in scenes (generated in code): sphere-10k, sphere-100k, sphere-1m, sphere-4m (a bumpy
    /// UV sphere r = 1 + 0.06·sin5ϑ·cos7φ filling ~30 % of the frame), instances-16 (the 1M sphere
    /// 16 times on a 4×4 grid, random unit quaternions, scales 0.6..1.2) and instances-1000 (a 100k
    /// sphere 1000 times). Trace and raster times are medians of --repeat frames after one warm-up
    /// frame; memory is BVH + triangle bytes per unique triangle and the peak RSS so far.
    Bench(BenchArgs),
}

/// A usage error found while validating flags (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct UsageError(String);

/// The paths disagree (exit code 3).
#[derive(Debug, thiserror::Error)]
#[error("the ray tracer and the rasterizer disagree beyond the tolerances")]
struct Disagreement;

/// Runs the command line and returns the process exit code.
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return e.exit_code();
        }
    };
    stop_cleanly_on_interrupt();
    let result = match cli.command {
        Command::Render(args) => run_image(&args, Method::RayTrace),
        Command::Raster(args) => run_image(&args, Method::Rasterize),
        Command::DepthCheck(args) => run_check(&args),
        Command::Merge(args) => farm::run_merge(&args),
        Command::Farm(command) => farm::run_farm(&command),
        Command::Bench(args) => run_bench(&args),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.downcast_ref::<UsageError>().is_some()
                || e.downcast_ref::<crate::farm::merge::MergeError>().is_some()
            {
                2
            } else if e.downcast_ref::<Disagreement>().is_some() {
                3
            } else {
                1
            }
        }
    }
}

/// Exit code after SIGINT, SIGTERM or SIGHUP (128 + SIGINT, the shells' convention).
const INTERRUPTED: i32 = 130;

/// On SIGINT, SIGTERM or SIGHUP: remove the temporary files of outputs still being written (so a
/// target keeps its previous content) and exit with [`INTERRUPTED`].
fn stop_cleanly_on_interrupt() {
    let installed = ctrlc::set_handler(|| {
        let _no_more_renames = crate::film::discard_unfinished_outputs();
        eprintln!("\ninterrupted: unfinished outputs removed");
        std::process::exit(INTERRUPTED);
    });
    if let Err(e) = installed {
        eprintln!("warning: cannot handle interrupts ({e}); an interrupted write may leave a temporary file");
    }
}

fn usage(message: String) -> anyhow::Error {
    UsageError(message).into()
}

/// Refuses outputs that would land under a file or on a directory (before the scene is read).
fn check_output_locations(outputs: &[OutputFile]) -> Result<()> {
    outputs
        .iter()
        .try_for_each(|out| check_output_location(&out.path).map_err(usage))
}

/// The outputs that `(flag, path)` pairs name.
fn named_outputs<'a>(
    flags: impl IntoIterator<Item = (&'static str, Option<&'a PathBuf>)>,
) -> Vec<OutputFile> {
    flags
        .into_iter()
        .filter_map(|(flag, path)| path.map(|p| OutputFile::new(p, flag)))
        .collect()
}

/// Refuses outputs that are files the scene was read from, or that name one file twice.
fn check_no_clash(outputs: &[OutputFile], scene: &Scene) -> Result<()> {
    check_outputs(outputs, &scene.inputs).map_err(usage)
}

fn milliseconds(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    let json = serde_json::to_string_pretty(value)?;
    crate::film::write_atomically(path, |file| Ok(file.write_all((json + "\n").as_bytes())?))
}
