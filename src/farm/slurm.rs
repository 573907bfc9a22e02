//! `quatrace farm slurm`: a frame range and its bands as one Slurm job array (one task per frame ×
//! band, each an independent `quatrace render`), and the merge job that waits for it (`afterok`).
//!
//! What reaches a script is checked first ([`FarmJob::check_script_values`]): no control character
//! anywhere, so that no value can end a line; every shell word written by one POSIX quoting
//! function ([`shell_word`]); and `#SBATCH` lines holding only plain characters, since sbatch reads
//! them with its own rules, not the shell's. The log paths, which hold the output's folder and name,
//! go on sbatch's command line instead ([`FarmJob::array_submission`]).

use crate::outputs::{check_output_location, OutputFile};
use anyhow::{bail, Context, Result};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

/// What the job array renders and how Slurm should run it.
#[derive(Debug)]
pub struct FarmJob {
    /// The quatrace binary the tasks run (this one), as an absolute path.
    pub binary: PathBuf,
    /// The scene, as an absolute path.
    pub scene: PathBuf,
    /// The first and last frame, inclusive (`--frames A..B`).
    pub frames: (i64, i64),
    /// Bands per frame (`render --tile K/N`).
    pub tiles: u32,
    /// `DIR/NAME.exr`, an absolute path: frame `F` ends as `DIR/NAME_FFFF.exr`.
    pub output: PathBuf,
    /// Further `render` options, passed to every task.
    pub render_options: Vec<String>,
    /// `--max-running`: at most this many array tasks at once.
    pub max_running: Option<u32>,
    /// `--partition`.
    pub partition: Option<String>,
    /// `--time`, a task's time limit.
    pub time: Option<String>,
    /// `--cpus-per-task`, also each task's `--threads`.
    pub cpus_per_task: Option<u32>,
    /// `--mem-per-cpu`, in MB.
    pub mem_per_cpu: Option<u32>,
}

/// The two scripts written.
pub struct Scripts {
    /// The array job that renders the parts.
    pub render: PathBuf,
    /// The job that merges each frame's parts once they are done.
    pub merge: PathBuf,
}

/// One part of the job: a band of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Slot {
    frame: i64,
    /// The band, from 0 at the top.
    tile: u32,
}

/// A number that differs between the tasks (or between the merge job's rounds), held by a shell
/// variable of the scripts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Number {
    Frame,
    Tile,
    /// The frame as `%04d`: a part's or a merged frame's number.
    PaddedFrame,
    /// The band as `%0Dd`, `D` the parts' band digits.
    PaddedTile,
}

impl Number {
    /// The shell variable that holds it.
    fn variable(self) -> &'static str {
        match self {
            Number::Frame => "frame",
            Number::Tile => "tile",
            Number::PaddedFrame => "padded_frame",
            Number::PaddedTile => "padded_tile",
        }
    }

    /// Its value at `slot`, as the scripts' shell computes it (`printf %04d`, `%0Dd`).
    fn at(self, slot: Slot, tile_digits: usize) -> String {
        match self {
            Number::Frame => slot.frame.to_string(),
            Number::Tile => slot.tile.to_string(),
            Number::PaddedFrame => format!("{:04}", slot.frame),
            Number::PaddedTile => format!("{:0tile_digits$}", slot.tile),
        }
    }
}

/// A piece of a word of the scripts' commands: fixed text, or a number the shell fills in.
#[derive(Clone, Debug)]
enum Piece {
    Text(String),
    Number(Number),
}

/// A word of a command, as its pieces: so that the script's text and the check of what a task runs
/// come from the same words.
#[derive(Clone, Debug)]
struct Word(Vec<Piece>);

impl Word {
    /// A word of fixed text.
    fn text(text: impl Into<String>) -> Self {
        Word(vec![Piece::Text(text.into())])
    }

    /// The word as a script writes it: text by [`shell_word`], numbers as `"$variable"`.
    fn shell(&self) -> String {
        (self.0.iter())
            .map(|piece| match piece {
                Piece::Text(text) => shell_word(text),
                Piece::Number(number) => format!("\"${}\"", number.variable()),
            })
            .collect()
    }

    /// The word as the shell expands it at `slot`.
    fn at(&self, slot: Slot, tile_digits: usize) -> String {
        (self.0.iter())
            .map(|piece| match piece {
                Piece::Text(text) => text.clone(),
                Piece::Number(number) => number.at(slot, tile_digits),
            })
            .collect()
    }
}

