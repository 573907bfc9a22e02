//! The command line: flags are parsed by clap and validated (outputs, sizes) before any work
//! starts, then the command runs. Exit codes: 0 success, 2 bad usage, 3 depth-check disagreement,
//! 130 interrupted (SIGINT, SIGTERM or SIGHUP; unfinished outputs are removed), 1 any other failure.

use crate::accel::{Accel, BvhQuality};
use crate::depth_check::{
    compare, write_diff_exr, write_heatmap, CheckReport, DEFAULT_COVERAGE_TOL, DEFAULT_REL_TOL,
};
use crate::farm::ImageIdentity;
use crate::film::{Channel, ChannelSet, Compression, ExrOptions, Film, Layout, Tile};
use crate::memory;
use crate::outputs::{check_output_location, check_outputs, OutputFile};
use crate::raster::{rasterize, rasterize_window};
use crate::render::{render, render_window};
use crate::scene::Lighting;
use crate::scene::{LoadBudget, Scene, MAX_IMAGE_SIDE, MAX_SAMPLES_PER_PIXEL};
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Instant;

mod farm;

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

#[derive(Debug, clap::Args)]
struct BenchArgs {
    /// A scene to measure: a built-in name or a scene file (repeatable) [default: every built-in].
    #[arg(long = "scene", value_name = "S")]
    scenes: Vec<String>,

    /// Image width in pixels.
    #[arg(long, default_value_t = 1920, value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_IMAGE_SIDE)))]
    width: u32,

    /// Image height in pixels.
    #[arg(long, default_value_t = 1080, value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_IMAGE_SIDE)))]
    height: u32,

    /// Worker threads [default: one per core].
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=1024))]
    threads: Option<u16>,

    /// Timed frames per measurement (after one warm-up frame); the median is reported.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u16).range(1..=1000))]
    repeat: u16,

    /// BVH build quality to measure.
    #[arg(long, value_enum, default_value_t = BvhQuality::Fast)]
    bvh: BvhQuality,

    /// The channels each measured frame computes (as `render --channels`) [default: all but
    /// distance]; `Z` measures the depth-map fast path.
    #[arg(long, value_name = "LIST", value_parser = ChannelSet::parse)]
    channels: Option<ChannelSet>,

    /// Write the measurements as JSON.
    #[arg(long, value_name = "F.json")]
    json: Option<PathBuf>,
}

/// What every command reads: the scene and how to run.
#[derive(Debug, clap::Args)]
struct SceneArgs {
    /// Scene: a TOML scene file, a glTF 2.0 file (.gltf or .glb), or a bare .obj (framed by an
    /// automatic camera). Omitted: the built-in default scene.
    scene: Option<PathBuf>,

    /// A glTF scene's (or a TOML [gltf] file's) camera: a camera or node name, or an index into
    /// cameras[] [default: the TOML's [gltf] camera, else the first camera node of the default
    /// scene, depth first; none: a framing camera].
    #[arg(long, value_name = "NAME|INDEX")]
    camera: Option<String>,

    /// Frames per second of a glTF animation (also a TOML scene's [gltf] file): --frame F poses
    /// it at F / fps seconds [default: the TOML's [gltf] fps, else 24].
    #[arg(long, value_name = "FPS", value_parser = positive)]
    fps: Option<f64>,

    /// Image width in pixels, overriding the scene's [image] width (1..=32768).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_IMAGE_SIDE)))]
    width: Option<u32>,

    /// Image height in pixels, overriding the scene's [image] height (1..=32768).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_IMAGE_SIDE)))]
    height: Option<u32>,

