//! Large TOML scenes parsed in pieces: the toml crate builds a document tree of ~45 bytes per byte
//! of text before it deserialises anything, so a scene of 10⁵–10⁶ instances or camera keys, as
//! `[[instance]]` or `[[camera.keyframes]]` tables or as the elements of one inline array
//! (`keyframes = [ {...}, ... ]` in `[camera]`, `instance = [ ... ]`), is split into them and
//! they are parsed a batch at a time (the rest of the file whole), keeping the memory of loading
//! proportional to the file.

use serde::de::DeserializeOwned;
use std::ops::Range;

/// Files smaller than this are parsed whole (their tree is small, and errors come in file order).
pub const SPLIT_ABOVE_BYTES: usize = 1 << 20;

/// The arrays of tables a large file's batches are made of.
pub const BATCHED: [&str; 2] = ["instance", "camera.keyframes"];

/// Tables parsed together.
const BATCH: usize = 4096;

/// Where a document's items of one name are, to be parsed in batches.
#[derive(Debug)]
pub struct Split {
    /// Each item's bytes, in file order: a table from its header to the next header of another
    /// table (its `[name.…]` sub-tables included), or an element of the inline array with the
    /// comma after it.
    pub blocks: Vec<Range<usize>>,
    /// For an inline array, what opens a document of its elements: the table and the key
    /// (`[camera]\nkeyframes = [\n`); `None` for tables.
    inline: Option<String>,
}

/// The document's `[[name]]` tables (`name` dotted, as `camera.keyframes`), or the elements of its
/// inline array `last = [ … ]` in the table `[parent]` (at the root for an undotted name);
/// `None` where the text cannot be split safely at line starts (a quoted header, a `[name]`
/// table, a key that could define `name` another way, a string or bracket left open): then it is
/// parsed whole.
pub fn split(text: &str, name: &str) -> Option<Split> {
    let (parent, last) = name.rsplit_once('.').unwrap_or(("", name));
    let child = format!("{name}.");
    let mut table = String::new(); // the table the current lines belong to ("" for the root)
    let bytes = text.as_bytes();
    let (mut blocks, mut open, mut inline) = (Vec::new(), None, None);
    let (mut i, mut depth) = (0, 0usize);
    let mut line_start = true;
    while i < bytes.len() {
        if line_start && depth == 0 {
            let begin = i;
            let first = begin
                + bytes[begin..]
                    .iter()
                    .take_while(|b| matches!(b, b' ' | b'\t'))
                    .count();
            if bytes.get(first) == Some(&b'[') {
                let end = line_end(bytes, first);
                let (array, header) = header(&text[first..end])?;
                match (header == name, array) {
                    (true, false) => return None,
                    (true, true) => {
                        blocks.extend(open.replace(begin).map(|start| start..begin));
                    }
                    _ if header.starts_with(&child) => {
                        open?;
                    }
                    _ => blocks.extend(open.take().map(|start| start..begin)),
                };
                table = header;
                (i, line_start) = (end, false);
                continue;
            }
            // A key that could also define the items: `last` in their parent table (once: the
            // inline array), or the first part of `name` at the root (a dotted key or an inline
            // table).
            let defines = |key: &str| {
                let rest = &text[first..];
                rest.starts_with(key)
                    && rest
                        .as_bytes()
                        .get(key.len())
                        .is_none_or(|b| matches!(b, b' ' | b'\t' | b'=' | b'.'))
            };
            let root_key = name.split('.').next().unwrap_or(name);
            if table == parent && defines(last) && inline.is_none() {
                inline = Some(first + last.len());
            } else if (table == parent && defines(last)) || (table.is_empty() && defines(root_key))
            {
                return None;
            }
        }
        line_start = false;
        i = match bytes[i] {
            b'\n' => {
                line_start = true;
                i + 1
            }
            b'#' => line_end(bytes, i),
            b'"' | b'\'' => string_end(bytes, i)?,
            b'[' | b'{' => {
                depth += 1;
                i + 1
            }
            b']' | b'}' => {
                depth = depth.checked_sub(1)?;
                i + 1
            }
            _ => i + 1,
        };
    }
    if depth != 0 {
        return None;
    }
    blocks.extend(open.map(|start| start..bytes.len()));
    match inline {
        None => Some(Split {
            blocks,
            inline: None,
        }),
        Some(after_key) if blocks.is_empty() => Some(Split {
            blocks: array_elements(bytes, after_key)?,
            inline: Some(match parent {
                "" => format!("{last} = [\n"),
                _ => format!("[{parent}]\n{last} = [\n"),
            }),
        }),
        Some(_) => None,
    }
}