/// `text` as one POSIX shell word: as it is when it is not empty and holds only ASCII letters,
/// digits and `_ @ % + = : , . / -` (which no shell treats specially within a word), else
/// single-quoted with each `'` written as `'\''`. (`a=b` as a command's first word would be an
/// assignment: the scripts' commands start with an absolute path or a fixed name.)
pub fn shell_word(text: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "_@%+=:,./-".contains(c);
    if !text.is_empty() && text.chars().all(plain) {
        text.to_string()
    } else {
        format!("'{}'", text.replace('\'', r"'\''"))
    }
}

/// The words joined into a command line of [`shell_word`]s.
pub fn shell_line(words: &[String]) -> String {
    let quoted: Vec<String> = words.iter().map(|w| shell_word(w)).collect();
    quoted.join(" ")
}

/// Refuses `value` (named `what`) if it holds a C0 control character or DEL: a newline or a
/// carriage return would end a script's line, and the others have no place in one.
fn check_no_control(what: &str, value: &str) -> Result<(), String> {
    match value.chars().find(|&c| c < ' ' || c == '\u{7f}') {
        Some(c) => Err(format!(
            "{what} {value:?} holds the control character {c:?}, which would break the job \
             scripts' lines"
        )),
        None => Ok(()),
    }
}

/// Refuses a `#SBATCH` value (of `flag`) that is empty or holds anything but ASCII letters, digits
/// and `- _ . , :`: sbatch reads those lines itself, with its own rules for quotes, backslashes and
/// `#`, so no quoting makes other characters safe there.
fn check_sbatch_value(flag: &str, value: &str) -> Result<(), String> {
    let plain = |c: char| c.is_ascii_alphanumeric() || "-_.,:".contains(c);
    if value.is_empty() || !value.chars().all(plain) {
        return Err(format!(
            "{flag} {value:?}: sbatch reads it from a #SBATCH line, so it may hold only letters, \
             digits and - _ . , : (at least one)"
        ));
    }
    Ok(())
}

/// `path` as text for a script, refused (naming `what`) unless it is UTF-8 with no control
/// character.
fn script_text<'a>(what: &str, path: &'a Path) -> Result<&'a str, String> {
    let text = path.to_str().ok_or_else(|| {
        format!(
            "{what} {}: not UTF-8, and the job scripts are UTF-8 text",
            path.display()
        )
    })?;
    check_no_control(what, text)?;
    Ok(text)
}

/// The text of `path` in one of Slurm's file name patterns, followed by `pattern` (such as
/// `_%A_%a.log`): each `%` of the path written `%%`, so that Slurm fills in only the pattern's.
fn slurm_file_name(path: &Path, pattern: &str) -> String {
    path.to_string_lossy().replace('%', "%%") + pattern
}

/// The files in `folder` that `label` recognises (by name) as the job's, each with its label; none
/// when `folder` is not there or not a folder.
fn existing_files(
    folder: &Path,
    label: impl Fn(&str) -> Option<String>,
) -> Result<Vec<OutputFile>, String> {
    use std::io::ErrorKind::{NotADirectory, NotFound};
    let cannot_list = |e: std::io::Error| {
        format!(
            "cannot list {} to check the job's files: {e}",
            folder.display()
        )
    };
    let entries = match fs::read_dir(folder) {
        Ok(entries) => entries,
        Err(e) if matches!(e.kind(), NotFound | NotADirectory) => return Ok(Vec::new()),
        Err(e) => return Err(cannot_list(e)),
    };
    let mut files = Vec::new();
    for entry in entries {
        let entry = entry.map_err(cannot_list)?;
        let name = entry.file_name();
        if let Some(label) = name.to_str().and_then(&label) {
            files.push(OutputFile::new(&entry.path(), label));
        }
    }
    Ok(files)
}

impl FarmJob {
    /// `DIR` of `DIR/NAME.exr`.
    fn dir(&self) -> &Path {
        self.output.parent().unwrap_or(Path::new("/"))
    }

    /// `NAME` of `DIR/NAME.exr`.
    fn name(&self) -> String {
        let stem = self.output.file_stem().unwrap_or_default();
        stem.to_string_lossy().into_owned()
    }

    /// `DIR/logs`: the tasks' and the merge job's logs.
    fn logs_dir(&self) -> PathBuf {
        self.dir().join("logs")
    }