    /// Worker threads [default: one per core]. The output is identical at any count.
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=1024))]
    threads: Option<u16>,

    /// No progress bar and no summary line (warnings and errors are still printed).
    #[arg(short, long)]
    quiet: bool,

    /// Camera rays per pixel for the colour (stratified, the same at any thread count), overriding
    /// the scene's [render] spp; depth, normals and ids always come from the pixel-centre ray.
    /// The ray tracer's only: the rasterizer takes one sample.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_SAMPLES_PER_PIXEL)))]
    spp: Option<u32>,

    /// Pose the scene's key-frame animation at this frame (fractions interpolate too)
    /// [default: 0]. Before the first key and after the last, the nearest key holds.
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = finite)]
    frame: Option<f64>,

    /// Refuse to start when the estimated memory (meshes, BVH, raster triangles, images) exceeds
    /// this many GiB [default: three quarters of the machine's physical memory].
    #[arg(long, value_name = "GiB", value_parser = positive)]
    memory_limit: Option<f64>,

    /// BVH build quality for the ray tracer [default: fast when only the pixel-centre camera rays
    /// are traced, high when the scene has lights or an environment, or more than one sample per
    /// pixel]. Fast builds about twice as quickly and traces camera rays (coherent packets) as fast
    /// as high; high traces shadow rays, bounces and extra samples (one by one) about 1.2–1.7×
    /// faster. The image is the same either way.
    #[arg(long, value_enum)]
    bvh: Option<BvhQuality>,
}

/// The BVH quality to build for `scene`: the user's, else [`SceneArgs::bvh`]'s default.
fn bvh_quality(input: &SceneArgs, scene: &Scene) -> BvhQuality {
    input.bvh.unwrap_or_else(|| BvhQuality::default_for(scene))
}

#[derive(Debug, clap::Args)]
struct OutputArgs {
    #[command(flatten)]
    input: SceneArgs,

    /// Output OpenEXR file [default: out/render.exr (raster: out/raster.exr), which also writes
    /// the matching .png when colour is among the --channels].
    #[arg(short, long, value_name = "OUT.exr")]
    output: Option<PathBuf>,

    /// Render the key-frame animation's frames A to B (inclusive, integers) into OUT_AAAA.exr …
    /// OUT_BBBB.exr (and likewise every other output), instead of one image into OUT.exr.
    #[arg(long, value_name = "A..B", value_parser = frame_range, conflicts_with = "frame", allow_hyphen_values = true)]
    frames: Option<(i64, i64)>,

    /// Render only the pixels [X0, X1) × [Y0, Y1) (from the top-left corner, inside the image):
    /// an EXR whose data window is the crop and whose display window the whole image, each pixel
    /// the same as in the whole render. `quatrace merge` assembles such parts.
    #[arg(long, value_name = "X0,Y0,X1,Y1", value_parser = crate::farm::parse_crop)]
    crop: Option<Tile>,

    /// Render only the K-th (from 0, top first) of N near-equal horizontal bands (as --crop).
    #[arg(long, value_name = "K/N", value_parser = crate::farm::Band::parse, conflicts_with = "crop")]
    tile: Option<crate::farm::Band>,

    /// Skip a frame whose EXR already exists and is this very image: its header's image_hash
    /// (scene, files, options) and window match this run's, and it reads back whole. A farm's
    /// retried or requeued task so never redoes finished work.
    #[arg(long)]
    skip_existing: bool,

    /// The EXR channels to compute and write, comma-separated: R G B A Z N.X N.Y N.Z
    /// id.instance id.primitive distance, with N and id for their groups [default: all but
    /// distance]. What is not asked for is not computed: `--channels Z` is the depth-map fast path
    /// (no shading, no lights, no extra samples). Every channel written is the same, bit for bit,
    /// as in a render of all of them.
    #[arg(long, value_name = "LIST", value_parser = ChannelSet::parse)]
    channels: Option<ChannelSet>,

    /// Extra EXR channels beside --channels (or the default ones): `distance` (Euclidean distance
    /// from the eye, +inf where missed).
    #[arg(long = "aov", value_enum, value_name = "NAME")]
    aovs: Vec<Aov>,

    /// Channel names for a compositor. Names only: every value and type is the same in each
    /// layout. The header records the layout.
    #[arg(long, value_enum, default_value_t = Layout::Plain, value_name = "LAYOUT")]
    layout: Layout,

