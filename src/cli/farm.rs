//! The farm commands: `merge` and `farm slurm`.

use super::args::{frame_range, load};
use super::image::{image_window, resolve_outputs, OutputArgs};
use super::{check_no_clash, usage, Cli, Command};
use crate::farm::merge::{check_parts, write_merged, MergeError, Part};
use crate::farm::slurm::{check_sbatch, shell_line, submit, FarmJob};
use crate::farm::Band;
use crate::memory;
use crate::outputs::{check_output_location, check_outputs, normalise, OutputFile};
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

    /// Slurm partition (letters, digits and - _ . , : only: it is written on a #SBATCH line).
    #[arg(long, value_name = "P")]
    partition: Option<String>,

    /// Time limit of each task and of the merge job (letters, digits and - _ . , : only).
    #[arg(long, value_name = "HH:MM:SS")]
    time: Option<String>,

    /// CPUs of each task (its render's --threads, so not among the render options then).
    #[arg(long, value_name = "C", value_parser = clap::value_parser!(u32).range(1..=1024))]
    cpus_per_task: Option<u32>,

    /// Memory per CPU, in MB.
    #[arg(long, value_name = "MB", value_parser = clap::value_parser!(u32).range(1..))]
    mem_per_cpu: Option<u32>,

    /// Further `render` options for every task (after --), such as --channels Z or --spp 16;
    /// not those farm slurm gives every task itself (-o, --frames, --tile, --skip-existing,
    /// --quiet, --threads with --cpus-per-task), --frame, --crop or the extra outputs. Task 0's
    /// whole command line is parsed, and its scene loaded, before anything is written.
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

/// `farm …`: checks everything a task needs (its command line, the scene, the bands, every file
/// the job writes) before writing anything, then writes the scripts and prints them with the line
/// that submits them (or, with --submit, submits them).
pub fn run_farm(command: &FarmCommand) -> Result<()> {
    let FarmCommand::Slurm(args) = command;
    if args.submit {
        check_sbatch()?;
    }
    let job = farm_job(args)?;
    check_job(&job)?;
    let scripts = job.write_scripts()?;
    println!(
        "job array ({} tasks): {}",
        job.task_count(),
        scripts.render.display()
    );
    println!("merge job:            {}", scripts.merge.display());
    if args.submit {
        let (array, merge) = submit(&job)?;
        println!("submitted: array job {array}, merge job {merge} (after the array succeeds)");
    } else {
        println!("submit with: {}", job.submit_line());
    }
    Ok(())
}

/// The job `args` ask for: the scene by its canonical path, `-o` absolute with its `.` and `..`
/// applied by name (so that the folders checked are those the tasks write, even below a folder
/// still to be made), and named `DIR/NAME.exr`.
fn farm_job(args: &SlurmArgs) -> Result<FarmJob> {
    let scene = std::fs::canonicalize(&args.scene).map_err(|e| {
        usage(format!(
            "{}: cannot read the scene: {e}",
            args.scene.display()
        ))
    })?;
    let output = std::path::absolute(&args.output)
        .map(|path| normalise(&path))
        .map_err(|e| usage(format!("-o {}: {e}", args.output.display())))?;
    if output.extension().is_none_or(|e| e != "exr") {
        return Err(usage(format!(
            "-o {}: name the frames' EXR as DIR/NAME.exr",
            args.output.display()
        )));
    }
    Ok(FarmJob {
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
    })
}

/// Checks everything the job needs before anything is written, each problem a usage error naming
/// it: the values that reach the scripts; task 0 as the task itself would check its run, short of
/// rendering (its command line, its EXR options, the scene loaded with its options, its output);
/// every file the job writes against the files the scene reads, by identity; where the scripts and
/// folders go; and a row of the image for each band.
fn check_job(job: &FarmJob) -> Result<()> {
    job.check_script_values().map_err(usage)?;
    let task = parse_task(job)?;
    refuse_shared_outputs(&task)?;
    let exr = task.exr_options()?;
    let paths = memory::Paths {
        ray_trace: true,
        rasterize: false,
    };
    let window = |width, height| {
        check_tiles(job.tiles, width, height)?;
        image_window(&task, width, height)
    };
    let (scene, ..) = load(&task.input, paths, window).map_err(|e| usage(format!("{e:#}")))?;
    let files = job.files_written().map_err(usage)?;
    check_outputs(&files, &scene.inputs).map_err(usage)?;
    job.check_locations().map_err(usage)?;
    let outputs = resolve_outputs(&task, "render", exr.channels)?;
    check_no_clash(&outputs.files(task.frames), &scene)
}

/// Task 0's exact command line ([`FarmJob::task_command`]) parsed as `render` parses it; a
/// failure names the problem and shows the command.
fn parse_task(job: &FarmJob) -> Result<OutputArgs> {
    let command = job.task_command(0);
    let cli = Cli::try_parse_from(&command).map_err(|e| {
        let message = e.to_string();
        let first = message.lines().next().unwrap_or_default();
        usage(format!(
            "the render options after --: {}; task 0 would run: {}",
            first.trim_start_matches("error: "),
            shell_line(&command)
        ))
    })?;
    match cli.command {
        Command::Render(task) => Ok(task),
        _ => unreachable!("a task's command is render"),
    }
}

/// Refuses more bands than a `width × height` image has rows (a band would be empty).
fn check_tiles(tiles: u32, width: u32, height: u32) -> Result<()> {
    let band = Band {
        index: 0,
        count: tiles,
    };
    if band.window(width, height).is_none() {
        return Err(usage(format!(
            "--tiles {tiles}: the {width}×{height} image has only {height} rows, fewer than the \
             bands asked for"
        )));
    }
    Ok(())
}

/// Refuses the extra outputs among a task's render options: every task would write that one file.
fn refuse_shared_outputs(render: &OutputArgs) -> Result<()> {
    let shared = [
        ("--png", render.png.is_some()),
        ("--depth-png", render.depth_png.is_some()),
        ("--stats", render.stats.is_some()),
    ];
    match shared.iter().find(|(_, set)| *set) {
        Some((flag, _)) => Err(usage(format!(
            "the render options after -- may not include {flag}: every task would write that \
             one file"
        ))),
        None => Ok(()),
    }
}
