//! Render farms: windows of an image rendered as independent parts (`--crop`, `--tile`), the
//! identity every part's header records, the bit-exact merge of parts ([`merge`]) and Slurm job
//! arrays ([`slurm`]).

pub mod merge;
pub mod slurm;

use crate::film::Tile;
use crate::scene::Scene;
use anyhow::{Context, Result};
use std::io::Read;

/// `--crop X0,Y0,X1,Y1`: a half-open pixel window (checked against the image once it is known).
pub fn parse_crop(text: &str) -> Result<Tile, String> {
    let numbers: Vec<Option<u32>> = text.split(',').map(|s| s.trim().parse().ok()).collect();
    match numbers[..] {
        [Some(x0), Some(y0), Some(x1), Some(y1)] if x0 < x1 && y0 < y1 => {
            Ok(Tile { x0, y0, x1, y1 })
        }
        [Some(_), Some(_), Some(_), Some(_)] => Err(format!(
            "'{text}' is empty: X0 < X1 and Y0 < Y1 are needed (the window is [X0, X1) × [Y0, Y1))"
        )),
        _ => Err(format!(
            "'{text}' is not a pixel window X0,Y0,X1,Y1 of four whole numbers ≥ 0"
        )),
    }
}

/// `--tile K/N`: the `K`-th (from 0, top first) of `N` near-equal horizontal bands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Band {
    /// Which band, from 0 at the top.
    pub index: u32,
    /// How many bands the image is cut into.
    pub count: u32,
}

impl Band {
    /// Parses `K/N` with `0 ≤ K < N`.
    pub fn parse(text: &str) -> Result<Band, String> {
        let parse = |s: &str| s.trim().parse::<u32>().ok();
        match text.split_once('/').map(|(k, n)| (parse(k), parse(n))) {
            Some((Some(_), Some(0))) => Err(format!("'{text}': N must be at least 1")),
            Some((Some(index), Some(count))) if index < count => Ok(Band { index, count }),
            Some((Some(_), Some(count))) => Err(format!(
                "'{text}': K counts the bands from 0, so it must be below N ({count})"
            )),
            _ => Err(format!(
                "'{text}' is not K/N (the K-th of N bands, like 0/4)"
            )),
        }
    }

    /// Its rows of a `width × height` image: `[⌊K·H/N⌋, ⌊(K+1)·H/N⌋)`, so that the bands differ by
    /// at most one row and cover the image; `None` when `N` exceeds the height (a band would be
    /// empty).
    pub fn window(self, width: u32, height: u32) -> Option<Tile> {
        let row = |k: u32| (u64::from(k) * u64::from(height) / u64::from(self.count)) as u32;
        (self.count <= height).then(|| Tile {
            x0: 0,
            y0: row(self.index),
            x1: width,
            y1: row(self.index + 1),
        })
    }
}

/// Checks that `window` lies inside a `width × height` image.
pub fn check_window(window: Tile, width: u32, height: u32) -> Result<(), String> {
    if Tile::full(width, height).contains(window) {
        Ok(())
    } else {
        Err(format!(
            "{window} is not inside the {width}×{height} image (X1 ≤ {width}, Y1 ≤ {height})"
        ))
    }
}

/// What decides an image's pixels, hashed (BLAKE3): the program's version, the bytes of the scene
/// and of every file it read, and the options that change pixels. Parts with the same hash are
/// windows of one image; `--bvh`, `--threads` and the output names are not in it (they change no
/// pixel).
pub struct ImageIdentity {
    inputs: blake3::Hasher,
}