    /// What Z and distance hold where the ray missed: inf, or any number (Cycles' depth pass uses
    /// 1e10, Mitsuba and pbrt 0). A still tells hits (1) from misses (0). The header records it.
    #[arg(long, value_name = "inf|X", default_value = "inf", value_parser = miss_value, allow_hyphen_values = true)]
    miss_value: f32,

    /// Lossless EXR compression; every value is the same in each.
    #[arg(long, value_enum, default_value_t = Compression::Rle, value_name = "C")]
    compression: Compression,

    /// Store colour (R G B A) and normals as 16-bit floats, as Blender and Nuke do for beauty
    /// passes; depth, distance and ids stay 32-bit (a half is ~5 cm coarse at 100 m).
    #[arg(long)]
    half: bool,

    /// Also write a tone-mapped sRGB preview PNG.
    #[arg(long, value_name = "FILE.png")]
    png: Option<PathBuf>,

    /// Also write a depth visualisation PNG (near bright, far dark, misses black).
    #[arg(long, value_name = "FILE.png")]
    depth_png: Option<PathBuf>,

    /// Write statistics as JSON: triangles, instances, width, height, build_ms, trace_ms,
    /// mrays_per_s (and load_ms, write_ms, mesh_triangles, covered_pixels, bvh_bytes,
    /// memory_estimate_mib, peak_rss_mib, kernel: the instruction set the kernels ran with, x86-64-v3 or
    /// baseline, see QUATRACE_KERNEL in docs/performance.md; bvh, the quality built, for render; raster_ms for
    /// raster).
    #[arg(long, value_name = "FILE.json")]
    stats: Option<PathBuf>,
}

/// An EXR channel written only on request.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Aov {
    /// `distance`: ‖P − E‖, the Euclidean distance from the eye to the pixel-centre hit.
    Distance,
}

#[derive(Debug, clap::Args)]
struct CheckArgs {
    #[command(flatten)]
    input: SceneArgs,

    /// Largest relative depth error |Z_ray − Z_raster| / max(Z_ray, Z_raster) accepted.
    #[arg(long, default_value_t = DEFAULT_REL_TOL, value_name = "X", value_parser = non_negative)]
    rel_tol: f64,

    /// Largest fraction of the image that may be covered by only one of the paths.
    #[arg(long, default_value_t = DEFAULT_COVERAGE_TOL, value_name = "X", value_parser = non_negative)]
    coverage_tol: f64,

    /// Write both depths and their difference as EXR (ray.Z, raster.Z, ray.A, raster.A, diff.Z,
    /// rel).
    #[arg(long, value_name = "DIFF.exr")]
    diff: Option<PathBuf>,

    /// Write a PNG showing where the paths differ (grey: agree; yellow→red: error growing to the
    /// tolerance; magenta: beyond it; cyan: ray only; green: raster only).
    #[arg(long, value_name = "P.png")]
    heatmap: Option<PathBuf>,

    /// Write the report as JSON.
    #[arg(long, value_name = "F.json")]
    json: Option<PathBuf>,
}

/// The most frames one `--frames` renders.
const MAX_FRAMES: i64 = 100_000;

fn frame_range(text: &str) -> Result<(i64, i64), String> {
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
fn miss_value(text: &str) -> Result<f32, String> {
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

fn finite(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        _ => Err(format!("'{text}' is not a finite number")),
    }
}

fn positive(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x > 0.0 && x.is_finite() => Ok(x),
        _ => Err(format!("'{text}' is not a finite number > 0")),
    }
}

fn non_negative(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x >= 0.0 && x.is_finite() => Ok(x),
        _ => Err(format!("'{text}' is not a finite number ≥ 0")),
    }
}

/// A usage error found while validating flags (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct UsageError(String);

/// The paths disagree (exit code 3).
#[derive(Debug, thiserror::Error)]
#[error("the ray tracer and the rasterizer disagree beyond the tolerances")]
struct Disagreement;