    /// `DIR/parts`: the bands of every frame.
    fn parts_dir(&self) -> PathBuf {
        self.dir().join("parts")
    }

    /// Tasks in the array: frames × bands.
    pub fn task_count(&self) -> u64 {
        (self.frames.1 - self.frames.0 + 1) as u64 * u64::from(self.tiles)
    }

    /// Digits of the band number in the parts' names.
    fn tile_digits(&self) -> usize {
        (self.tiles - 1).to_string().len().max(3)
    }

    /// What task `task` renders: band `task mod N` of frame `A + task div N` (the render script's
    /// arithmetic).
    fn slot_of_task(&self, task: u64) -> Slot {
        let tiles = u64::from(self.tiles);
        Slot {
            frame: self.frames.0 + (task / tiles) as i64,
            tile: (task % tiles) as u32,
        }
    }

    /// `DIR/parts/NAME_t`: how every part's name starts.
    fn part_stem(&self) -> String {
        let stem = self.parts_dir().join(format!("{}_t", self.name()));
        stem.to_string_lossy().into_owned()
    }

    /// A task's `-o`: `DIR/parts/NAME_tKKK.exr`, which its `--frames F..F` makes
    /// `DIR/parts/NAME_tKKK_FFFF.exr` (the part of [`FarmJob::part_word`]).
    fn task_output_word(&self) -> Word {
        Word(vec![
            Piece::Text(self.part_stem()),
            Piece::Number(Number::PaddedTile),
            Piece::Text(".exr".into()),
        ])
    }

    /// A part as the merge job names it: `DIR/parts/NAME_tKKK_FFFF.exr`.
    fn part_word(&self) -> Word {
        Word(vec![
            Piece::Text(self.part_stem()),
            Piece::Number(Number::PaddedTile),
            Piece::Text("_".into()),
            Piece::Number(Number::PaddedFrame),
            Piece::Text(".exr".into()),
        ])
    }

    /// A merged frame: `DIR/NAME_FFFF.exr`.
    fn frame_word(&self) -> Word {
        let stem = self.dir().join(format!("{}_", self.name()));
        Word(vec![
            Piece::Text(stem.to_string_lossy().into_owned()),
            Piece::Number(Number::PaddedFrame),
            Piece::Text(".exr".into()),
        ])
    }

    /// Every task's command, word by word: `BINARY render SCENE --frames F..F --tile K/N
    /// -o DIR/parts/NAME_tKKK.exr --skip-existing --quiet [--threads C] OPTIONS`.
    fn task_words(&self) -> Vec<Word> {
        let frames = vec![
            Piece::Number(Number::Frame),
            Piece::Text("..".into()),
            Piece::Number(Number::Frame),
        ];
        let tile = vec![
            Piece::Number(Number::Tile),
            Piece::Text(format!("/{}", self.tiles)),
        ];
        let mut words = vec![
            Word::text(self.binary.to_string_lossy()),
            Word::text("render"),
            Word::text(self.scene.to_string_lossy()),
            Word::text("--frames"),
            Word(frames),
            Word::text("--tile"),
            Word(tile),
            Word::text("-o"),
            self.task_output_word(),
            Word::text("--skip-existing"),
            Word::text("--quiet"),
        ];
        if let Some(cpus) = self.cpus_per_task {
            words.extend([Word::text("--threads"), Word::text(cpus.to_string())]);
        }
        words.extend(self.render_options.iter().map(|o| Word::text(o.as_str())));
        words
    }

    /// Task `task`'s command line, word for word as its script runs it (the binary first).
    pub fn task_command(&self, task: u64) -> Vec<String> {
        let slot = self.slot_of_task(task);
        (self.task_words().iter())
            .map(|word| word.at(slot, self.tile_digits()))
            .collect()
    }

    /// Refuses, naming the option or file, whatever would not reach the scripts intact: a path
    /// (the binary, the scene, `-o`) that is not UTF-8, a control character in a path or a render
    /// option, a `--partition` or `--time` with more than plain characters
    /// ([`check_sbatch_value`]), and a backslash in `-o`, which Slurm reads in a log file's name
    /// as "no `%A` or `%a` here".
    pub fn check_script_values(&self) -> Result<(), String> {
        script_text("this quatrace binary", &self.binary)?;
        script_text("the scene", &self.scene)?;
        let output = script_text("-o", &self.output)?;
        for option in &self.render_options {
            check_no_control("the render options after --", option)?;
        }
        for (flag, value) in [("--partition", &self.partition), ("--time", &self.time)] {
            if let Some(value) = value {
                check_no_control(flag, value)?;
                check_sbatch_value(flag, value)?;
            }
        }
        if output.contains('\\') {
            return Err(format!(
                "-o {output}: holds a backslash, and Slurm reads a log file's name that holds one \
                 as having no %A or %a to fill in, so the tasks' logs could not be told apart"
            ));
        }
        Ok(())
    }

