//! The guard on what a run writes: every output is checked, before any work, against every file the
//! run reads and against every other output, by file identity (device and inode), so that no output
//! can replace an input (through a symlink, a hard link or `./a/../t.obj` alike) or another output.

use crate::scene::InputFile;
use std::collections::HashMap;
use std::fs;
use std::path::{Component, Path, PathBuf};

/// A file the run will write, and the flag that named it (`-o`, `--png`, `-o (frame 7)` …).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OutputFile {
    /// Where it is written.
    pub path: PathBuf,
    /// The flag that named it (`-o`, `--png`, …), for messages.
    pub flag: String,
}

impl OutputFile {
    /// The output `path`, named by `flag`.
    pub fn new(path: &Path, flag: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            flag: flag.into(),
        }
    }
}

/// Which file a path names, whether or not it exists yet.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
enum FileKey {
    /// An existing file (symlinks followed).
    Existing(Identity),
    /// A file still to be made: its deepest existing directory and the path below it, normalised.
    New(Identity, PathBuf),
}

/// The identity of an existing file: device and inode (elsewhere than Unix, the canonical path).
#[cfg(unix)]
type Identity = (u64, u64);
#[cfg(not(unix))]
type Identity = PathBuf;

#[cfg(unix)]
fn identity(path: &Path) -> Option<Identity> {
    use std::os::unix::fs::MetadataExt;
    fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
}

#[cfg(not(unix))]
fn identity(path: &Path) -> Option<Identity> {
    path.canonicalize().ok()
}

/// The key of an existing file, `None` if `path` names nothing (yet).
fn existing_key(path: &Path) -> Option<FileKey> {
    identity(path).map(FileKey::Existing)
}

/// The key of an output: the file itself if it exists, else its deepest existing ancestor and the
/// rest of the path with `.` and `..` resolved lexically (that part has no symlinks: it does not
/// exist), which may name an existing file after all. Two spellings of one file get one key.
fn output_key(path: &Path) -> FileKey {
    if let Some(key) = existing_key(path) {
        return key;
    }
    for ancestor in path.ancestors().skip(1) {
        let directory = if ancestor.as_os_str().is_empty() {
            Path::new(".")
        } else {
            ancestor
        };
        if let Some(id) = identity(directory) {
            let below = normalise(path.strip_prefix(ancestor).unwrap_or(path));
            // `sub/../t.obj` with no `sub` yet is `t.obj` once the directories are made.
            return existing_key(&directory.join(&below)).unwrap_or(FileKey::New(id, below));
        }
    }
    // Not even the working directory exists: the spelling is all there is.
    FileKey::New(Identity::default(), normalise(path))
}

/// `a/./b/../c` → `a/c`, lexically (a leading `..` is kept).
pub(crate) fn normalise(path: &Path) -> PathBuf {
    let mut parts: Vec<Component> = Vec::new();
    for component in path.components() {
        match component {
            Component::CurDir => {}
            Component::ParentDir if matches!(parts.last(), Some(Component::Normal(_))) => {
                parts.pop();
            }
            other => parts.push(other),
        }
    }
    parts.iter().collect()
}

/// Refuses (with a message naming both paths and what each is) an output that is a file the run
/// reads, or that another output also names. Inputs that do not exist cannot be replaced and are
/// skipped.
pub fn check_outputs(outputs: &[OutputFile], inputs: &[InputFile]) -> Result<(), String> {
    let read: HashMap<FileKey, &InputFile> = inputs
        .iter()
        .rev() // the first-listed input of a file is the one named
        .filter_map(|input| existing_key(&input.path).map(|key| (key, input)))
        .collect();
    let mut written: HashMap<FileKey, &OutputFile> = HashMap::with_capacity(outputs.len());
    for output in outputs {
        let key = output_key(&output.path);
        if let Some(input) = read.get(&key) {
            return Err(format!(
                "{} {} is {}, {} that this run reads: choose another output (nothing was written)",
                output.flag,
                output.path.display(),
                input.path.display(),
                input.role
            ));
        }
        if is_character_device(&output.path) {
            continue; // several outputs may all go to /dev/null
        }
        if let Some(first) = written.insert(key, output) {
            return Err(format!(
                "{} {} and {} {} are the same file: give each output its own name (nothing was \
                 written)",
                first.flag,
                first.path.display(),
                output.flag,
                output.path.display()
            ));
        }
    }
    Ok(())
}

