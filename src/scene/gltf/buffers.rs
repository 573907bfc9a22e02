//! glTF buffers: the bytes of the GLB chunk, of `data:` URIs and of files beside the scene, read
//! only where the buffer views an accessor or an image names lie.

use super::error;
use crate::scene::{InputFile, LoadBudget, SceneError};
use gltf::json;
use std::ops::Range;
use std::path::Path;

/// The buffers' bytes, and how many of them were read from files or decoded (reserved until they
/// are dropped, at the end of loading).
pub(super) struct Buffers {
    pub(super) bytes: Vec<Vec<u8>>,
    pub(super) read: u64,
}

/// The buffers' bytes: the GLB chunk and embedded `data:` URIs whole (they are in memory already),
/// and of a file beside the scene only the bytes that the buffer views an accessor or an image
/// names cover, each run of overlapping views read once (reserved first, naming `buffers[i]`)
/// and the runs packed one after another, those views' offsets in `root` moved to match. Every
/// view is first checked to lie inside its buffer.
pub(super) fn buffers(
    path: &Path,
    root: &mut json::Root,
    base: &UriBase,
    mut blob: Option<Vec<u8>>,
    inputs: &mut Vec<InputFile>,
    budget: &mut LoadBudget,
) -> Result<Buffers, SceneError> {
    let is_named = named_views(root);
    let mut views_of = vec![Vec::new(); root.buffers.len()];
    for (v, view) in root.buffer_views.iter().enumerate() {
        views_of[view.buffer.value()].push(v);
    }
    let mut out = Buffers {
        bytes: Vec::new(),
        read: 0,
    };
    for (b, views) in views_of.iter().enumerate() {
        let at = format!("buffers[{b}]");
        let source = match root.buffers[b].uri.as_deref() {
            None => Source::Bytes(blob.take().ok_or_else(|| {
                error(path, &at, "has no uri and the file has no GLB binary chunk")
            })?),
            Some(uri) => {
                let role = format!("buffer {b} of the glTF");
                uri_source(path, &format!("{at}.uri"), uri, base, inputs, role)?
            }
        };
        let held = match &source {
            Source::Bytes(bytes) => bytes.len() as u64,
            Source::File(file) => crate::scene::file_len(file),
        };
        let length = root.buffers[b].byte_length.0;
        if held < length {
            return Err(error(
                path,
                format!("{at}.byteLength"),
                format!("is {length}, but the buffer holds only {held} bytes"),
            ));
        }
        check_views(path, root, views, held)?;
        let bytes = match source {
            Source::Bytes(bytes) => bytes,
            Source::File(file) => {
                let named: Vec<usize> = views.iter().copied().filter(|&v| is_named[v]).collect();
                let runs = view_runs(root, &named);
                let total: u64 = runs.iter().map(|r| r.end - r.start).sum();
                let what = format!("reading the {total} bytes of it that its buffer views cover");
                budget.reserve(path, &at, &what, total)?;
                out.read += total;
                let bytes = read_runs(path, &format!("{at}.uri"), &file, &runs, total)?;
                move_views(root, &named, &runs);
                bytes
            }
        };
        out.bytes.push(bytes);
    }
    Ok(out)
}

/// Whether each buffer view is named by an accessor (as its elements or its sparse indices or
/// values), an image or a Draco primitive (the others are never read).
pub(super) fn named_views(root: &json::Root) -> Vec<bool> {
    let mut named = vec![false; root.buffer_views.len()];
    let accessors = root.accessors.iter().filter_map(|a| a.buffer_view);
    let sparse = (root.accessors.iter().filter_map(|a| a.sparse.as_ref()))
        .flat_map(|s| [s.indices.buffer_view, s.values.buffer_view]);
    let images = root.images.iter().filter_map(|i| i.buffer_view);
    for view in accessors.chain(sparse).chain(images) {
        named[view.value()] = true;
    }
    for view in super::compression::draco_views(root) {
        named[view] = true;
    }
    named
}

/// Checks that `views` (those of one buffer) lie inside its `held` bytes, their ends computed
/// without wrapping.
pub(super) fn check_views(
    path: &Path,
    root: &json::Root,
    views: &[usize],
    held: u64,
) -> Result<(), SceneError> {
    for &v in views {
        let view = &root.buffer_views[v];
        let start = view.byte_offset.map_or(0, |o| o.0);
        match start.checked_add(view.byte_length.0) {
            Some(end) if end <= held => {}
            _ => {
                return Err(error(
                    path,
                    format!("bufferViews[{v}]"),
                    format!(
                        "its {} bytes from byte {start} run past the end of its buffer ({held} \
                         bytes)",
                        view.byte_length.0
                    ),
                ))
            }
        }
    }
    Ok(())
}

/// The bytes of its buffer that `view` covers (once [`check_views`] has checked that they lie in
/// it; before, an end past `u64::MAX` is cut there).
pub(super) fn view_range(view: &json::buffer::View) -> Range<u64> {
    let start = view.byte_offset.map_or(0, |o| o.0);
    start..start.saturating_add(view.byte_length.0)
}

/// The byte ranges of their buffer that `views` (of one buffer) cover, overlapping or touching
/// ones merged, in order.
pub(super) fn view_runs(root: &json::Root, views: &[usize]) -> Vec<Range<u64>> {
    let mut ranges: Vec<Range<u64>> = (views.iter())
        .map(|&v| view_range(&root.buffer_views[v]))
        .collect();
    ranges.sort_by_key(|r| r.start);
    let mut runs: Vec<Range<u64>> = Vec::new();
    for range in ranges {
        match runs.last_mut() {
            Some(last) if range.start <= last.end => last.end = last.end.max(range.end),
            _ => runs.push(range),
        }
    }
    runs
}