/// The index of the end of the line `i` is on (its newline, or the end of the text).
fn line_end(bytes: &[u8], i: usize) -> usize {
    (bytes[i..].iter().position(|&b| b == b'\n')).map_or(bytes.len(), |p| i + p)
}

/// The elements of the array that `= [` opens after a key ending at `after_key`, each with the
/// comma after it (the last may have none); `None` if the value is not an array, or an element is
/// missing between two commas (the whole parse will report it).
fn array_elements(bytes: &[u8], after_key: usize) -> Option<Vec<Range<usize>>> {
    let blanks = |i: usize| {
        i + bytes[i..]
            .iter()
            .take_while(|b| matches!(b, b' ' | b'\t'))
            .count()
    };
    let equals = blanks(after_key);
    if bytes.get(equals) != Some(&b'=') {
        return None;
    }
    let open = blanks(equals + 1);
    if bytes.get(open) != Some(&b'[') {
        return None;
    }
    let (mut elements, mut start, mut depth) = (Vec::new(), None, 0usize);
    let (mut i, mut end) = (open + 1, open + 1); // end: just past the last byte of an element
    while i < bytes.len() {
        i = match bytes[i] {
            b' ' | b'\t' | b'\r' | b'\n' => i + 1,
            b'#' => line_end(bytes, i),
            b',' if depth == 0 => {
                elements.push(start.take()?..i + 1);
                i + 1
            }
            b']' if depth == 0 => {
                elements.extend(start.take().map(|s| s..end));
                return Some(elements);
            }
            b => {
                start.get_or_insert(i);
                end = match b {
                    b'"' | b'\'' => string_end(bytes, i)?,
                    b'[' | b'{' => {
                        depth += 1;
                        i + 1
                    }
                    b']' | b'}' => {
                        depth = depth.checked_sub(1)?;
                        i + 1
                    }
                    _ => i + 1,
                };
                end
            }
        };
    }
    None
}

/// A header line `[name]` or `[[name]]` (a comment may follow): whether it is an array of tables,
/// and its dotted name without spaces; `None` for a quoted name (not split).
fn header(line: &str) -> Option<(bool, String)> {
    let array = line.starts_with("[[");
    let inner = line.trim_start_matches('[');
    let name = &inner[..inner.find(']')?];
    if name.contains(['"', '\'']) {
        return None;
    }
    Some((array, name.chars().filter(|c| !c.is_whitespace()).collect()))
}

/// The index just past the string starting at `start` (basic or literal, single- or multi-line),
/// or `None` if it does not end (the whole parse will report it).
fn string_end(bytes: &[u8], start: usize) -> Option<usize> {
    let quote = bytes[start];
    let multi = bytes[start..].starts_with(&[quote; 3]);
    let mut i = start + if multi { 3 } else { 1 };
    while i < bytes.len() {
        match bytes[i] {
            b'\\' if quote == b'"' => i += 2,
            b'\n' if !multi => return None,
            b if b == quote && (!multi || bytes[i..].starts_with(&[quote; 3])) => {
                if !multi {
                    return Some(i + 1);
                }
                // A closing delimiter may be preceded by up to two quotes of the content.
                let run = bytes[i..].iter().take_while(|&&b| b == quote).count();
                return Some(i + run);
            }
            _ => i += 1,
        }
    }
    None
}

/// The text with every block replaced by its newlines only: the rest of the document, each line
/// where it was (so errors there keep their line and column).
pub fn without(text: &str, blocks: &[Range<usize>]) -> String {
    let mut rest = String::with_capacity(text.len());
    let mut at = 0;
    for block in blocks {
        rest.push_str(&text[at..block.start]);
        rest.extend(text[block.clone()].matches('\n').map(|_| '\n'));
        at = block.end;
    }
    rest.push_str(&text[at..]);
    rest
}

/// A TOML error in a batch, at a byte offset of the whole text.
pub struct BatchError {
    pub offset: Option<usize>,
    pub error: toml::de::Error,
}