    /// Refuses (naming `-o`) a job whose folders cannot be made or whose scripts cannot be
    /// written: a file where `DIR`, `DIR/logs` or `DIR/parts` should be a folder, or a folder or
    /// special file where a script goes.
    pub fn check_locations(&self) -> Result<(), String> {
        let scripts = self.scripts();
        for script in [&scripts.render, &scripts.merge] {
            check_output_location(script).map_err(|m| format!("-o: {m}"))?;
        }
        for folder in [self.logs_dir(), self.parts_dir()] {
            if fs::symlink_metadata(&folder).is_ok() && !folder.is_dir() {
                return Err(format!(
                    "-o: {} is not a folder, and the job writes into it",
                    folder.display()
                ));
            }
        }
        Ok(())
    }

    /// Every file the job writes that may already exist, labelled for messages: its two scripts,
    /// its log and parts folders, and those of its merged frames and parts that are there already
    /// (found by listing `DIR` and `DIR/parts`: a file not there yet cannot be one the scene
    /// reads).
    pub fn files_written(&self) -> Result<Vec<OutputFile>, String> {
        let scripts = self.scripts();
        let mut files = vec![
            OutputFile::new(&scripts.render, "-o (the array job's script)"),
            OutputFile::new(&scripts.merge, "-o (the merge job's script)"),
            OutputFile::new(&self.logs_dir(), "-o (the log folder)"),
            OutputFile::new(&self.parts_dir(), "-o (the parts folder)"),
        ];
        files.extend(existing_files(self.dir(), |name| {
            self.frame_named(name).map(|f| format!("-o (frame {f})"))
        })?);
        files.extend(existing_files(&self.parts_dir(), |name| {
            let slot = self.part_named(name)?;
            Some(format!("-o (band {} of frame {})", slot.tile, slot.frame))
        })?);
        Ok(files)
    }

    /// The frame whose merged file is named `file_name`, if it is one of the job's.
    fn frame_named(&self, file_name: &str) -> Option<i64> {
        let prefix = format!("{}_", self.name());
        let number = file_name.strip_prefix(&prefix)?.strip_suffix(".exr")?;
        let frame = number.parse().ok()?;
        let slot = Slot { frame, tile: 0 };
        self.is_named(&self.frame_word(), slot, file_name)
            .then_some(frame)
    }

    /// The band and frame of the part named `file_name`, if it is one of the job's.
    fn part_named(&self, file_name: &str) -> Option<Slot> {
        let prefix = format!("{}_t", self.name());
        let numbers = file_name.strip_prefix(&prefix)?.strip_suffix(".exr")?;
        let (tile, frame) = numbers.split_once('_')?;
        let slot = Slot {
            frame: frame.parse().ok()?,
            tile: tile.parse().ok()?,
        };
        (slot.tile < self.tiles && self.is_named(&self.part_word(), slot, file_name))
            .then_some(slot)
    }

    /// Whether `slot` is in the job's frames and `word` names the file `file_name` there.
    fn is_named(&self, word: &Word, slot: Slot, file_name: &str) -> bool {
        let in_frames = (self.frames.0..=self.frames.1).contains(&slot.frame);
        let path = PathBuf::from(word.at(slot, self.tile_digits()));
        in_frames && path.file_name().is_some_and(|name| name == file_name)
    }

    /// `#SBATCH` lines shared by both scripts (values checked by
    /// [`FarmJob::check_script_values`]).
    fn resources(&self) -> String {
        let mut lines = String::new();
        let mut add = |flag: &str, value: Option<String>| {
            if let Some(value) = value {
                lines += &format!("#SBATCH --{flag}={value}\n");
            }
        };
        add("partition", self.partition.clone());
        add("time", self.time.clone());
        add("cpus-per-task", self.cpus_per_task.map(|c| c.to_string()));
        add("mem-per-cpu", self.mem_per_cpu.map(|m| m.to_string()));
        lines
    }