/// The `runs` of `file` (`total` bytes), one after another.
pub(super) fn read_runs(
    path: &Path,
    at: &str,
    file: &Path,
    runs: &[Range<u64>],
    total: u64,
) -> Result<Vec<u8>, SceneError> {
    use std::io::{Read, Seek, SeekFrom};
    let failed = |e: std::io::Error| {
        error(
            path,
            at,
            format!("cannot read the buffer file {}: {e}", file.display()),
        )
    };
    let mut bytes = vec![0; total as usize];
    let mut reader = std::fs::File::open(file).map_err(failed)?;
    let mut packed = 0;
    for run in runs {
        let length = (run.end - run.start) as usize;
        reader.seek(SeekFrom::Start(run.start)).map_err(failed)?;
        (reader.read_exact(&mut bytes[packed..packed + length])).map_err(failed)?;
        packed += length;
    }
    Ok(bytes)
}

/// Moves the offset of each of `views` (of one buffer) to where its bytes are once `runs` (those
/// the views cover) are packed one after another.
pub(super) fn move_views(root: &mut json::Root, views: &[usize], runs: &[Range<u64>]) {
    let packed_starts: Vec<u64> = (runs.iter())
        .scan(0, |packed, run| {
            let start = *packed;
            *packed += run.end - run.start;
            Some(start)
        })
        .collect();
    for &v in views {
        let view = &mut root.buffer_views[v];
        let start = view_range(view).start;
        // The last run starting at or before the view's start holds it (runs are disjoint).
        let k = runs.partition_point(|run| run.start <= start) - 1;
        view.byte_offset = Some(json::validation::USize64(
            packed_starts[k] + (start - runs[k].start),
        ));
    }
}

/// The folder that a scene's URIs are relative to, and whether they may name files outside it
/// (`--allow-outside-uris`).
pub(super) struct UriBase<'a> {
    pub(super) folder: &'a Path,
    pub(super) allow_outside: bool,
}

/// Where a buffer's or an image's bytes are: in memory (the GLB chunk, an embedded `data:` URI),
/// or in a file beside the scene.
pub(super) enum Source {
    Bytes(Vec<u8>),
    File(std::path::PathBuf),
}

/// What a buffer's or an image's `uri` names: an embedded base64 `data:` URI (decoded), or a
/// file relative to the scene (percent-decoded, checked to be a regular file and, unless
/// `base.allow_outside`, to stay in the scene's folder: [`outside`]), which becomes one of the
/// run's inputs as `role`.
pub(super) fn uri_source(
    path: &Path,
    at: &str,
    uri: &str,
    base: &UriBase,
    inputs: &mut Vec<InputFile>,
    role: String,
) -> Result<Source, SceneError> {
    if uri.starts_with("data:") {
        let data = (uri.split_once(";base64,").map(|(_, d)| d))
            .ok_or_else(|| error(path, at, "a data URI that is not base64"))?;
        let bytes =
            base64::decode(data).map_err(|e| error(path, at, format!("bad base64: {e}")))?;
        return Ok(Source::Bytes(bytes));
    }
    let decoded =
        urlencoding::decode(uri).map_err(|e| error(path, at, format!("not a valid URI: {e}")))?;
    if let Some(how) = outside(Path::new(decoded.as_ref())).filter(|_| !base.allow_outside) {
        return Err(error(
            path,
            at,
            format!(
                "the {role}'s URI \"{uri}\" {how}, outside the scene's folder; \
                 --allow-outside-uris (or allow_outside_uris = true in the TOML's [gltf]) reads it"
            ),
        ));
    }
    let file = base.folder.join(decoded.as_ref());
    if let Some(problem) = crate::scene::unreadable_input(&file) {
        return Err(error(
            path,
            at,
            format!("the {role}, {}, {problem}", file.display()),
        ));
    }
    inputs.push(InputFile::new(&file, role));
    Ok(Source::File(file))
}

/// How a relative `file` (a decoded URI) leaves the folder it is relative to, if it does: being
/// absolute, or having more `..` components than the folders before them (a lexical check: a
/// symbolic link inside the folder is followed wherever it points).
pub(super) fn outside(file: &Path) -> Option<&'static str> {
    use std::path::Component;
    let mut depth = 0usize;
    for component in file.components() {
        match component {
            Component::Prefix(_) | Component::RootDir => return Some("is an absolute path"),
            Component::ParentDir if depth == 0 => return Some("climbs out with \"..\""),
            Component::ParentDir => depth -= 1,
            Component::Normal(_) => depth += 1,
            Component::CurDir => {}
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uris_leaving_the_folder_are_told_apart_from_those_inside() {
        let cases = [
            ("a.bin", None),
            ("sub/../a.bin", None),
            ("./sub/./a.bin", None),
            ("sub/../../a.bin", Some("climbs out with \"..\"")),
            ("../../../etc/passwd", Some("climbs out with \"..\"")),
            ("/etc/passwd", Some("is an absolute path")),
        ];
        for (uri, expected) in cases {
            assert_eq!(outside(Path::new(uri)), expected, "{uri}");
        }
    }
}
