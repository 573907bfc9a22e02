//! `quatrace farm slurm`: a frame range and its bands as one Slurm job array (one task per frame ×
//! band, each an independent `quatrace render`), and the merge job that waits for it (`afterok`).

use anyhow::{bail, Context, Result};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

/// What the job array renders and how Slurm should run it.
#[derive(Debug)]
pub struct FarmJob {
    /// The quatrace binary the tasks run (this one).
    pub binary: PathBuf,
    /// The scene, as an absolute path.
    pub scene: PathBuf,
    /// The first and last frame, inclusive (`--frames A..B`).
    pub frames: (i64, i64),
    /// Bands per frame (`render --tile K/N`).
    pub tiles: u32,
    /// `DIR/NAME.exr`: frame `F` ends as `DIR/NAME_FFFF.exr`.
    pub output: PathBuf,
    /// Further `render` options, passed to every task.
    pub render_options: Vec<String>,
    /// `--max-running`: at most this many array tasks at once.
    pub max_running: Option<u32>,
    /// `--partition`.
    pub partition: Option<String>,
    /// `--time`, a task's time limit.
    pub time: Option<String>,
    /// `--cpus-per-task`.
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

/// A word for a POSIX shell: single-quoted, with each `'` written as `'\''`.
fn quoted(word: &str) -> String {
    format!("'{}'", word.replace('\'', r"'\''"))
}

fn quoted_path(path: &Path) -> String {
    quoted(&path.to_string_lossy())
}

impl FarmJob {
    /// The output's directory and stem: `DIR` and `NAME` of `DIR/NAME.exr`.
    fn dir_and_name(&self) -> (PathBuf, String) {
        let dir = self.output.parent().unwrap_or(Path::new(".")).to_path_buf();
        let name = self
            .output
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy();
        (dir, name.into_owned())
    }

    /// Tasks in the array: frames × bands.
    pub fn task_count(&self) -> u64 {
        (self.frames.1 - self.frames.0 + 1) as u64 * u64::from(self.tiles)
    }

    /// Digits of the band number in the parts' names.
    fn tile_digits(&self) -> usize {
        (self.tiles - 1).to_string().len().max(3)
    }

    /// `#SBATCH` lines shared by both scripts.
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

    /// The job array: task `i` renders band `i mod N` of frame `A + i div N` into `DIR/parts/`,
    /// skipping a part already complete and verified (`render --skip-existing`).
    pub fn render_script(&self) -> String {
        let (dir, name) = self.dir_and_name();
        let throttle = self.max_running.map_or(String::new(), |m| format!("%{m}"));
        let logs = dir.join("logs").join(format!("{name}_%A_%a.log"));
        let part = dir.join("parts").join(format!("{name}_t"));
        let options: Vec<String> = self.render_options.iter().map(|o| quoted(o)).collect();
        format!(
            "#!/bin/bash\n\
             # quatrace farm slurm: one task per frame × band of frames {a}..{b} in {n} bands.\n\
             #SBATCH --job-name={job}\n\
             #SBATCH --array=0-{last}{throttle}\n\
             #SBATCH --output={logs}\n\
             {resources}\
             set -euo pipefail\n\
             task=${{SLURM_ARRAY_TASK_ID:?this script runs as a Slurm job array (sbatch)}}\n\
             frame=$(({a} + task / {n}))\n\
             tile=$((task % {n}))\n\
             threads=()\n\
             if [ -n \"${{SLURM_CPUS_PER_TASK:-}}\" ]; then threads=(--threads \"$SLURM_CPUS_PER_TASK\"); fi\n\
             exec {binary} render {scene} --frames \"$frame..$frame\" --tile \"$tile/{n}\" \\\n  \
             -o {part}\"$(printf %0{digits}d \"$tile\")\".exr --skip-existing --quiet \"${{threads[@]}}\" {options}\n",
            a = self.frames.0,
            b = self.frames.1,
            n = self.tiles,
            job = quoted(&format!("quatrace-{name}")),
            last = self.task_count() - 1,
            logs = quoted_path(&logs),
            resources = self.resources(),
            binary = quoted_path(&self.binary),
            scene = quoted_path(&self.scene),
            part = quoted_path(&part),
            digits = self.tile_digits(),
            options = options.join(" "),
        )
    }

