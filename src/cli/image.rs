//! `render` and `raster`: their flags and outputs, making the image and writing it.

use super::args::{bvh_quality, frame_range, load, miss_value, SceneArgs};
use super::{
    check_no_clash, check_output_locations, milliseconds, named_outputs, usage, write_json,
};
use crate::accel::{Accel, BvhQuality};
use crate::farm::ImageIdentity;
use crate::film::{Channel, ChannelSet, Compression, ExrOptions, Film, Layout, Tile};
use crate::memory;
use crate::outputs::OutputFile;
use crate::raster::{rasterize, rasterize_window};
use crate::render::{render, render_window};
use crate::scene::{Lighting, Scene};
use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, clap::Args)]
pub(super) struct OutputArgs {
    #[command(flatten)]
    pub(super) input: SceneArgs,

    /// Output OpenEXR file [default: out/render.exr (raster: out/raster.exr), which also writes
    /// the matching .png when colour is among the --channels].
    #[arg(short, long, value_name = "OUT.exr")]
    pub(super) output: Option<PathBuf>,

    /// Render the key-frame animation's frames A to B (inclusive, integers) into OUT_AAAA.exr …
    /// OUT_BBBB.exr (and likewise every other output), instead of one image into OUT.exr.
    #[arg(long, value_name = "A..B", value_parser = frame_range, conflicts_with = "frame", allow_hyphen_values = true)]
    pub(super) frames: Option<(i64, i64)>,

    /// Render only the pixels [X0, X1) × [Y0, Y1) (from the top-left corner, inside the image):
    /// an EXR whose data window is the crop and whose display window the whole image, each pixel
    /// the same as in the whole render. `quatrace merge` assembles such parts.
    #[arg(long, value_name = "X0,Y0,X1,Y1", value_parser = crate::farm::parse_crop)]
    pub(super) crop: Option<Tile>,

    /// Render only the K-th (from 0, top first) of N near-equal horizontal bands (as --crop).
    #[arg(long, value_name = "K/N", value_parser = crate::farm::Band::parse, conflicts_with = "crop")]
    pub(super) tile: Option<crate::farm::Band>,

    /// Skip a frame whose EXR already exists and is this very image: its header's image_hash
    /// (scene, files, options) and window match this run's, and it reads back whole with the
    /// pixels whose checksum its header records; --png, --depth-png and --stats files must be
    /// there too. A farm's retried or requeued task so never redoes finished work; a damaged file
    /// is rendered again.
    #[arg(long)]
    pub(super) skip_existing: bool,

    /// The EXR channels to compute and write, comma-separated: R G B A Z N.X N.Y N.Z
    /// id.instance id.primitive distance, with N and id for their groups [default: all but
    /// distance]. What is not asked for is not computed: `--channels Z` is the depth-map fast path
    /// (no shading, no lights, no extra samples). Every channel written is the same, bit for bit,
    /// as in a render of all of them.
    #[arg(long, value_name = "LIST", value_parser = ChannelSet::parse)]
    pub(super) channels: Option<ChannelSet>,

    /// Extra EXR channels beside --channels (or the default ones): `distance` (Euclidean distance
    /// from the eye, +inf where missed).
    #[arg(long = "aov", value_enum, value_name = "NAME")]
    pub(super) aovs: Vec<Aov>,

    /// Channel names for a compositor. Names only: every value and type is the same in each
    /// layout. The header records the layout.
    #[arg(long, value_enum, default_value_t = Layout::Plain, value_name = "LAYOUT")]
    pub(super) layout: Layout,

    /// What Z and distance hold where the ray missed: inf, or any number (Cycles' depth pass uses
    /// 1e10, Mitsuba and pbrt 0). A still tells hits (1) from misses (0). The header records it.
    #[arg(long, value_name = "inf|X", default_value = "inf", value_parser = miss_value, allow_hyphen_values = true)]
    pub(super) miss_value: f32,

    /// Lossless EXR compression; every value is the same in each.
    #[arg(long, value_enum, default_value_t = Compression::Rle, value_name = "C")]
    pub(super) compression: Compression,

