//! Framebuffers and their output: OpenEXR (`R G B A Z`, 32-bit float) and PNG previews, each written
//! to a temporary file beside the target and renamed into place only when complete.

use anyhow::{Context, Result};
use std::fs;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

/// A rendered image: linear colour, coverage and planar depth per pixel, row-major from the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Film {
    pub width: u32,
    pub height: u32,
    pub r: Vec<f32>,
    pub g: Vec<f32>,
    pub b: Vec<f32>,
    /// Coverage: 1 where a surface was hit, 0 where the ray missed.
    pub a: Vec<f32>,
    /// Planar view depth `d = t/sinθ`; `+inf` where the ray missed.
    pub z: Vec<f32>,
}

/// One pixel's values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub rgb: [f32; 3],
    pub alpha: f32,
    pub depth: f32,
}

impl Sample {
    /// What a pixel holds when its ray hits nothing.
    pub const MISS: Sample = Sample {
        rgb: [0.0; 3],
        alpha: 0.0,
        depth: f32::INFINITY,
    };
}

/// Side of the square tiles that images are rendered in, in parallel.
pub const TILE: u32 = 32;

/// A rectangle of pixels `[x0, x1) × [y0, y1)`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Tile {
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
}

impl Tile {
    /// The pixels of the tile, row by row.
    pub fn pixels(self) -> impl Iterator<Item = (u32, u32)> {
        (self.y0..self.y1).flat_map(move |j| (self.x0..self.x1).map(move |i| (i, j)))
    }

    /// Number of pixels.
    pub fn len(self) -> usize {
        ((self.x1 - self.x0) * (self.y1 - self.y0)) as usize
    }
}

/// The tiles covering a `width × height` image, row-major.
pub fn tiles(width: u32, height: u32) -> Vec<Tile> {
    (0..height.div_ceil(TILE))
        .flat_map(|ty| {
            (0..width.div_ceil(TILE)).map(move |tx| Tile {
                x0: tx * TILE,
                y0: ty * TILE,
                x1: ((tx + 1) * TILE).min(width),
                y1: ((ty + 1) * TILE).min(height),
            })
        })
        .collect()
}

impl Film {
    /// Renders tile by tile in parallel: `render_tile` returns a tile's pixels row by row. The
    /// result does not depend on the thread count. `progress` advances once per tile.
    pub fn from_tiles(
        width: u32,
        height: u32,
        progress: &indicatif::ProgressBar,
        render_tile: impl Fn(Tile) -> Vec<Sample> + Sync,
    ) -> Self {
        use rayon::prelude::*;
        let tiles = tiles(width, height);
        progress.set_length(tiles.len() as u64);
        let pixels = width as usize * height as usize;
        let mut film = Self {
            width,
            height,
            r: vec![0.0; pixels],
            g: vec![0.0; pixels],
            b: vec![0.0; pixels],
            a: vec![0.0; pixels],
            z: vec![0.0; pixels],
        };
        // Bands (rows of tiles) own disjoint slices of the channels; the tiles of a band are
        // rendered in parallel too, each into a small buffer that is then copied into its band.
        let tiles_across = width.div_ceil(TILE) as usize;
        let band = TILE as usize * width as usize;
        let Film { r, g, b, a, z, .. } = &mut film;
        let bands = r.par_chunks_mut(band).zip(g.par_chunks_mut(band)).zip(
            b.par_chunks_mut(band)
                .zip(a.par_chunks_mut(band))
                .zip(z.par_chunks_mut(band)),
        );
        bands.zip(tiles.par_chunks(tiles_across)).for_each(
            |(((r, g), ((b, a), z)), band_tiles)| {
                let rendered: Vec<Vec<Sample>> = band_tiles
                    .par_iter()
                    .map(|&tile| {
                        let samples = render_tile(tile);
                        debug_assert_eq!(samples.len(), tile.len());
                        progress.inc(1);
                        samples
                    })
                    .collect();
                let y0 = band_tiles[0].y0;
                for (tile, samples) in band_tiles.iter().zip(rendered) {
                    for ((i, j), sample) in tile.pixels().zip(samples) {
                        let k = (j - y0) as usize * width as usize + i as usize;
                        [r[k], g[k], b[k]] = sample.rgb;
                        a[k] = sample.alpha;
                        z[k] = sample.depth;
                    }
                }
            },
        );
        film
    }

    /// A film of the given size from its pixels in row-major order.
    pub fn from_samples(width: u32, height: u32, samples: &[Sample]) -> Self {
        let channel = |f: fn(&Sample) -> f32| samples.iter().map(f).collect::<Vec<f32>>();
        Self {
            width,
            height,
            r: channel(|s| s.rgb[0]),
            g: channel(|s| s.rgb[1]),
            b: channel(|s| s.rgb[2]),
            a: channel(|s| s.alpha),
            z: channel(|s| s.depth),
        }
    }

    /// Number of pixels whose ray hit a surface.
    pub fn covered_pixels(&self) -> usize {
        self.a.iter().filter(|&&a| a > 0.0).count()
    }