/// Which path makes the image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Method {
    /// The inverse sandwich: primary rays through the BVH.
    RayTrace,
    /// The forward sandwich: projected, clipped, scanned triangles.
    Rasterize,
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

/// The files an image command writes, with defaults resolved.
struct Outputs {
    exr: PathBuf,
    png: Option<PathBuf>,
    depth_png: Option<PathBuf>,
    stats: Option<PathBuf>,
}

impl Outputs {
    /// Every file written, labelled by its flag: for `--frames A..B`, those of each frame.
    fn files(&self, frames: Option<(i64, i64)>) -> Vec<OutputFile> {
        let of = |outputs: &Outputs, frame: String| {
            let mut files = named_outputs([
                ("-o", Some(&outputs.exr)),
                ("--png", outputs.png.as_ref()),
                ("--depth-png", outputs.depth_png.as_ref()),
                ("--stats", outputs.stats.as_ref()),
            ]);
            for file in &mut files {
                file.flag += &frame;
            }
            files
        };
        match frames {
            None => of(self, String::new()),
            Some((first, last)) => (first..=last)
                .flat_map(|f| of(&self.for_frame(f), format!(" (frame {f})")))
                .collect(),
        }
    }

    /// The files of one frame of a sequence: `NAME_0007.EXT` for `NAME.EXT` at frame 7.
    fn for_frame(&self, frame: i64) -> Self {
        let numbered = |path: &PathBuf| {
            let stem = path.file_stem().unwrap_or_default().to_string_lossy();
            let name = match path.extension() {
                Some(ext) => format!("{stem}_{frame:04}.{}", ext.to_string_lossy()),
                None => format!("{stem}_{frame:04}"),
            };
            path.with_file_name(name)
        };
        Self {
            exr: numbered(&self.exr),
            png: self.png.as_ref().map(numbered),
            depth_png: self.depth_png.as_ref().map(numbered),
            stats: self.stats.as_ref().map(numbered),
        }
    }
}

impl OutputArgs {
    /// How the EXR is written, from the flags; `--half` with no channel to store as half is a
    /// usage error (rather than silently ignored).
    fn exr_options(&self) -> Result<ExrOptions> {
        let mut channels = self.channels.unwrap_or(ChannelSet::DEFAULT);
        if self.aovs.contains(&Aov::Distance) {
            channels = channels.union(ChannelSet::of(&[Channel::Distance]));
        }
        if self.half && !channels.iter().any(Channel::may_be_half) {
            return Err(usage(format!(
                "--half: none of the channels asked for ({channels}) is stored as half; it \
                 applies to R, G, B, A, N.X, N.Y and N.Z (depth, distance and ids stay 32-bit)"
            )));
        }
        Ok(ExrOptions {
            channels,
            layout: self.layout,
            miss_value: self.miss_value,
            compression: self.compression,
            half: self.half,
        })
    }
}

/// The channels to compute: those written, and those the previews need; plus A if nothing else
/// would tell hits from misses (for the summary's coverage).
fn computed_channels(written: ChannelSet, outputs: &Outputs) -> ChannelSet {
    let mut computed = written;
    if outputs.png.is_some() {
        computed = computed.union(ChannelSet::of(&[
            Channel::R,
            Channel::G,
            Channel::B,
            Channel::A,
        ]));
    }
    if outputs.depth_png.is_some() {
        computed = computed.union(ChannelSet::of(&[Channel::Z]));
    }
    if !computed.tells_coverage() {
        computed = computed.union(ChannelSet::of(&[Channel::A]));
    }
    computed
}

