//! The farm commands: `merge` and `farm slurm`.

use super::args::frame_range;
use super::image::OutputArgs;
use super::{usage, Cli, Command};
use crate::farm::merge::{check_parts, write_merged, MergeError, Part};
use crate::farm::slurm::{check_sbatch, submit, FarmJob};
use crate::outputs::{check_output_location, check_outputs, OutputFile};
use crate::scene::InputFile;
use anyhow::{Context, Result};
use clap::Parser;
use std::path::PathBuf;

#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// The parts: EXRs written by `render` or `raster` with --crop or --tile.
    #[arg(required = true, value_name = "PARTS")]
    parts: Vec<PathBuf>,

    /// The whole image's EXR (it may not be one of the parts).
    #[arg(short, long, value_name = "FULL.exr")]
    output: PathBuf,

    /// Do nothing when FULL.exr already is the whole of the parts' image (same image_hash,
    /// whole window, reads back complete with the pixels its header's checksum records).
    #[arg(long)]
    skip_existing: bool,
}

#[derive(Debug, clap::Subcommand)]
pub enum FarmCommand {
    /// Write (and with --submit, submit) a Slurm job array rendering frames A..B in N bands,
    /// and a merge job that runs when all its tasks succeeded.
    ///
    /// Writes DIR/NAME.render.sbatch (one task per frame × band, each an independent `quatrace
    /// render --frames F..F --tile K/N --skip-existing` into DIR/parts/, its log in DIR/logs/) and
    /// DIR/NAME.merge.sbatch (`quatrace merge` of each frame into DIR/NAME_FFFF.exr, the file
    /// `render --frames A..B -o DIR/NAME.exr` writes, byte for byte). A retried or requeued task
    /// whose part is complete skips it; the merge job likewise.
    Slurm(SlurmArgs),
}

#[derive(Debug, clap::Args)]
pub struct SlurmArgs {
    /// The scene file (every task reads it: it must be on a file system the nodes share).
    scene: PathBuf,

    /// The frames to render, A to B inclusive.
    #[arg(long, value_name = "A..B", value_parser = frame_range, allow_hyphen_values = true)]
    frames: (i64, i64),

    /// Horizontal bands per frame, each one task.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    tiles: u32,

    /// DIR/NAME.exr: frame F is written to DIR/NAME_FFFF.exr; the scripts, logs/ and parts/ go
    /// into DIR.
    #[arg(short, long, value_name = "DIR/NAME.exr")]
    output: PathBuf,

    /// Submit both jobs with sbatch and print their ids (else only write the scripts).
    #[arg(long)]
    submit: bool,

    /// Run at most M tasks at once (the array's %M).
    #[arg(long, value_name = "M", value_parser = clap::value_parser!(u32).range(1..))]
    max_running: Option<u32>,

    /// Slurm partition.
    #[arg(long, value_name = "P")]
    partition: Option<String>,

    /// Time limit of each task and of the merge job.
    #[arg(long, value_name = "HH:MM:SS")]
    time: Option<String>,

    /// CPUs of each task (its render's --threads).
    #[arg(long, value_name = "C", value_parser = clap::value_parser!(u32).range(1..=1024))]
    cpus_per_task: Option<u32>,

    /// Memory per CPU, in MB.
    #[arg(long, value_name = "MB", value_parser = clap::value_parser!(u32).range(1..))]
    mem_per_cpu: Option<u32>,

    /// Further `render` options for every task (after --), such as --channels Z or --spp 16;
    /// not -o, --frames, --frame, --crop, --tile or the extra outputs.
    #[arg(last = true, value_name = "RENDER OPTIONS")]
    render_options: Vec<String>,
}

/// `merge`: reads and checks the parts, then writes the whole image.
pub fn run_merge(args: &MergeArgs) -> Result<()> {
    let inputs: Vec<InputFile> = (args.parts.iter())
        .map(|path| InputFile {
            path: path.clone(),
            role: "a part".into(),
        })
        .collect();
    check_output_location(&args.output).map_err(usage)?;
    check_outputs(&[OutputFile::new(&args.output, "-o")], &inputs).map_err(usage)?;
    if let Some((path, why)) = (args.parts.iter())
        .find_map(|path| crate::scene::unreadable_input(path).map(|why| (path, why)))
    {
        return Err(MergeError(format!("{}: the part {why}", path.display())).into());
    }
    let parts = args
        .parts
        .iter()
        .map(|path| Part::read(path))
        .collect::<Result<Vec<_>>>()?;
    check_parts(&parts)?;
    if args.skip_existing && already_merged(&args.output, &parts[0]) {
        eprintln!("skipped {}: already this image", args.output.display());
        return Ok(());
    }
    let count = parts.len();
    write_merged(parts, &args.output)?;
    eprintln!("merged {count} parts -> {}", args.output.display());
    Ok(())
}