    /// Writes `R, G, B, A, Z` as uncompressed 32-bit float OpenEXR, atomically; the channels move
    /// into the encoder without a copy.
    pub fn write_exr(self, path: &Path) -> Result<()> {
        write_exr_channels(
            path,
            self.width,
            self.height,
            vec![
                ("R", self.r),
                ("G", self.g),
                ("B", self.b),
                ("A", self.a),
                ("Z", self.z),
            ],
        )
    }

    /// Writes a tone-mapped sRGB preview, composited over a dark background, atomically.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        let background = [0.05f32, 0.055, 0.07];
        let pixels = (0..self.r.len())
            .flat_map(|i| {
                let a = self.a[i];
                [self.r[i], self.g[i], self.b[i]]
                    .into_iter()
                    .zip(background)
                    .map(move |(c, bg)| srgb8(c * a + bg * (1.0 - a)))
            })
            .collect::<Vec<u8>>();
        write_rgb_png(path, self.width, self.height, &pixels)
    }

    /// Writes a depth visualisation: near surfaces bright, far ones dark, misses black.
    pub fn write_depth_png(&self, path: &Path) -> Result<()> {
        let finite = self.z.iter().copied().filter(|z| z.is_finite());
        let (near, far) = finite.fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), z| {
            (lo.min(z), hi.max(z))
        });
        let span = (far - near).max(f32::MIN_POSITIVE);
        let pixels = self
            .z
            .iter()
            .map(|&z| {
                if z.is_finite() {
                    (255.0 * (1.0 - 0.85 * (z - near) / span)).round() as u8
                } else {
                    0
                }
            })
            .collect::<Vec<u8>>();
        write_png(
            path,
            self.width,
            self.height,
            png::ColorType::Grayscale,
            &pixels,
        )
    }
}

/// Writes named 32-bit float channels (each `width × height`, row-major) as one uncompressed
/// scanline OpenEXR layer, atomically.
pub fn write_exr_channels(
    path: &Path,
    width: u32,
    height: u32,
    channels: Vec<(&str, Vec<f32>)>,
) -> Result<()> {
    use exr::prelude::*;
    let list = channels
        .into_iter()
        .map(|(name, data)| AnyChannel::new(name, FlatSamples::F32(data)))
        .collect::<Vec<_>>();
    let mut attributes = LayerAttributes::default();
    attributes.software_name = Some(Text::from("quatrace"));
    let layer = Layer::new(
        (width as usize, height as usize),
        attributes,
        Encoding::UNCOMPRESSED,
        AnyChannels::sort(SmallVec::from_vec(list)),
    );
    write_atomically(path, |tmp| {
        Image::from_layer(layer)
            .write()
            .to_file(tmp)
            .map_err(|e| match e {
                // Its message already is the I/O error's, which it also gives as its source.
                exr::error::Error::Io(io) => io.into(),
                other => other.into(),
            })
    })
}

/// Writes 8-bit RGB pixels as PNG, atomically.
pub fn write_rgb_png(path: &Path, width: u32, height: u32, pixels: &[u8]) -> Result<()> {
    write_png(path, width, height, png::ColorType::Rgb, pixels)
}

fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    color: png::ColorType,
    pixels: &[u8],
) -> Result<()> {
    write_atomically(path, |tmp| {
        let file = fs::File::create(tmp)?;
        let mut encoder = png::Encoder::new(BufWriter::new(file), width, height);
        encoder.set_color(color);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(pixels)?;
        writer.finish()?;
        Ok(())
    })
}

/// Linear value to an 8-bit sRGB code.
fn srgb8(linear: f32) -> u8 {
    let c = linear.clamp(0.0, 1.0);
    let encoded = if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (encoded * 255.0).round() as u8
}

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

/// Runs `write` on a temporary file beside `path`, then renames it to `path`; on failure the
/// temporary file is removed and `path` is left as it was. The temporary file is registered for
/// [`discard_unfinished_outputs`] until it is renamed or removed.
pub fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = temporary_path(path);
    unfinished().push(tmp.clone());
    let written = write(&tmp).and_then(|()| Ok(fs::File::open(&tmp)?.sync_all()?));
    // The rename (or the removal) happens under the registry's lock, so an interrupt sees the
    // temporary file either still registered or already in place.
    let mut files = unfinished();
    files.retain(|f| f != &tmp);
    let result = written.and_then(|()| Ok(fs::rename(&tmp, path)?));
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    drop(files);
    result.with_context(|| format!("cannot write {}", path.display()))
}

/// `dir/.name.PID.tmp` beside the target.
fn temporary_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or("output".into(), |n| n.to_string_lossy().into_owned());
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_write_leaves_previous_file_intact() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.exr");
        fs::write(&target, b"previous").unwrap();
        let err = write_atomically(&target, |tmp| {
            fs::write(tmp, b"half")?;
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
    fn srgb_endpoints() {
        assert_eq!(srgb8(0.0), 0);
        assert_eq!(srgb8(1.0), 255);
        assert_eq!(srgb8(0.18), 118);
    }
}