impl ImageIdentity {
    /// Hashes the scene's files, read again: what is hashed is what is on disk now, which is what
    /// a farm's other tasks read. (Inputs that are not regular files, refused or skipped by the
    /// loader, count by their role only; `builtin` is the built-in default scene, hashed by its
    /// text.)
    pub fn of_inputs(scene: &Scene, builtin: bool) -> Result<Self> {
        let mut inputs = blake3::Hasher::new();
        inputs.update(concat!("quatrace ", env!("CARGO_PKG_VERSION"), "\n").as_bytes());
        if builtin {
            inputs.update(crate::scene::DEFAULT_SCENE.as_bytes());
            return Ok(Self { inputs });
        }
        if scene.inputs.first().is_some_and(|i| is_gltf(&i.path)) {
            hash_content(&mut inputs, scene);
            return Ok(Self { inputs });
        }
        for input in &scene.inputs {
            inputs.update(format!("{}\n", input.role).as_bytes());
            if !std::fs::metadata(&input.path).is_ok_and(|m| m.is_file()) {
                continue;
            }
            let cannot_read = || format!("{}: cannot read {}", input.path.display(), input.role);
            let mut bytes = Vec::new();
            std::fs::File::open(&input.path)
                .and_then(|mut file| file.read_to_end(&mut bytes))
                .with_context(cannot_read)?;
            inputs.update(format!("{} bytes\n", bytes.len()).as_bytes());
            inputs.update(&bytes);
        }
        Ok(Self { inputs })
    }

    /// The hash of the image these inputs make with `settings` (a canonical text of the options
    /// that change pixels, the pose's frame among them), as 64 hex digits.
    pub fn image_hash(&self, settings: &str) -> String {
        let mut hasher = self.inputs.clone();
        hasher.update(settings.as_bytes());
        hasher.finalize().to_hex().to_string()
    }
}

fn is_gltf(path: &std::path::Path) -> bool {
    let extension = path.extension().map(|e| e.to_ascii_lowercase());
    extension.is_some_and(|e| e == "gltf" || e == "glb")
}

/// A glTF scene is hashed by what was read from it (its meshes, textures and placements), not by its
/// files' bytes: the same scene as `.gltf` + `.bin` and as `.glb` is one image.
fn hash_content(hasher: &mut blake3::Hasher, scene: &Scene) {
    let mut floats = |values: &mut dyn Iterator<Item = f32>| {
        for v in values {
            hasher.update(&v.to_bits().to_le_bytes());
        }
    };
    // Each image's texels once (glTF meshes share their file's textures), and for each use its
    // index in the order first met.
    let mut images: Vec<*const glam::Vec3> = Vec::new();
    for mesh in &scene.meshes {
        floats(&mut mesh.positions.iter().flat_map(|p| p.to_array()));
        floats(&mut mesh.triangles.iter().flatten().map(|&i| f32::from_bits(i)));
        floats(&mut mesh.triangle_colors.iter().flat_map(|c| c.to_array()));
        let normals = mesh.surface.corner_normals.iter().flatten();
        floats(&mut normals.flat_map(|n| n.to_array()));
        let uvs = mesh.surface.corner_uvs.iter().flatten();
        floats(&mut uvs.flat_map(|uv| uv.to_array()));
        let textures = mesh.surface.materials.iter();
        for texture in textures.filter_map(|m| m.diffuse_texture.as_deref()) {
            let texels = texture.texels();
            let index = match images.iter().position(|&p| p == texels.as_ptr()) {
                Some(index) => index,
                None => {
                    images.push(texels.as_ptr());
                    floats(&mut texels.iter().flat_map(|t| t.to_array()));
                    images.len() - 1
                }
            };
            floats(&mut std::iter::once(f32::from_bits(index as u32)));
        }
    }
    for mesh in &scene.meshes {
        let surface = &mesh.surface;
        let materials = format!("{:?} {:?}\n", surface.materials, surface.triangle_materials);
        hasher.update(materials.as_bytes());
    }
    hasher.update(format!("{:?}\n", scene.lighting).as_bytes());
    for instance in &scene.instances {
        let placement = format!(
            "{} {:?} {:?} {}\n",
            instance.mesh, instance.transform, instance.color, instance.reflectance
        );
        hasher.update(placement.as_bytes());
    }
}