/// `-o` omitted: `out/NAME.exr`, and `out/NAME.png` when colour is written (`out/` is made when
/// they are written).
fn resolve_outputs(args: &OutputArgs, default_name: &str, written: ChannelSet) -> Result<Outputs> {
    let outputs = match &args.output {
        Some(exr) => Outputs {
            exr: exr.clone(),
            png: args.png.clone(),
            depth_png: args.depth_png.clone(),
            stats: args.stats.clone(),
        },
        None => Outputs {
            exr: PathBuf::from(format!("out/{default_name}.exr")),
            png: args.png.clone().or_else(|| {
                written
                    .has_color()
                    .then(|| format!("out/{default_name}.png").into())
            }),
            depth_png: args.depth_png.clone(),
            stats: args.stats.clone(),
        },
    };
    // The numbered files of --frames lie in the same directories.
    check_output_locations(&outputs.files(None))?;
    Ok(outputs)
}

fn milliseconds(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

fn set_threads(threads: Option<u16>) -> Result<()> {
    if let Some(n) = threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(usize::from(n))
            .build_global()
            .context("cannot set up the worker threads")?;
    }
    Ok(())
}

/// Loads the scene (or the default one), prints its warnings, applies the size flags and the
/// thread count, and checks that running `paths` on it fits the memory limit. Returns the scene,
/// the load time in ms and the memory estimate in bytes.
fn load(input: &SceneArgs, paths: memory::Paths) -> Result<(Scene, f64, u64)> {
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
    let estimate = memory::estimate(&scene, paths);
    memory::check(&estimate, limit).map_err(|message| {
        let file = input
            .scene
            .as_ref()
            .map_or("<built-in default scene>".into(), |p| {
                p.display().to_string()
            });
        anyhow::anyhow!("{file}: {message}")
    })?;
    Ok((scene, milliseconds(start), estimate.total()))
}

/// An image made by one method, with its timings.
struct Image {
    film: Film,
    /// The BVH quality built (ray tracer only).
    bvh: Option<BvhQuality>,
    build_ms: f64,
    trace_ms: f64,
    bvh_bytes: usize,
}

fn progress_bar(quiet: bool, what: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let template = format!("{what} {{bar:40}} {{percent:>3}}% {{elapsed_precise}} (eta {{eta}})");
    ProgressBar::new(0).with_style(
        ProgressStyle::with_template(&template).unwrap_or_else(|_| ProgressStyle::default_bar()),
    )
}

/// Makes the image of `channels` by `method`, of the pixels of `window` only if given.
fn make_image(
    scene: &Scene,
    method: Method,
    input: &SceneArgs,
    channels: ChannelSet,
    window: Option<Tile>,
) -> Image {
    let quiet = input.quiet;
    match method {
        Method::RayTrace => {
            let start = Instant::now();
            let bvh = bvh_quality(input, scene);
            let accel = Accel::build(scene, bvh.settings());
            let build_ms = milliseconds(start);
            for warning in accel.warnings(scene) {
                eprintln!("warning: {warning}");
            }
            let progress = progress_bar(quiet, "tracing");
            let start = Instant::now();
            let film = match window {
                Some(window) => render_window(scene, &accel, &progress, channels, window),
                None => render(scene, &accel, &progress, channels),
            };
            progress.finish_and_clear();
            Image {
                film,
                bvh: Some(bvh),
                build_ms,
                trace_ms: milliseconds(start),
                bvh_bytes: accel.memory_bytes(),
            }
        }
        Method::Rasterize => {
            let progress = progress_bar(quiet, "rasterizing");
            let start = Instant::now();
            let film = match window {
                Some(window) => rasterize_window(scene, &progress, channels, window),
                None => rasterize(scene, &progress, channels),
            };
            progress.finish_and_clear();
            Image {
                film,
                bvh: None,
                build_ms: 0.0,
                trace_ms: milliseconds(start),
                bvh_bytes: 0,
            }
        }
    }
}

/// Statistics of one image, written by `--stats`.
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
    #[serde(skip_serializing_if = "Option::is_none")]
    raster_ms: Option<f64>,
    write_ms: f64,
    mrays_per_s: f64,
    covered_pixels: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    bvh: Option<BvhQuality>,
    bvh_bytes: usize,
    /// The memory estimate checked against `--memory-limit`, and the peak resident memory of the
    /// process so far (VmHWM), in MiB.
    memory_estimate_mib: f64,
    peak_rss_mib: f64,
    /// The instruction set the trace and raster kernels ran with ([`crate::cpu::Kernel`]).
    kernel: &'static str,
}