/// The items of `split`, parsed `BATCH` at a time in order as documents of type `B` (which holds
/// them as the whole file does, e.g. `{ instance: Vec<T> }`), and taken out of each by `items`;
/// each batch's tree is dropped before the next is made. With `sub` (as `instance.keyframes`), an
/// item larger than [`SPLIT_ABOVE_BYTES`] is parsed without the items of `sub` it holds, which come
/// beside it, split ([`nested`]) to be parsed in batches of their own.
pub fn batches<'a, B: DeserializeOwned + 'a, T: 'a>(
    text: &'a str,
    split: &'a Split,
    sub: Option<&'a str>,
    items: fn(B) -> Vec<T>,
) -> impl Iterator<Item = Result<Vec<(T, Option<Split>)>, BatchError>> + 'a {
    split.blocks.chunks(BATCH).map(move |chunk| {
        let mut batch = split.inline.clone().unwrap_or_default();
        let mut starts = Vec::with_capacity(chunk.len());
        let mut inner = Vec::with_capacity(chunk.len());
        for block in chunk {
            let held = sub.and_then(|sub| nested(text, block, sub));
            // The block, but for each item of `sub` it holds, which keeps only its newlines.
            let holes = held.iter().flat_map(|h| h.blocks.iter().cloned());
            let mut at = block.start;
            for hole in holes.chain(std::iter::once(block.end..block.end)) {
                starts.push((batch.len(), at));
                batch.push_str(&text[at..hole.start]);
                batch.extend(text[hole.clone()].matches('\n').map(|_| '\n'));
                at = hole.end;
            }
            if split.inline.is_some() && !batch.ends_with(',') {
                batch.push(',');
            }
            if !batch.ends_with('\n') {
                batch.push('\n');
            }
            inner.push(held);
        }
        if split.inline.is_some() {
            batch.push_str("]\n");
        }
        toml::from_str::<B>(&batch)
            .map(|parsed| items(parsed).into_iter().zip(inner).collect())
            .map_err(|error| BatchError {
                offset: error.span().map(|span| {
                    let k = starts
                        .partition_point(|&(b, _)| b <= span.start)
                        .saturating_sub(1);
                    let (batch_start, text_start) = starts[k];
                    text_start + span.start.saturating_sub(batch_start)
                }),
                error,
            })
    })
}