    /// The job array: task `i` runs [`FarmJob::task_command`]`(i)`, which renders band `i mod N`
    /// of frame `A + i div N` into `DIR/parts/`, skipping a part already complete and verified
    /// (`render --skip-existing`).
    pub fn render_script(&self) -> String {
        let throttle = self.max_running.map_or(String::new(), |m| format!("%{m}"));
        let command: Vec<String> = self.task_words().iter().map(Word::shell).collect();
        format!(
            "#!/bin/bash\n\
             # quatrace farm slurm: one task per frame × band of frames {a}..{b} in {n} bands.\n\
             # Submit it with the line farm slurm printed (or farm slurm --submit): it names the\n\
             # log files (sbatch --output), which this script cannot.\n\
             #SBATCH --array=0-{last}{throttle}\n\
             {resources}\
             set -euo pipefail\n\
             task=${{SLURM_ARRAY_TASK_ID:?this script runs as a Slurm job array (sbatch)}}\n\
             frame=$(({a} + task / {n}))\n\
             tile=$((task % {n}))\n\
             padded_tile=$(printf %0{digits}d \"$tile\")\n\
             exec {command}\n",
            a = self.frames.0,
            b = self.frames.1,
            n = self.tiles,
            last = self.task_count() - 1,
            resources = self.resources(),
            digits = self.tile_digits(),
            command = command.join(" "),
        )
    }

    /// The merge job: each frame's bands into `DIR/NAME_FFFF.exr` (`merge --skip-existing`).
    pub fn merge_script(&self) -> String {
        format!(
            "#!/bin/bash\n\
             # quatrace farm slurm: merges the bands of frames {a}..{b} once the array is done.\n\
             # Submit it with the line farm slurm printed (or farm slurm --submit).\n\
             {resources}\
             set -euo pipefail\n\
             for ((round = 0; round < {frames}; round++)); do\n  \
             frame=$(({a} + round))\n  \
             padded_frame=$(printf %04d \"$frame\")\n  \
             parts=()\n  \
             for ((tile = 0; tile < {n}; tile++)); do\n    \
             padded_tile=$(printf %0{digits}d \"$tile\")\n    \
             parts+=({part})\n  \
             done\n  \
             {binary} merge --skip-existing \"${{parts[@]}}\" -o {whole}\n\
             done\n",
            a = self.frames.0,
            b = self.frames.1,
            frames = self.frames.1 - self.frames.0 + 1,
            resources = self.resources(),
            n = self.tiles,
            digits = self.tile_digits(),
            part = self.part_word().shell(),
            binary = shell_word(&self.binary.to_string_lossy()),
            whole = self.frame_word().shell(),
        )
    }

    /// Where the two scripts go: `DIR/NAME.render.sbatch` and `DIR/NAME.merge.sbatch`.
    pub fn scripts(&self) -> Scripts {
        let name = self.name();
        Scripts {
            render: self.dir().join(format!("{name}.render.sbatch")),
            merge: self.dir().join(format!("{name}.merge.sbatch")),
        }
    }

    /// Writes both scripts into `DIR` (atomically; `DIR/logs` and `DIR/parts` made) and returns
    /// their paths.
    pub fn write_scripts(&self) -> Result<Scripts> {
        for path in [self.logs_dir(), self.parts_dir()] {
            fs::create_dir_all(&path)
                .with_context(|| format!("cannot make the directory {}", path.display()))?;
        }
        let scripts = self.scripts();
        for (path, text) in [
            (&scripts.render, self.render_script()),
            (&scripts.merge, self.merge_script()),
        ] {
            crate::film::write_atomically(path, |file| Ok(file.write_all(text.as_bytes())?))?;
        }
        Ok(scripts)
    }

    /// sbatch's arguments for the array job, after `--parsable`: its tasks' log files
    /// (`DIR/logs/NAME_%A_%a.log`) and its script.
    pub fn array_submission(&self) -> Vec<String> {
        let logs = self.logs_dir().join(self.name());
        vec![
            format!("--output={}", slurm_file_name(&logs, "_%A_%a.log")),
            self.scripts().render.to_string_lossy().into_owned(),
        ]
    }