/// `render` and `raster`: load, make the image, write it, report.
fn run_image(args: &OutputArgs, method: Method) -> Result<()> {
    let default_name = if method == Method::RayTrace {
        "render"
    } else {
        "raster"
    };
    let exr = args.exr_options()?;
    let outputs = resolve_outputs(args, default_name, exr.channels)?;
    let computed = computed_channels(exr.channels, &outputs);
    let paths = memory::Paths {
        ray_trace: method == Method::RayTrace,
        rasterize: method == Method::Rasterize,
    };
    let (mut scene, load_ms, memory_estimate) = load(&args.input, paths)?;
    check_no_clash(&outputs.files(args.frames), &scene)?;
    if !computed.has_color() {
        // Lights and samples only change colour: without it they would be wasted work.
        scene.lighting = Lighting::default();
    }
    if method == Method::Rasterize && scene.lighting.traces_single_rays() && !args.input.quiet {
        eprintln!(
            "note: the rasterizer shades with the headlight; this scene's lights, mirrors and \
             samples per pixel are render's"
        );
    }
    let (width, height) = (scene.camera.width, scene.camera.height);
    let window = image_window(args, width, height)?;
    let image = ImageJob {
        args,
        method,
        exr,
        computed,
        load_ms,
        memory_estimate_mib: memory_estimate as f64 / (1u64 << 20) as f64,
        identity: ImageIdentity::of_inputs(&scene, args.input.scene.is_none())?,
        window: window.unwrap_or(Tile::full(width, height)),
        cropped: window.is_some(),
    };
    match args.frames {
        None => image.render_frame(&scene, &outputs),
        Some((first, last)) => (first..=last).try_for_each(|frame| {
            scene.set_frame(frame as f64);
            image.render_frame(&scene, &outputs.for_frame(frame))
        }),
    }
}

/// The window `--crop` or `--tile` asks for in a `width × height` image, checked.
fn image_window(args: &OutputArgs, width: u32, height: u32) -> Result<Option<Tile>> {
    if let Some(crop) = args.crop {
        crate::farm::check_window(crop, width, height)
            .map_err(|m| usage(format!("--crop {crop}: {m}")))?;
        return Ok(Some(crop));
    }
    let Some(band) = args.tile else {
        return Ok(None);
    };
    band.window(width, height).map(Some).ok_or_else(|| {
        usage(format!(
            "--tile {}/{}: the image has only {height} rows, fewer than the {} bands asked for",
            band.index, band.count, band.count
        ))
    })
}

/// What `render` and `raster` make of each frame: the flags, the method, the EXR's options and
/// the channels computed.
struct ImageJob<'a> {
    args: &'a OutputArgs,
    method: Method,
    exr: ExrOptions,
    computed: ChannelSet,
    load_ms: f64,
    /// What [`memory::estimate`] expected the run to need, in MiB.
    memory_estimate_mib: f64,
    /// The scene's files, hashed for each frame's image hash.
    identity: ImageIdentity,
    /// The pixels rendered: the whole image unless `cropped` (`--crop`, `--tile`).
    window: Tile,
    cropped: bool,
}