/// Refuses an output that would land under a file or on a directory. Missing directories are fine:
/// they are made when the output is written.
pub fn check_output_location(out: &Path) -> Result<(), String> {
    let existing = out
        .ancestors()
        .skip(1)
        .find(|a| a.as_os_str().is_empty() || a.exists());
    if let Some(file) = existing.filter(|a| !a.as_os_str().is_empty() && !a.is_dir()) {
        return Err(format!(
            "{}: {} is not a directory",
            out.display(),
            file.display()
        ));
    }
    if out.is_dir() {
        return Err(format!("{}: the output path is a directory", out.display()));
    }
    if let Ok(metadata) = fs::metadata(out) {
        let kind = metadata.file_type();
        if !kind.is_file() && !is_stream(&kind) {
            return Err(format!(
                "{}: the output is not a regular file, a character device (such as /dev/null) \
                 or a FIFO, and quatrace will not replace it",
                out.display()
            ));
        }
    }
    Ok(())
}

/// Whether an existing output is a character device (`/dev/null`) or a FIFO: written to directly,
/// never replaced (see [`crate::film::write_atomically`]).
pub fn is_stream(kind: &fs::FileType) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        kind.is_char_device() || kind.is_fifo()
    }
    #[cfg(not(unix))]
    {
        let _ = kind;
        false
    }
}

/// Whether `path` is an existing character device: any number of outputs may go there.
fn is_character_device(path: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        fs::metadata(path).is_ok_and(|m| m.file_type().is_char_device())
    }
    #[cfg(not(unix))]
    {
        let _ = path;
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn output(path: &Path) -> OutputFile {
        OutputFile::new(path, "-o")
    }

    #[test]
    fn spellings_of_a_new_file_are_one_file() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        fs::create_dir(d.join("a")).unwrap();
        let same = [
            d.join("x.exr"),
            d.join("a/../x.exr"),
            d.join("./x.exr"),
            d.join("new/../x.exr"),
        ];
        for path in &same[1..] {
            assert_eq!(output_key(path), output_key(&same[0]), "{}", path.display());
        }
        assert_ne!(output_key(&d.join("a/x.exr")), output_key(&same[0]));
        assert_eq!(
            output_key(&d.join("new/deeper/x.exr")),
            output_key(&d.join("new/./deeper/../deeper/x.exr"))
        );
    }

    #[test]
    fn links_to_an_input_are_the_input() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let obj = d.join("t.obj");
        fs::write(&obj, "v 0 0 0\n").unwrap();
        fs::hard_link(&obj, d.join("hard.obj")).unwrap();
        #[cfg(unix)]
        std::os::unix::fs::symlink(&obj, d.join("soft.obj")).unwrap();
        let inputs = [InputFile::new(&obj, "the OBJ of mesh 't'")];
        for name in ["t.obj", "hard.obj", "soft.obj", "sub/../t.obj"] {
            let path = d.join(name);
            if !cfg!(unix) && name == "soft.obj" {
                continue;
            }
            let message = check_outputs(&[output(&path)], &inputs).unwrap_err();
            assert!(message.contains("the OBJ of mesh 't'"), "{name}: {message}");
            assert!(message.contains(&obj.display().to_string()), "{message}");
        }
        assert!(check_outputs(&[output(&d.join("other.exr"))], &inputs).is_ok());
    }

    #[test]
    fn two_outputs_naming_one_file_clash() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let outputs = [
            OutputFile::new(&d.join("a.png"), "--png"),
            OutputFile::new(&d.join("b/../a.png"), "--depth-png"),
        ];
        let message = check_outputs(&outputs, &[]).unwrap_err();
        assert!(
            message.contains("--png") && message.contains("--depth-png"),
            "{message}"
        );
        assert!(message.contains("same file"), "{message}");
    }

    #[test]
    fn missing_inputs_are_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("gone.mtl");
        let inputs = [InputFile::new(&missing, "an MTL of mesh 'm'")];
        assert!(check_outputs(&[output(&missing)], &inputs).is_ok());
    }
}
