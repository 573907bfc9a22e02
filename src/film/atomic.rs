//! Atomic output: every file is written to a fresh temporary file beside its target, created
//! exclusively under an unpredictable name (never through a planted link), and renamed into place
//! only when complete; interrupts remove what is unfinished.

use anyhow::{Context, Result};
use std::fs::{self, File};
use std::io::{Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

/// Temporary files being written now, removed by [`discard_unfinished_outputs`] when the process
/// is interrupted.
static UNFINISHED: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn unfinished() -> MutexGuard<'static, Vec<PathBuf>> {
    UNFINISHED
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Removes every temporary output still being written and returns with the registry locked, so
/// that no rename can complete afterwards: the caller is about to exit (on SIGINT or SIGTERM).
/// Every target is then either its previous file or a complete new one.
pub fn discard_unfinished_outputs() -> MutexGuard<'static, Vec<PathBuf>> {
    let mut files = unfinished();
    for tmp in files.drain(..) {
        let _ = fs::remove_file(tmp);
    }
    files
}

/// Runs `write` on a new temporary file beside `path` (creating missing directories first), then
/// renames it to `path`; on failure the temporary file is removed and `path` is left as it was.
///
/// The temporary file is `DIR/.NAME.XXXXXX.tmp` with a random `XXXXXX`, created with `O_EXCL`
/// (an existing file or symlink of that name is never opened, let alone written through) and the
/// permissions `File::create` gives; `write` gets its handle, never its name, so nothing can swap
/// the file under it. It is registered for [`discard_unfinished_outputs`] until it is renamed or
/// removed. A `path` that is a character device (`/dev/null`) or a FIFO is not renamed onto
/// (that would replace the device with a regular file): see [`write_to_stream`].
pub fn write_atomically(path: &Path, write: impl FnOnce(&mut File) -> Result<()>) -> Result<()> {
    if fs::metadata(path).is_ok_and(|m| crate::outputs::is_stream(&m.file_type())) {
        return write_to_stream(path, write);
    }
    let dir = match path.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(dir) => {
            fs::create_dir_all(dir)
                .with_context(|| format!("cannot create the output directory {}", dir.display()))?;
            dir
        }
        None => Path::new("."),
    };
    let cannot_write = || format!("cannot write {}", path.display());
    let mut tmp = temporary_file(path, dir).with_context(cannot_write)?;
    unfinished().push(tmp.path().to_path_buf());
    let written = write(tmp.as_file_mut()).and_then(|()| Ok(tmp.as_file().sync_all()?));
    // The rename (or the removal) happens under the registry's lock, so an interrupt sees the
    // temporary file either still registered or already in place.
    let mut files = unfinished();
    files.retain(|f| f != tmp.path());
    // On an error, dropping `tmp` removes it.
    let result = written.and_then(|()| Ok(tmp.persist(path).map(drop)?));
    drop(files);
    result.with_context(cannot_write)
}

/// A new, empty file `dir/.NAME.XXXXXX.tmp` for the output `path`, made exclusively.
fn temporary_file(path: &Path, dir: &Path) -> std::io::Result<tempfile::NamedTempFile> {
    let name = path
        .file_name()
        .map_or("output".into(), |n| n.to_string_lossy().into_owned());
    let prefix = format!(".{name}.");
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    #[cfg(unix)]
    {
        // What `File::create` asks for (the umask then applies), not tempfile's private 0600: an
        // output on a farm's shared disk must be readable as any other file there.
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(fs::Permissions::from_mode(0o666));
    }
    builder.tempfile_in(dir)
}

/// Writes a character device or FIFO `path`: `write` makes the whole file in an anonymous
/// temporary file (unnamed, so nothing can be planted at its name; the EXR encoder seeks, which a
/// FIFO cannot), which is then copied to `path`. The opened target is checked to be a device or
/// FIFO still, so a regular file swapped in meanwhile is never written in place.
fn write_to_stream(path: &Path, write: impl FnOnce(&mut File) -> Result<()>) -> Result<()> {
    let copied = || -> Result<()> {
        let mut staging = tempfile::tempfile().context("cannot make a temporary file")?;
        write(&mut staging)?;
        staging.seek(SeekFrom::Start(0))?;
        let mut target = fs::OpenOptions::new().write(true).open(path)?;
        if !crate::outputs::is_stream(&target.metadata()?.file_type()) {
            anyhow::bail!("it is no longer a character device or FIFO");
        }
        std::io::copy(&mut staging, &mut target)?;
        Ok(())
    };
    copied().with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn write_bytes(bytes: &'static [u8]) -> impl FnOnce(&mut File) -> Result<()> {
        move |file| Ok(file.write_all(bytes)?)
    }

    #[test]
    fn missing_directories_are_made_for_an_output() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("new/deeper/out.json");
        write_atomically(&target, write_bytes(b"{}")).unwrap();
        assert_eq!(fs::read(&target).unwrap(), b"{}");
    }

    #[test]
    fn failed_write_leaves_previous_file_intact() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.exr");
        fs::write(&target, b"previous").unwrap();
        let err = write_atomically(&target, |file| {
            file.write_all(b"half")?;
            anyhow::bail!("disk full")
        });
        assert!(err.is_err());
        assert_eq!(fs::read(&target).unwrap(), b"previous");
        assert_eq!(
            fs::read_dir(dir.path()).unwrap().count(),
            1,
            "temporary file removed"
        );
    }

    #[test]
    fn the_temporary_file_is_hidden_beside_the_target_and_gone_after() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("x.exr");
        let mut seen = None;
        write_atomically(&target, |file| {
            let names: Vec<String> = fs::read_dir(dir.path())
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            seen = Some(names);
            Ok(file.write_all(b"done")?)
        })
        .unwrap();
        let names = seen.unwrap();
        assert_eq!(names.len(), 1, "{names:?}");
        assert!(
            names[0].starts_with(".x.exr.") && names[0].ends_with(".tmp"),
            "{names:?}"
        );
        assert_ne!(names[0], format!(".x.exr.{}.tmp", std::process::id()));
        let left: Vec<_> = fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(left.len(), 1);
        assert_eq!(fs::read(&target).unwrap(), b"done");
    }

    #[cfg(unix)]
    #[test]
    fn outputs_get_the_permissions_of_an_ordinary_new_file() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let ours = dir.path().join("ours.exr");
        let plain = dir.path().join("plain.exr");
        write_atomically(&ours, write_bytes(b"x")).unwrap();
        File::create(&plain).unwrap();
        let mode = |p: &Path| fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&ours), mode(&plain));
    }
}