impl ImageJob<'_> {
    /// The hash of the image of the scene as posed ([`ImageIdentity`]): of everything that
    /// changes its pixels.
    fn image_hash(&self, scene: &Scene) -> String {
        let exr = &self.exr;
        let settings = format!(
            "method = {:?}\nwidth = {}\nheight = {}\n{}spp = {}\n\
             channels = {}\nlayout = {}\nmiss_value = {:?}\ncompression = {:?}\nhalf = {}\n",
            self.method,
            scene.camera.width,
            scene.camera.height,
            scene.pose(),
            scene.lighting.samples_per_pixel,
            exr.channels,
            exr.layout,
            exr.miss_value,
            exr.compression,
            exr.half,
        );
        self.identity.image_hash(&settings)
    }

    /// Whether `--skip-existing` finds `exr` already holding this image's window (`hash`).
    fn already_done(&self, exr: &Path, hash: &str) -> bool {
        if !self.args.skip_existing || !exr.exists() {
            return false;
        }
        match crate::farm::merge::Part::read(exr) {
            Ok(part) if part.image_hash == hash && part.window == self.window => true,
            Ok(_) => {
                eprintln!(
                    "note: {} exists but is another image or window; rendering it again",
                    exr.display()
                );
                false
            }
            Err(e) => {
                eprintln!("note: {e}; rendering it again");
                false
            }
        }
    }

    /// Makes one image of the scene as posed and writes its outputs.
    fn render_frame(&self, scene: &Scene, outputs: &Outputs) -> Result<()> {
        let (args, method, load_ms) = (self.args, self.method, self.load_ms);
        let image_hash = self.image_hash(scene);
        if self.already_done(&outputs.exr, &image_hash) {
            if !args.input.quiet {
                eprintln!("skipped {}: already this image", outputs.exr.display());
            }
            return Ok(());
        }
        let window = self.cropped.then_some(self.window);
        let image = make_image(scene, method, &args.input, self.computed, window);
        let film = image.film;
        let (width, height, covered_pixels) = (film.width, film.height, film.covered_pixels());

        let start = Instant::now();
        if let Some(png) = &outputs.png {
            film.write_png(png)?;
        }
        if let Some(depth_png) = &outputs.depth_png {
            film.write_depth_png(depth_png)?;
        }
        film.write_exr(&outputs.exr, &scene.camera, &self.exr, &image_hash)?;
        let write_ms = milliseconds(start);

        // Camera rays: one per pixel for the rasterizer and for the ray tracer's depth, more when the
        // ray tracer takes several colour samples (secondary rays are not counted).
        let samples = match method {
            Method::RayTrace => scene.lighting.samples_per_pixel,
            Method::Rasterize => 1,
        };
        let camera_rays = f64::from(width) * f64::from(height) * f64::from(samples);
        let stats = Stats {
            triangles: scene.instanced_triangle_count(),
            mesh_triangles: scene.meshes.iter().map(|m| m.triangles.len()).sum(),
            instances: scene.instances.len(),
            width,
            height,
            load_ms,
            build_ms: image.build_ms,
            trace_ms: image.trace_ms,
            raster_ms: (method == Method::Rasterize).then_some(image.trace_ms),
            write_ms,
            mrays_per_s: camera_rays / (image.trace_ms * 1e3).max(1e-9),
            covered_pixels,
            bvh: image.bvh,
            bvh_bytes: image.bvh_bytes,
            memory_estimate_mib: self.memory_estimate_mib,
            peak_rss_mib: crate::bench::peak_rss_mib(),
            kernel: crate::cpu::Kernel::detected().name(),
        };
        if !args.input.quiet {
            let work = match method {
                Method::RayTrace => format!(
                    "BVH build {:.0} ms ({}), trace {:.0} ms ({:.2} Mrays/s)",
                    stats.build_ms,
                    stats.bvh.unwrap_or_default(),
                    stats.trace_ms,
                    stats.mrays_per_s
                ),
                Method::Rasterize => format!(
                    "raster {:.0} ms ({:.2} Mtris/s)",
                    stats.trace_ms,
                    stats.triangles as f64 / (stats.trace_ms * 1e3).max(1e-9)
                ),
            };
            eprintln!(
            "{} {}×{}: {} triangles in {} instances; load {:.0} ms, {work}, write {:.0} ms -> {}",
            if method == Method::RayTrace {
                "rendered"
            } else {
                "rasterized"
            },
            stats.width,
            stats.height,
            stats.triangles,
            stats.instances,
            stats.load_ms,
            stats.write_ms,
            outputs.exr.display()
        );
        }
        if let Some(path) = &outputs.stats {
            write_json(path, &stats)?;
        }
        if stats.covered_pixels == 0 && !scene.instances.is_empty() && !args.input.quiet {
            eprintln!(
                "warning: no pixel sees any geometry: is the camera looking away from the scene?"
            );
        }
        Ok(())
    }
}

fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    let json = serde_json::to_string_pretty(value)?;
    crate::film::write_atomically(path, |tmp| Ok(std::fs::write(tmp, json + "\n")?))
}

/// The JSON of `depth-check --json`: the comparison, the tolerances and the verdict.
/// `depth-check`: both paths on the same scene, compared pixel by pixel.
fn run_check(args: &CheckArgs) -> Result<()> {
    let outputs = named_outputs([
        ("--diff", args.diff.as_ref()),
        ("--heatmap", args.heatmap.as_ref()),
        ("--json", args.json.as_ref()),
    ]);
    check_output_locations(&outputs)?;
    let both = memory::Paths {
        ray_trace: true,
        rasterize: true,
    };
    let (mut scene, ..) = load(&args.input, both)?;
    check_no_clash(&outputs, &scene)?;
    // Only depths are compared: the lights and samples of colour would be wasted work.
    scene.lighting = Lighting::default();
    let depths = ChannelSet::of(&[Channel::A, Channel::Z]);
    let ray = make_image(&scene, Method::RayTrace, &args.input, depths, None);
    let raster = make_image(&scene, Method::Rasterize, &args.input, depths, None);
    let comparison = compare(&ray.film, &raster.film);
    let pass = comparison.passes(args.rel_tol, args.coverage_tol);
    println!("{}", comparison.report(args.rel_tol, args.coverage_tol));
    if let Some(path) = &args.diff {
        write_diff_exr(&ray.film, &raster.film, path)?;
    }
    if let Some(path) = &args.heatmap {
        write_heatmap(&ray.film, &raster.film, args.rel_tol, path)?;
    }
    if let Some(path) = &args.json {
        let report = CheckReport {
            comparison: &comparison,
            rel_tol: args.rel_tol,
            coverage_tol: args.coverage_tol,
            pass,
        };
        write_json(path, &report)?;
    }
    if pass {
        Ok(())
    } else {
        Err(Disagreement.into())
    }
}

/// `bench`: measure every requested scene and print the table (and the growth with N).
fn run_bench(args: &BenchArgs) -> Result<()> {
    let json = named_outputs([("--json", args.json.as_ref())]);
    check_output_locations(&json)?;
    crate::scene::check_image_size(args.width, args.height)
        .map_err(|(_, m)| usage(format!("--width/--height: {m}")))?;
    set_threads(args.threads)?;
    let names: Vec<String> = if args.scenes.is_empty() {
        crate::bench::SCENES.iter().map(|s| s.to_string()).collect()
    } else {
        args.scenes.clone()
    };
    let mut rows = Vec::new();
    for name in &names {
        let start = Instant::now();
        let scene = match crate::bench::scene(name, args.width, args.height) {
            Some(scene) => scene,
            None if Path::new(name).exists() => {
                let mut scene = Scene::load(Path::new(name))?;
                check_no_clash(&json, &scene)?;
                scene.set_resolution(args.width, args.height);
                scene
            }
            None => {
                return Err(usage(format!(
                    "--scene {name}: neither a built-in benchmark scene ({}) nor a file",
                    crate::bench::SCENES.join(", ")
                )));
            }
        };
        let load_ms = milliseconds(start);
        eprintln!("measuring {name} ...");
        rows.push(crate::bench::measure(
            name,
            &scene,
            load_ms,
            usize::from(args.repeat),
            args.bvh,
            args.channels.unwrap_or(ChannelSet::DEFAULT),
        ));
    }
    print!("{}", crate::bench::table(&rows));
    if let Some(growth) = crate::bench::growth(&rows) {
        print!("{growth}");
    }
    if let Some(path) = &args.json {
        write_json(path, &rows)?;
    }
    Ok(())
}