/// Whether `out` is a regular file holding the whole image that `part` is a window of, its pixels
/// verified against its checksum (a FIFO or device is never opened to look; a damaged file is
/// merged again, saying so).
fn already_merged(out: &std::path::Path, part: &Part) -> bool {
    if !std::fs::metadata(out).is_ok_and(|m| m.is_file()) {
        return false;
    }
    match Part::read(out) {
        Ok(existing) => {
            let (width, height) = part.display;
            let whole = crate::film::Tile::full(width, height);
            existing.image_hash == part.image_hash && existing.window == whole
        }
        Err(e) => {
            eprintln!("note: {e}; merging it again");
            false
        }
    }
}

/// `farm …`.
pub fn run_farm(command: &FarmCommand) -> Result<()> {
    let FarmCommand::Slurm(args) = command;
    check_render_options(args)?;
    if args.submit {
        check_sbatch()?;
    }
    let absolute = |path: &PathBuf, what: &str| {
        std::path::absolute(path).with_context(|| format!("{}: {what}", path.display()))
    };
    let scene = std::fs::canonicalize(&args.scene)
        .with_context(|| format!("{}: cannot read the scene", args.scene.display()))?;
    let output = absolute(&args.output, "not a usable output path")?;
    if output.extension().is_none_or(|e| e != "exr") {
        return Err(usage(format!(
            "-o {}: name the frames' EXR as DIR/NAME.exr",
            args.output.display()
        )));
    }
    let job = FarmJob {
        binary: std::env::current_exe().context("cannot tell where this quatrace binary is")?,
        scene,
        frames: args.frames,
        tiles: args.tiles,
        output,
        render_options: args.render_options.clone(),
        max_running: args.max_running,
        partition: args.partition.clone(),
        time: args.time.clone(),
        cpus_per_task: args.cpus_per_task,
        mem_per_cpu: args.mem_per_cpu,
    };
    let scripts = job.write_scripts()?;
    println!(
        "job array ({} tasks): {}",
        job.task_count(),
        scripts.render.display()
    );
    println!("merge job:            {}", scripts.merge.display());
    if args.submit {
        let (array, merge) = submit(&scripts)?;
        println!("submitted: array job {array}, merge job {merge} (after the array succeeds)");
    } else {
        println!(
            "submit with: jid=$(sbatch --parsable {}) && sbatch --dependency=afterok:$jid \
             --kill-on-invalid-dep=yes {}",
            scripts.render.display(),
            scripts.merge.display()
        );
    }
    Ok(())
}

/// Checks the tasks' `render` options by parsing them as `render` does, refusing those that the
/// farm sets itself (or that would make every task write the same extra file).
fn check_render_options(args: &SlurmArgs) -> Result<()> {
    let command = ["quatrace", "render", "scene.toml"]
        .into_iter()
        .map(String::from)
        .chain(args.render_options.iter().cloned());
    let cli = Cli::try_parse_from(command).map_err(|e| {
        let message = e.to_string();
        let first = message.lines().next().unwrap_or_default();
        usage(format!(
            "the render options after --: {}",
            first.trim_start_matches("error: ")
        ))
    })?;
    let Command::Render(render) = cli.command else {
        unreachable!("parsed as render");
    };
    let OutputArgs {
        output,
        frames,
        crop,
        tile,
        png,
        depth_png,
        stats,
        ..
    } = &render;
    let taken = [
        ("-o", output.is_some()),
        ("--frames", frames.is_some()),
        ("--frame", render.input.frame.is_some()),
        ("--crop", crop.is_some()),
        ("--tile", tile.is_some()),
        ("--png", png.is_some()),
        ("--depth-png", depth_png.is_some()),
        ("--stats", stats.is_some()),
    ];
    if let Some((flag, _)) = taken.iter().find(|(_, set)| *set) {
        return Err(usage(format!(
            "the render options after -- may not include {flag}: farm slurm sets the frames, \
             bands and outputs of every task itself"
        )));
    }
    Ok(())
}
