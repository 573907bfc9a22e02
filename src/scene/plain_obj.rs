//! A parallel reader for plain OBJ files — only positions (`v x y z`) and faces of plain vertex
//! numbers (`f 1 2 3 …`, relative ones included), besides comments and ignored keywords — that
//! gives exactly the mesh tobj gives (fan triangulation, vertices renumbered in order of first use,
//! positions parsed as `f64`).
//! Anything else (texture coordinates, normals, groups, materials, `v` with w or colours, `/` in a
//! face, a malformed or out-of-range number) returns `None`, and tobj reads the file instead, with
//! its own diagnostics. Large scanned or exported meshes are mostly plain; tobj reads them on one
//! thread.

use glam::DVec3;
use rayon::prelude::*;
use std::str::FromStr;

/// A face corner as read, in 8 bytes (10⁷ faces are 240 MB of corners, not 480): an absolute
/// vertex index, or one `k` vertices after the chunk's first (negative: before it), resolved once
/// every chunk's vertex count is known. Bit 0 tells which; the rest is the number.
#[derive(Clone, Copy)]
struct Corner(i64);

impl Corner {
    fn absolute(index: usize) -> Self {
        Self((index as i64) << 1)
    }

    fn from_chunk_start(k: isize) -> Self {
        Self(((k as i64) << 1) | 1)
    }

    /// The vertex index in a file of `total` vertices, for a chunk whose first vertex is `start`.
    fn resolve(self, start: usize, total: usize) -> Option<u32> {
        let value = self.0 >> 1;
        let index = if self.0 & 1 == 1 {
            start as i64 + value
        } else {
            value
        };
        (index >= 0 && (index as usize) < total).then_some(index as u32)
    }
}

/// What one chunk of lines holds.
#[derive(Default)]
struct Chunk {
    positions: Vec<DVec3>,
    triangles: Vec<[Corner; 3]>,
}

/// The positions as parsed (in order of first use) and triangles of a plain OBJ, or `None` if the
/// file is not plain or has an error (then tobj, which reports errors, reads it).
pub fn read(bytes: &[u8]) -> Option<(Vec<DVec3>, Vec<[u32; 3]>)> {
    let chunks: Vec<Chunk> = line_chunks(bytes, 1 << 20)
        .par_iter()
        .map(|lines| parse_chunk(std::str::from_utf8(lines).ok()?))
        .collect::<Option<_>>()?;
    let mut starts = Vec::with_capacity(chunks.len());
    let mut total = 0usize;
    for chunk in &chunks {
        starts.push(total);
        total += chunk.positions.len();
    }
    if total > u32::MAX as usize {
        return None;
    }
    // Resolved straight into one array (no per-chunk copies to concatenate).
    let mut triangles = vec![[0u32; 3]; chunks.iter().map(|c| c.triangles.len()).sum()];
    let mut pieces = Vec::with_capacity(chunks.len());
    let mut rest = &mut triangles[..];
    for chunk in &chunks {
        let (piece, tail) = rest.split_at_mut(chunk.triangles.len());
        pieces.push(piece);
        rest = tail;
    }
    let resolved = pieces
        .into_par_iter()
        .zip(chunks.par_iter().zip(&starts))
        .all(|(out, (chunk, &start))| {
            chunk.triangles.iter().zip(out).all(|(corners, slot)| {
                let [a, b, c] = corners.map(|v| v.resolve(start, total));
                match (a, b, c) {
                    (Some(a), Some(b), Some(c)) => {
                        *slot = [a, b, c];
                        true
                    }
                    _ => false,
                }
            })
        });
    if !resolved || triangles.is_empty() {
        return None;
    }
    // Each chunk's positions, its corners dropped (no file-sized copy of the positions is made).
    let positions: Vec<Vec<DVec3>> = chunks.into_iter().map(|c| c.positions).collect();
    let positions = renumber_by_first_use(&positions, &starts, &mut triangles);
    Some((positions, triangles))
}

/// Splits the file into pieces of about `size` bytes that end at line ends.
fn line_chunks(bytes: &[u8], size: usize) -> Vec<&[u8]> {
    let mut chunks = Vec::new();
    let mut rest = bytes;
    while !rest.is_empty() {
        let end = if rest.len() <= size {
            rest.len()
        } else {
            rest[size..]
                .iter()
                .position(|&b| b == b'\n')
                .map_or(rest.len(), |p| size + p + 1)
        };
        let (chunk, tail) = rest.split_at(end);
        chunks.push(chunk);
        rest = tail;
    }
    chunks
}

/// Parses the lines of one chunk the way tobj does (`split_whitespace`, `f64`/`isize` from_str);
/// `None` on anything outside the plain subset. On ASCII text without vertical tabs, Unicode and
/// ASCII whitespace are the same characters, so the cheaper ASCII split is used.
fn parse_chunk(text: &str) -> Option<Chunk> {
    if text.is_ascii() && !text.as_bytes().contains(&0x0b) {
        parse_lines(text, str::split_ascii_whitespace)
    } else {
        parse_lines(text, str::split_whitespace)
    }
}