/// The image hash and window recorded by [`crate::film::part_lines`] in a `quatrace.camera` text.
pub fn parse_part_lines(text: &str) -> Option<(String, Tile)> {
    let hash = header_string(text, "image_hash")?;
    let window = header_value(text, "window")?
        .strip_prefix('[')?
        .strip_suffix(']')?;
    let window = parse_crop(&window.replace(' ', "")).ok()?;
    Some((hash.to_string(), window))
}

/// The value of the `key = value` line of a `quatrace.camera` text.
fn header_value<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    text.lines()
        .find_map(|line| line.strip_prefix(key)?.strip_prefix(" = "))
}

/// The quoted string of the `key = "…"` line of a `quatrace.camera` text.
fn header_string<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    header_value(text, key)?
        .strip_prefix('"')?
        .strip_suffix('"')
}

/// The pixel checksum recorded by [`crate::film::pixel_checksum`] in a `quatrace.camera` text.
pub fn recorded_pixel_checksum(text: &str) -> Option<&str> {
    header_string(text, crate::film::PIXEL_CHECKSUM_KEY)
}

/// The `quatrace.camera` text with its window line set to `window`.
pub fn with_window(text: &str, window: Tile) -> String {
    text.lines()
        .map(|line| {
            if line.starts_with("window = ") {
                format!(
                    "window = [{}, {}, {}, {}]\n",
                    window.x0, window.y0, window.x1, window.y1
                )
            } else {
                format!("{line}\n")
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::film::part_lines;

    #[test]
    fn bands_cover_the_image_and_differ_by_at_most_a_row() {
        for height in [1, 7, 100, 1080] {
            for count in 1..=height.min(13) {
                let bands: Vec<Tile> = (0..count)
                    .map(|index| Band { index, count }.window(64, height).unwrap())
                    .collect();
                assert_eq!(bands[0].y0, 0);
                assert_eq!(bands[count as usize - 1].y1, height);
                for pair in bands.windows(2) {
                    assert_eq!(pair[0].y1, pair[1].y0);
                }
                let rows: Vec<u32> = bands.iter().map(|b| b.height()).collect();
                let (lo, hi) = (rows.iter().min().unwrap(), rows.iter().max().unwrap());
                assert!(
                    *lo >= 1 && hi - lo <= 1,
                    "{height} rows in {count}: {rows:?}"
                );
            }
        }
        assert_eq!(Band { index: 0, count: 5 }.window(8, 4), None);
    }

    #[test]
    fn band_and_crop_syntax() {
        assert_eq!(Band::parse("3/4"), Ok(Band { index: 3, count: 4 }));
        for bad in ["4/4", "0/0", "1", "a/b", "-1/4", "1/4/5"] {
            assert!(Band::parse(bad).is_err(), "{bad}");
        }
        assert_eq!(
            parse_crop("1,2,30,40"),
            Ok(Tile {
                x0: 1,
                y0: 2,
                x1: 30,
                y1: 40
            })
        );
        for bad in ["1,2,1,40", "1,2,30", "1,2,30,40,5", "-1,0,4,4", "a,b,c,d"] {
            assert!(parse_crop(bad).is_err(), "{bad}");
        }
        assert!(check_window(
            Tile {
                x0: 0,
                y0: 0,
                x1: 65,
                y1: 4
            },
            64,
            48
        )
        .is_err());
        assert!(check_window(
            Tile {
                x0: 0,
                y0: 0,
                x1: 64,
                y1: 48
            },
            64,
            48
        )
        .is_ok());
    }

    #[test]
    fn part_lines_read_back_and_move() {
        let window = Tile {
            x0: 3,
            y0: 4,
            x1: 50,
            y1: 60,
        };
        let text = format!("width = 64\n{}", part_lines("ab12", window));
        assert_eq!(parse_part_lines(&text), Some(("ab12".into(), window)));
        let full = Tile::full(64, 64);
        assert_eq!(
            parse_part_lines(&with_window(&text, full)),
            Some(("ab12".into(), full))
        );
        assert_eq!(parse_part_lines("width = 64\n"), None);
    }
}