    /// sbatch's arguments for the merge job, after `--parsable --dependency=afterok:ARRAY`: it is
    /// cancelled if a task fails for good, logs to `DIR/logs/NAME_merge_%j.log`, and its script.
    pub fn merge_submission(&self) -> Vec<String> {
        let logs = self.logs_dir().join(self.name());
        vec![
            "--kill-on-invalid-dep=yes".into(),
            format!("--output={}", slurm_file_name(&logs, "_merge_%j.log")),
            self.scripts().merge.to_string_lossy().into_owned(),
        ]
    }

    /// The shell line that submits both jobs as [`submit`] does, every word quoted.
    pub fn submit_line(&self) -> String {
        format!(
            "jid=$(sbatch --parsable {}) && sbatch --dependency=afterok:\"$jid\" {}",
            shell_line(&self.array_submission()),
            shell_line(&self.merge_submission())
        )
    }
}

/// Fails, naming Slurm, unless `sbatch` is on the PATH.
pub fn check_sbatch() -> Result<()> {
    let found = std::env::var_os("PATH")
        .is_some_and(|path| std::env::split_paths(&path).any(|dir| dir.join("sbatch").is_file()));
    if !found {
        bail!(
            "--submit needs Slurm's sbatch, which is not on the PATH (without --submit the job \
             scripts are only written, to be submitted by hand)"
        );
    }
    Ok(())
}

/// Submits the array, then the merge job depending on it (`afterok`), with the arguments of
/// [`FarmJob::array_submission`] and [`FarmJob::merge_submission`], and returns their job ids.
pub fn submit(job: &FarmJob) -> Result<(String, String)> {
    let array = sbatch(&job.array_submission())?;
    let dependency = format!("--dependency=afterok:{array}");
    let merge = sbatch(&[&[dependency][..], &job.merge_submission()].concat())?;
    Ok((array, merge))
}