    /// Store colour (R G B A) and normals as 16-bit floats, as Blender and Nuke do for beauty
    /// passes; depth, distance and ids stay 32-bit (a half is ~5 cm coarse at 100 m).
    #[arg(long)]
    pub(super) half: bool,

    /// Also write a tone-mapped sRGB preview PNG.
    #[arg(long, value_name = "FILE.png")]
    pub(super) png: Option<PathBuf>,

    /// Also write a depth visualisation PNG (near bright, far dark, misses black).
    #[arg(long, value_name = "FILE.png")]
    pub(super) depth_png: Option<PathBuf>,

    /// Write statistics as JSON: triangles, instances, width, height, build_ms, trace_ms,
    /// mrays_per_s (and load_ms, write_ms, mesh_triangles, covered_pixels, bvh_bytes,
    /// memory_estimate_mib, peak_rss_mib, kernel: the instruction set the kernels ran with,
    /// x86-64-v3 or baseline, see QUATRACE_KERNEL in docs/performance.md; bvh, the quality built,
    /// for render; raster_ms for raster).
    #[arg(long, value_name = "FILE.json")]
    pub(super) stats: Option<PathBuf>,
}

/// An EXR channel written only on request.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum Aov {
    /// `distance`: ‖P − E‖, the Euclidean distance from the eye to the pixel-centre hit.
    Distance,
}

/// Which path makes the image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Method {
    /// The inverse sandwich: primary rays through the BVH.
    RayTrace,
    /// The forward sandwich: projected, clipped, scanned triangles.
    Rasterize,
}

/// The files an image command writes, with defaults resolved.
pub(super) struct Outputs {
    pub(super) exr: PathBuf,
    pub(super) png: Option<PathBuf>,
    pub(super) depth_png: Option<PathBuf>,
    pub(super) stats: Option<PathBuf>,
}

