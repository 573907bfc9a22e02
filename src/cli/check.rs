//! `depth-check`: its flags, both paths on one scene, and the comparison.

use super::args::{load, non_negative, SceneArgs};
use super::image::{make_image, Method};
use super::{check_no_clash, check_output_locations, named_outputs, write_json, Disagreement};
use crate::depth_check::{
    compare, write_diff_exr, write_heatmap, CheckReport, DEFAULT_COVERAGE_TOL, DEFAULT_REL_TOL,
};
use crate::film::{Channel, ChannelSet};
use crate::memory;
use crate::scene::Lighting;
use anyhow::Result;
use std::path::PathBuf;

#[derive(Debug, clap::Args)]
pub(super) struct CheckArgs {
    #[command(flatten)]
    pub(super) input: SceneArgs,

    /// Largest relative depth error |Z_ray − Z_raster| / max(Z_ray, Z_raster) accepted.
    #[arg(long, default_value_t = DEFAULT_REL_TOL, value_name = "X", value_parser = non_negative)]
    pub(super) rel_tol: f64,

    /// Largest fraction of the image that may be covered by only one of the paths.
    #[arg(long, default_value_t = DEFAULT_COVERAGE_TOL, value_name = "X", value_parser = non_negative)]
    pub(super) coverage_tol: f64,

    /// Write both depths and their difference as EXR (ray.Z, raster.Z, ray.A, raster.A, diff.Z,
    /// rel).
    #[arg(long, value_name = "DIFF.exr")]
    pub(super) diff: Option<PathBuf>,

    /// Write a PNG showing where the paths differ (grey: agree; yellow→red: error growing to the
    /// tolerance; magenta: beyond it; cyan: ray only; green: raster only).
    #[arg(long, value_name = "P.png")]
    pub(super) heatmap: Option<PathBuf>,

    /// Write the report as JSON.
    #[arg(long, value_name = "F.json")]
    pub(super) json: Option<PathBuf>,
}

/// `depth-check`: both paths on the same scene, compared pixel by pixel.
pub(super) fn run_check(args: &CheckArgs) -> Result<()> {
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
    let (mut scene, ..) = load(&args.input, both, |_, _| Ok(None))?;
    check_no_clash(&outputs, &scene)?;
    // Only depths are compared: the lights and samples of colour would be wasted work.
    scene.lighting = Lighting::default();
    let depths = ChannelSet::of(&[Channel::A, Channel::Z]);
    let ray = make_image(&scene, Method::RayTrace, &args.input, depths, None, None);
    let raster = make_image(&scene, Method::Rasterize, &args.input, depths, None, None);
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