    /// The merge job: each frame's bands into `DIR/NAME_FFFF.exr` (`merge --skip-existing`).
    pub fn merge_script(&self) -> String {
        let (dir, name) = self.dir_and_name();
        let logs = dir.join("logs").join(format!("{name}_merge_%j.log"));
        let part = dir.join("parts").join(format!("{name}_t"));
        let whole = dir.join(format!("{name}_"));
        format!(
            "#!/bin/bash\n\
             # quatrace farm slurm: merges the bands of frames {a}..{b} once the array is done.\n\
             #SBATCH --job-name={job}\n\
             #SBATCH --output={logs}\n\
             {resources}\
             set -euo pipefail\n\
             for frame in $(seq -- {a} {b}); do\n  \
             f=$(printf %04d \"$frame\")\n  \
             parts=()\n  \
             for tile in $(seq 0 {last_tile}); do\n    \
             parts+=({part}\"$(printf %0{digits}d \"$tile\")_$f\".exr)\n  \
             done\n  \
             {binary} merge --skip-existing \"${{parts[@]}}\" -o {whole}\"$f\".exr\n\
             done\n",
            a = self.frames.0,
            b = self.frames.1,
            job = quoted(&format!("quatrace-{name}-merge")),
            logs = quoted_path(&logs),
            resources = self.resources(),
            last_tile = self.tiles - 1,
            part = quoted_path(&part),
            digits = self.tile_digits(),
            binary = quoted_path(&self.binary),
            whole = quoted_path(&whole),
        )
    }

    /// Writes both scripts into `DIR` (atomically; `DIR/logs` and `DIR/parts` made) and returns
    /// their paths.
    pub fn write_scripts(&self) -> Result<Scripts> {
        let (dir, name) = self.dir_and_name();
        for sub in ["logs", "parts"] {
            let path = dir.join(sub);
            std::fs::create_dir_all(&path)
                .with_context(|| format!("cannot make the directory {}", path.display()))?;
        }
        let scripts = Scripts {
            render: dir.join(format!("{name}.render.sbatch")),
            merge: dir.join(format!("{name}.merge.sbatch")),
        };
        for (path, text) in [
            (&scripts.render, self.render_script()),
            (&scripts.merge, self.merge_script()),
        ] {
            crate::film::write_atomically(path, |file| Ok(file.write_all(text.as_bytes())?))?;
        }
        Ok(scripts)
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

/// Submits the array, then the merge job depending on it (`afterok`; it is cancelled if a task
/// fails for good), and returns their job ids.
pub fn submit(scripts: &Scripts) -> Result<(String, String)> {
    let array = sbatch(&[], &scripts.render)?;
    let dependency = format!("--dependency=afterok:{array}");
    let merge = sbatch(&[&dependency, "--kill-on-invalid-dep=yes"], &scripts.merge)?;
    Ok((array, merge))
}

/// `sbatch --parsable ARGS SCRIPT`: the job id.
fn sbatch(args: &[&str], script: &Path) -> Result<String> {
    let output = Command::new("sbatch")
        .arg("--parsable")
        .args(args)
        .arg(script)
        .output()
        .context("cannot run sbatch")?;
    if !output.status.success() {
        bail!(
            "sbatch {} failed ({}): {}",
            script.display(),
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    // `--parsable` prints `id` or `id;cluster`.
    let id = stdout.trim().split(';').next().unwrap_or_default();
    if id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
        bail!("sbatch {} printed no job id: {stdout:?}", script.display());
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
        assert!(
            script.contains("'/scenes/it'\\''s.toml'"),
            "quoted: {script}"
        );
        assert!(script.contains("--skip-existing"));
        assert!(script.contains("'--channels' 'Z'"));
        assert!(script.contains("frame=$((3 + task / 4))"));
    }

    #[test]
    fn the_merge_job_names_every_band_of_every_frame() {
        let script = job().merge_script();
        assert!(script.contains("seq -- 3 6"), "{script}");
        assert!(script.contains("seq 0 3"));
        assert!(script.contains("'/farm/out/parts/shot_t'\"$(printf %03d \"$tile\")_$f\".exr"));
        assert!(script.contains("-o '/farm/out/shot_'\"$f\".exr"));
    }

    #[test]
    fn quoting_survives_the_shell() {
        for word in ["plain", "it's", "a b", "$HOME", "\"q\"", "back\\slash"] {
            let out = Command::new("sh")
                .arg("-c")
                .arg(format!("printf %s {}", quoted(word)))
                .output()
                .unwrap();
            assert_eq!(String::from_utf8_lossy(&out.stdout), word);
        }
    }
}