impl Outputs {
    /// Every file written, labelled by its flag: for `--frames A..B`, those of each frame.
    pub(super) fn files(&self, frames: Option<(i64, i64)>) -> Vec<OutputFile> {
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
    pub(super) fn for_frame(&self, frame: i64) -> Self {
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
    pub(super) fn exr_options(&self) -> Result<ExrOptions> {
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
pub(super) fn computed_channels(written: ChannelSet, outputs: &Outputs) -> ChannelSet {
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
pub(super) fn resolve_outputs(
    args: &OutputArgs,
    default_name: &str,
    written: ChannelSet,
) -> Result<Outputs> {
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

/// An image made by one method, with its timings.
pub(super) struct Image {
    pub(super) film: Film,
    /// The BVH quality built (ray tracer only).
    pub(super) bvh: Option<BvhQuality>,
    pub(super) build_ms: f64,
    pub(super) trace_ms: f64,
    pub(super) bvh_bytes: usize,
    /// The ray tracer's structure, for the next frame to rebuild ([`make_image`]).
    pub(super) accel: Option<Accel>,
}

pub(super) fn progress_bar(quiet: bool, what: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let template = format!("{what} {{bar:40}} {{percent:>3}}% {{elapsed_precise}} (eta {{eta}})");
    ProgressBar::new(0).with_style(
        ProgressStyle::with_template(&template).unwrap_or_else(|_| ProgressStyle::default_bar()),
    )
}

/// Makes the image of `channels` by `method`, of the pixels of `window` only if given; the ray
/// tracer rebuilds `previous` (the structure of an earlier frame of the same scene) when given,
/// building again only the BLASes of the meshes that the animation poses.
pub(super) fn make_image(
    scene: &Scene,
    method: Method,
    input: &SceneArgs,
    channels: ChannelSet,
    window: Option<Tile>,
    previous: Option<Accel>,
) -> Image {
    let quiet = input.quiet;
    match method {
        Method::RayTrace => {
            let start = Instant::now();
            let bvh = bvh_quality(input, scene);
            let accel = match previous {
                Some(previous) => {
                    let posed = scene.animation.posed_meshes();
                    previous.rebuild(scene, bvh.settings(), &posed)
                }
                None => Accel::build(scene, bvh.settings()),
            };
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
                accel: Some(accel),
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
                accel: None,
            }
        }
    }
}

/// Statistics of one image, written by `--stats`.
#[derive(Debug, serde::Serialize)]
pub(super) struct Stats {
    pub(super) triangles: usize,
    pub(super) mesh_triangles: usize,
    pub(super) instances: usize,
    pub(super) width: u32,
    pub(super) height: u32,
    pub(super) load_ms: f64,
    pub(super) build_ms: f64,
    pub(super) trace_ms: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) raster_ms: Option<f64>,
    pub(super) write_ms: f64,
    pub(super) mrays_per_s: f64,
    pub(super) covered_pixels: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) bvh: Option<BvhQuality>,
    pub(super) bvh_bytes: usize,
    /// The memory estimate checked against `--memory-limit`, and the peak resident memory of the
    /// process so far (VmHWM), in MiB.
    pub(super) memory_estimate_mib: f64,
    pub(super) peak_rss_mib: f64,
    /// The instruction set the trace and raster kernels ran with ([`crate::cpu::Kernel`]).
    pub(super) kernel: &'static str,
}

/// `render` and `raster`: load, make the image, write it, report.
pub(super) fn run_image(args: &OutputArgs, method: Method) -> Result<()> {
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
    let window = |width, height| image_window(args, width, height);
    let (mut scene, load_ms, memory_estimate, window) = load(&args.input, paths, window)?;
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
        accel: Default::default(),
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
pub(super) fn image_window(args: &OutputArgs, width: u32, height: u32) -> Result<Option<Tile>> {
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
pub(super) struct ImageJob<'a> {
    pub(super) args: &'a OutputArgs,
    pub(super) method: Method,
    pub(super) exr: ExrOptions,
    pub(super) computed: ChannelSet,
    pub(super) load_ms: f64,
    /// What [`memory::estimate`] expected the run to need, in MiB.
    pub(super) memory_estimate_mib: f64,
    /// The scene's files, hashed for each frame's image hash.
    pub(super) identity: ImageIdentity,
    /// The pixels rendered: the whole image unless `cropped` (`--crop`, `--tile`).
    pub(super) window: Tile,
    pub(super) cropped: bool,
    /// The last frame's ray-tracing structure, which the next frame rebuilds.
    pub(super) accel: std::cell::RefCell<Option<Accel>>,
}

impl ImageJob<'_> {
    /// The hash of the image of the scene as posed ([`ImageIdentity`]): of everything that
    /// changes its pixels.
    pub(super) fn image_hash(&self, scene: &Scene) -> String {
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

    /// Whether `--skip-existing` finds this frame's outputs already in place: its EXR a regular
    /// file holding this image's window (`hash`) with its pixels verified against the header's
    /// checksum, and every other output asked for (`--png`, `--depth-png`, `--stats`) a regular
    /// file. A FIFO or device is never opened to look; anything else is rendered again, saying why.
    pub(super) fn already_done(&self, outputs: &Outputs, hash: &str) -> bool {
        let exr = &outputs.exr;
        if !self.args.skip_existing || !std::fs::metadata(exr).is_ok_and(|m| m.is_file()) {
            return false;
        }
        let sidecars = [&outputs.png, &outputs.depth_png, &outputs.stats];
        if let Some(missing) = (sidecars.into_iter().flatten()).find(|p| !p.is_file()) {
            eprintln!(
                "note: {} is not there (as a regular file); rendering {} again",
                missing.display(),
                exr.display()
            );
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
    pub(super) fn render_frame(&self, scene: &Scene, outputs: &Outputs) -> Result<()> {
        let (args, method, load_ms) = (self.args, self.method, self.load_ms);
        let image_hash = self.image_hash(scene);
        if self.already_done(outputs, &image_hash) {
            if !args.input.quiet {
                eprintln!("skipped {}: already this image", outputs.exr.display());
            }
            return Ok(());
        }
        let window = self.cropped.then_some(self.window);
        let previous = self.accel.take();
        let image = make_image(scene, method, &args.input, self.computed, window, previous);
        self.accel.replace(image.accel);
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