/// `sbatch --parsable ARGS` (the script last): the job id.
fn sbatch(args: &[String]) -> Result<String> {
    let script = args.last().map_or("", String::as_str);
    let output = Command::new("sbatch")
        .arg("--parsable")
        .args(args)
        .output()
        .context("cannot run sbatch")?;
    if !output.status.success() {
        bail!(
            "sbatch {script} failed ({}): {}",
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    // `--parsable` prints `id` or `id;cluster`.
    let id = stdout.trim().split(';').next().unwrap_or_default();
    if id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
        bail!("sbatch {script} printed no job id: {stdout:?}");
    }
    Ok(id.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job() -> FarmJob {
        FarmJob {
            binary: "/opt/quatrace".into(),
            scene: "/scenes/it's.toml".into(),
            frames: (3, 6),
            tiles: 4,
            output: "/farm/out/shot.exr".into(),
            render_options: vec!["--channels".into(), "Z".into()],
            max_running: Some(5),
            partition: None,
            time: Some("00:10:00".into()),
            cpus_per_task: Some(2),
            mem_per_cpu: None,
        }
    }

    #[test]
    fn the_array_has_a_task_per_frame_and_band() {
        let script = job().render_script();
        assert!(script.contains("#SBATCH --array=0-15%5\n"), "{script}");
        assert!(script.contains("#SBATCH --time=00:10:00\n"));
        assert!(script.contains("#SBATCH --cpus-per-task=2\n"));
        assert!(!script.contains("--partition"));
        assert!(script.contains("frame=$((3 + task / 4))"));
        assert!(script.contains(
            "exec /opt/quatrace render '/scenes/it'\\''s.toml' --frames \"$frame\"..\"$frame\" \
             --tile \"$tile\"/4 -o /farm/out/parts/shot_t\"$padded_tile\".exr --skip-existing \
             --quiet --threads 2 --channels Z\n"
        ));
    }

    #[test]
    fn a_task_command_is_its_frame_and_band() {
        let job = job();
        let last = job.task_command(15);
        assert_eq!(job.slot_of_task(15), Slot { frame: 6, tile: 3 });
        assert_eq!(
            last[3..9],
            [
                "--frames",
                "6..6",
                "--tile",
                "3/4",
                "-o",
                "/farm/out/parts/shot_t003.exr"
            ]
        );
    }

    #[test]
    fn the_merge_job_names_every_band_of_every_frame() {
        let script = job().merge_script();
        assert!(script.contains("round < 4;"), "{script}");
        assert!(script.contains("frame=$((3 + round))"));
        assert!(script.contains("tile < 4;"));
        assert!(
            script.contains("/farm/out/parts/shot_t\"$padded_tile\"_\"$padded_frame\".exr"),
            "{script}"
        );
        assert!(script.contains("-o /farm/out/shot_\"$padded_frame\".exr"));
    }

    #[test]
    fn the_job_knows_its_own_files_by_name() {
        let job = job();
        assert_eq!(job.frame_named("shot_0003.exr"), Some(3));
        assert_eq!(
            job.frame_named("shot_0007.exr"),
            None,
            "not one of frames 3..6"
        );
        assert_eq!(
            job.frame_named("shot_3.exr"),
            None,
            "not padded as the merge job pads"
        );
        assert_eq!(job.frame_named("shot_t000_0003.exr"), None);
        assert_eq!(
            job.part_named("shot_t002_0005.exr"),
            Some(Slot { frame: 5, tile: 2 })
        );
        assert_eq!(job.part_named("shot_t004_0005.exr"), None, "band 4 of 4");
        assert_eq!(job.part_named("shot_t02_0005.exr"), None);
        assert_eq!(job.part_named("shot_0005.exr"), None);
    }

    /// Runs `script` with bash for `task` (a job array's task, else the merge job) with `binary`
    /// a fake that records each run's words, and returns the runs, each as its words.
    fn runs(script: &str, task: Option<u64>, record: &Path) -> Vec<Vec<String>> {
        let _ = fs::remove_file(record);
        let mut bash = Command::new("bash");
        bash.arg("-c").arg(script).arg("farm-script");
        if let Some(task) = task {
            bash.env("SLURM_ARRAY_TASK_ID", task.to_string());
        }
        let out = bash.env("RECORD", record).output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = fs::read_to_string(record).unwrap();
        let runs = text.split_terminator('\n');
        runs.map(|run| run.split_terminator('\0').map(String::from).collect())
            .collect()
    }

    #[test]
    fn each_task_runs_its_task_command_word_for_word() {
        let dir = tempfile::tempdir().unwrap();
        let folder = dir.path().join("odd $(x) `y` 'z' \"w\" é");
        fs::create_dir_all(&folder).unwrap();
        let binary = folder.join("fake quatrace");
        let recorder =
            "#!/bin/bash\nprintf '%s\\0' \"$0\" \"$@\" >> \"$RECORD\"\necho >> \"$RECORD\"\n";
        fs::write(&binary, recorder).unwrap();
        use std::os::unix::fs::PermissionsExt;
        fs::set_permissions(&binary, fs::Permissions::from_mode(0o755)).unwrap();
        let job = FarmJob {
            binary,
            scene: folder.join("it's; $HOME.toml"),
            frames: (-2, 1),
            tiles: 3,
            output: folder.join("a b/%A ~x.exr"),
            render_options: vec!["--camera".into(), "Cam 'one' $(x)".into(), "".into()],
            ..job()
        };
        let record = dir.path().join("record");
        for task in 0..job.task_count() {
            let ran = runs(&job.render_script(), Some(task), &record);
            assert_eq!(ran, [job.task_command(task)], "task {task}");
        }
        let merges = runs(&job.merge_script(), None, &record);
        assert_eq!(merges.len(), 4, "one merge per frame");
        for (merge, frame) in merges.iter().zip(-2..) {
            let parts = (0..3).map(|tile| job.part_word().at(Slot { frame, tile }, 3));
            let whole = job.frame_word().at(Slot { frame, tile: 0 }, 3);
            let mut expected = vec![job.binary.display().to_string(), "merge".into()];
            expected.push("--skip-existing".into());
            expected.extend(parts);
            expected.extend(["-o".into(), whole]);
            assert_eq!(*merge, expected, "frame {frame}");
        }
    }

    #[test]
    fn quoting_survives_the_shell() {
        let words = [
            "plain",
            "it's",
            "a b",
            "$HOME",
            "\"q\"",
            "back\\slash",
            "",
            "~x",
            "a*",
            "#c",
            "é",
            "x=1",
            "$(touch x)",
            "`y`",
            "a;b",
            "{a,b}",
            "!x",
        ];
        for word in words {
            let out = Command::new("sh")
                .arg("-c")
                .arg(format!("printf %s {}", shell_word(word)))
                .output()
                .unwrap();
            assert_eq!(String::from_utf8_lossy(&out.stdout), word);
        }
        assert_eq!(shell_word("--output=/a/b_%A.log"), "--output=/a/b_%A.log");
        assert_eq!(shell_word("a b"), "'a b'");
    }
}