fn parse_lines<'a, W: Iterator<Item = &'a str>>(
    text: &'a str,
    split: impl Fn(&'a str) -> W,
) -> Option<Chunk> {
    // A line `v 0 0 0` takes at least 8 bytes, and so does a triangle `f 1 2 3` (polygons can have
    // more triangles per byte; then the vector grows). Unwritten capacity costs no memory.
    let mut chunk = Chunk {
        positions: Vec::with_capacity(text.len() / 8),
        triangles: Vec::with_capacity(text.len() / 8),
    };
    let mut corners = Vec::new();
    for line in text.lines() {
        let mut words = split(line);
        match words.next() {
            Some("v") => {
                let mut xyz = [0f64; 3];
                for value in &mut xyz {
                    *value = f64::from_str(words.next()?).ok()?;
                }
                if words.next().is_some() {
                    return None;
                }
                chunk.positions.push(DVec3::from_array(xyz));
            }
            Some("f") => {
                corners.clear();
                for word in words {
                    let x = isize::from_str(word).ok()?;
                    corners.push(match x {
                        0 => return None,
                        x if x > 0 => Corner::absolute(x as usize - 1),
                        x => Corner::from_chunk_start(chunk.positions.len() as isize + x),
                    });
                }
                if corners.len() < 3 {
                    return None;
                }
                // tobj's fan: (a, b, c), (a, c, d), …
                for pair in corners[1..].windows(2) {
                    chunk.triangles.push([corners[0], pair[0], pair[1]]);
                }
            }
            Some("vt" | "vn" | "l" | "o" | "g" | "mtllib" | "usemtl") => return None,
            _ => {}
        }
    }
    Some(chunk)
}

/// tobj's numbering, in place: each vertex gets the next index where a triangle first uses it.
/// Returns the positions in that order, from each chunk's `positions` (chunk `c`'s first vertex
/// being vertex `starts[c]`).
fn renumber_by_first_use(
    positions: &[Vec<DVec3>],
    starts: &[usize],
    triangles: &mut [[u32; 3]],
) -> Vec<DVec3> {
    let total = positions.iter().map(Vec::len).sum();
    let mut new_index = vec![u32::MAX; total];
    let mut used = Vec::new();
    for v in triangles.iter_mut().flatten() {
        let old = *v as usize;
        if new_index[old] == u32::MAX {
            new_index[old] = used.len() as u32;
            let chunk = starts.partition_point(|&start| start <= old) - 1;
            used.push(positions[chunk][old - starts[chunk]]);
        }
        *v = new_index[old];
    }
    used
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    /// tobj's positions and triangles of an OBJ text, as our loader merges them.
    fn tobj_mesh(text: &str) -> (Vec<DVec3>, Vec<[u32; 3]>) {
        let mut file = tempfile::NamedTempFile::new().unwrap();
        file.write_all(text.as_bytes()).unwrap();
        let (models, _) = tobj::load_obj(file.path(), &super::super::obj::LOAD_OPTIONS).unwrap();
        assert_eq!(models.len(), 1);
        let mesh = &models[0].mesh;
        let positions = mesh.positions.chunks(3).map(DVec3::from_slice).collect();
        let triangles = mesh.indices.chunks(3).map(|t| [t[0], t[1], t[2]]).collect();
        (positions, triangles)
    }

    /// On plain files (split across chunks, with relative indices, polygons, forward references,
    /// unused vertices, comments and CRLF) the result is tobj's, exactly.
    #[test]
    fn plain_files_read_as_tobj_reads_them() {
        let mut text = String::from("# a comment\r\ns 1\n");
        for i in 0..3000 {
            let x = i as f32 * 0.37;
            text += &format!("v {x} {} -{}e-3\r\n", x.sin(), i % 17);
            if i % 3 == 2 {
                text += "f -1 -2 -3\n";
            }
            if i % 7 == 6 {
                text += &format!("f {} {} {} {} {}\n", i - 4, i - 2, i + 1, i + 3, i - 5);
            }
        }
        text += "f 1 2999 3000\nv 5 5 5\n";
        let chunked: Vec<Chunk> = line_chunks(text.as_bytes(), 997)
            .iter()
            .map(|c| parse_chunk(std::str::from_utf8(c).unwrap()).unwrap())
            .collect();
        assert!(chunked.len() > 50, "the text must span many chunks");
        assert_eq!(read(text.as_bytes()), Some(tobj_mesh(&text)));
        // Unicode text takes the other splitter; a vertical tab separates words for tobj too.
        let unicode = text + "# café\nv 1\u{0b}2 3\nf 1 -1 2\n";
        assert_eq!(read(unicode.as_bytes()), Some(tobj_mesh(&unicode)));
    }

    /// Files outside the plain subset, or with errors, are left to tobj.
    #[test]
    fn other_files_are_left_to_tobj() {
        for text in [
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2/1 3/1\n",
            "o thing\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
            "mtllib a.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
            "v 0 0 0 2\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
            "v 0 0 x\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -4 1 2\n",
            "v 0 0 0\nv 1 0 0\nf 1 2\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\n",
            "",
        ] {
            assert_eq!(read(text.as_bytes()), None, "{text:?}");
        }
        assert_eq!(read(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n\xff\n"), None);
    }
}
