//! `bench`: its flags and the timing table.

use super::args::set_threads;
use super::{
    check_no_clash, check_output_locations, milliseconds, named_outputs, usage, write_json,
};
use crate::accel::BvhQuality;
use crate::film::ChannelSet;
use crate::scene::{Scene, MAX_IMAGE_SIDE};
use anyhow::Result;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, clap::Args)]
pub(super) struct BenchArgs {
    /// A scene to measure: a built-in name or a scene file (repeatable) [default: every built-in].
    #[arg(long = "scene", value_name = "S")]
    pub(super) scenes: Vec<String>,

    /// Image width in pixels.
    #[arg(long, default_value_t = 1920, value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_IMAGE_SIDE)))]
    pub(super) width: u32,

    /// Image height in pixels.
    #[arg(long, default_value_t = 1080, value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_IMAGE_SIDE)))]
    pub(super) height: u32,

    /// Worker threads [default: one per core].
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=1024))]
    pub(super) threads: Option<u16>,

    /// Timed frames per measurement (after one warm-up frame); the median is reported.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u16).range(1..=1000))]
    pub(super) repeat: u16,

    /// BVH build quality to measure.
    #[arg(long, value_enum, default_value_t = BvhQuality::Fast)]
    pub(super) bvh: BvhQuality,

    /// The channels each measured frame computes (as `render --channels`) [default: all but
    /// distance]; `Z` measures the depth-map fast path.
    #[arg(long, value_name = "LIST", value_parser = ChannelSet::parse)]
    pub(super) channels: Option<ChannelSet>,

    /// Write the measurements as JSON.
    #[arg(long, value_name = "F.json")]
    pub(super) json: Option<PathBuf>,
}

/// `bench`: measure every requested scene and print the table (and the growth with N).
pub(super) fn run_bench(args: &BenchArgs) -> Result<()> {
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