/// The items of `sub` (dotted, as `instance.keyframes`: the block's `[[instance.keyframes]]`
/// tables or its inline `keyframes = [ … ]`) that `block` of `text` holds, if it is larger than
/// [`SPLIT_ABOVE_BYTES`] and holds any, at their places in `text`.
fn nested(text: &str, block: &Range<usize>, sub: &str) -> Option<Split> {
    if block.len() <= SPLIT_ABOVE_BYTES {
        return None;
    }
    let mut held = split(&text[block.clone()], sub).filter(|h| !h.blocks.is_empty())?;
    for item in &mut held.blocks {
        *item = item.start + block.start..item.end + block.start;
    }
    Some(held)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instance_tables_are_found_with_their_sub_tables() {
        let text = "a = 1\n[camera]\nx = [\n1, 2]\n[[instance]]\nmesh = \"m\"\n\
                    [[instance.keyframes]]\nframe = 0\n[[instance]]\nmesh = \"[[light]]\"\n\
                    [[light]]\ntype = \"point\"\n[[instance]] # last\nmesh = 'm'\n";
        let blocks = split(text, "instance").unwrap().blocks;
        let tables: Vec<&str> = blocks.iter().map(|b| &text[b.clone()]).collect();
        assert_eq!(
            tables,
            [
                "[[instance]]\nmesh = \"m\"\n[[instance.keyframes]]\nframe = 0\n",
                "[[instance]]\nmesh = \"[[light]]\"\n",
                "[[instance]] # last\nmesh = 'm'\n",
            ]
        );
        let rest = without(text, &blocks);
        assert_eq!(rest.lines().count(), text.lines().count());
        assert!(rest.contains("[camera]") && rest.contains("[[light]]"));
        assert!(!rest.contains("instance"));
    }

    #[test]
    fn texts_that_cannot_be_split_safely_are_not() {
        for text in [
            "[instance]\nmesh = \"m\"\n",
            "instance = [{ mesh = \"m\" }]\n[[instance]]\n",
            "instance = [{ mesh = \"m\" }]\ninstance = []\n",
            "instance = [{ mesh = \"m\" },, {}]\n",
            "instance.mesh = \"m\"\n",
            "[\"instance\"]\n",
            "s = \"\"\"\n[[instance]]\n",
            "x = [\n[[instance]]\n",
            "[[instance.keyframes]]\nframe = 1\n",
        ] {
            assert!(split(text, "instance").is_none(), "{text:?}");
        }
        let multi = "s = \"\"\"\n[[instance]]\n\"\"\"\n[[instance]]\nmesh = \"m\"\n";
        assert_eq!(split(multi, "instance").unwrap().blocks.len(), 1);
        for text in [
            "camera = { position = [0, 0, 0] }\n",
            "[camera]\nkeyframes = 3\n",
            "[camera]\nkeyframes = [{ frame = 0 }]\n[[camera.keyframes]]\n",
        ] {
            assert!(split(text, "camera.keyframes").is_none(), "{text:?}");
        }
        let keys = "[camera]\nposition = [0, 0, 1]\n[[camera.keyframes]]\nframe = 0\n[[mesh]]\n";
        let blocks = split(keys, "camera.keyframes").unwrap().blocks;
        assert_eq!(
            &keys[blocks[0].clone()],
            "[[camera.keyframes]]\nframe = 0\n"
        );
    }

    #[test]
    fn an_inline_array_is_split_into_its_elements() {
        let text = "[camera]\nposition = [0, 0, 1]\nkeyframes = [ # the keys\n  \
                    { frame = 0, position = [0, 0, 1] },\n  { frame = 1 } ,\n\n  \
                    { frame = 2, rotation = [0, 0, 0, 1] }\n]\n[[mesh]]\nname = \"]\"\n";
        let keys = split(text, "camera.keyframes").unwrap();
        let elements: Vec<&str> = keys.blocks.iter().map(|b| &text[b.clone()]).collect();
        assert_eq!(
            elements,
            [
                "{ frame = 0, position = [0, 0, 1] },",
                "{ frame = 1 } ,",
                "{ frame = 2, rotation = [0, 0, 0, 1] }"
            ]
        );
        assert_eq!(keys.inline.as_deref(), Some("[camera]\nkeyframes = [\n"));
        let rest = without(text, &keys.blocks);
        assert!(rest.contains("keyframes = [ # the keys\n") && rest.contains("[[mesh]]"));
        assert!(!rest.contains("frame ="), "{rest}");
        let instances = split(
            "instance = [\n{ mesh = \"a\" }, { mesh = \"b\" },\n]\n",
            "instance",
        );
        assert_eq!(instances.unwrap().blocks.len(), 2);
        assert!(split("[camera]\nkeyframes = []\n", "camera.keyframes")
            .unwrap()
            .blocks
            .is_empty());
    }

    proptest::proptest! {
        /// Any text, however broken: no panic, and the tables found are in order, inside the text,
        /// each starting at a line with its header and leaving the rest's lines in place.
        #[test]
        fn splitting_any_text_is_safe(
            pieces in proptest::collection::vec(proptest::sample::select(vec![
                "[[instance]]", "[[instance.keyframes]]", "[instance]", "[camera]",
                "[[camera.keyframes]]", "[[mesh]]", "\n", " ", "\"", "'", "\"\"\"", "'''", "\\",
                "#", "[", "]", "{", "}", "=", ",", "instance", "keyframes", "x", "é",
            ]), 0..60)
        ) {
            let text: String = pieces.concat();
            for name in BATCHED {
                if let Some(Split { blocks, inline }) = split(&text, name) {
                    let mut end = 0;
                    for block in &blocks {
                        proptest::prop_assert!(end <= block.start && block.end <= text.len());
                        let item = text[block.start..].trim_start();
                        let table = inline.is_none();
                        proptest::prop_assert!(!table || item.starts_with("[["));
                        end = block.end;
                    }
                    let rest = without(&text, &blocks);
                    proptest::prop_assert_eq!(rest.matches('\n').count(), text.matches('\n').count());
                }
            }
        }
    }

    #[test]
    fn batch_errors_are_located_in_the_whole_text() {
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        struct Table {
            mesh: String,
        }
        #[derive(serde::Deserialize)]
        struct Batch {
            instance: Vec<Table>,
        }
        for text in [
            "[[instance]]\nmesh = \"a\"\n[[instance]]\nmesh = 3\n",
            "instance = [\n  { mesh = \"a\" },\n  { mesh = 3 }\n]\n",
        ] {
            let items = split(text, "instance").unwrap();
            let mut parsed = batches(text, &items, None, |b: Batch| b.instance);
            let error = parsed.next().unwrap().unwrap_err();
            let offset = error.offset.unwrap();
            assert_eq!(&text[offset..offset + 1], "3", "{text}");
        }
    }
}
