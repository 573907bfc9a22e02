//! Framebuffers and their output: OpenEXR (`R G B A Z`, 32-bit float) and PNG previews, each written
//! to a temporary file beside the target and renamed into place only when complete.

use anyhow::{Context, Result};
use std::fs;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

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

impl Film {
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

    /// Writes `R, G, B, A, Z` as uncompressed 32-bit float OpenEXR, atomically.
    pub fn write_exr(&self, path: &Path) -> Result<()> {
        use exr::prelude::*;
        let channel =
            |name: &str, data: &Vec<f32>| AnyChannel::new(name, FlatSamples::F32(data.clone()));
        let channels = AnyChannels::sort(SmallVec::from_vec(vec![
            channel("R", &self.r),
            channel("G", &self.g),
            channel("B", &self.b),
            channel("A", &self.a),
            channel("Z", &self.z),
        ]));
        let mut attributes = LayerAttributes::default();
        attributes.software_name = Some(Text::from("quatrace"));
        let layer = Layer::new(
            (self.width as usize, self.height as usize),
            attributes,
            Encoding::UNCOMPRESSED,
            channels,
        );
        write_atomically(path, |tmp| {
            Image::from_layer(layer)
                .write()
                .to_file(tmp)
                .map_err(anyhow::Error::from)
        })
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
        self.write_png_bytes(path, png::ColorType::Rgb, &pixels)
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
        self.write_png_bytes(path, png::ColorType::Grayscale, &pixels)
    }

    fn write_png_bytes(&self, path: &Path, color: png::ColorType, pixels: &[u8]) -> Result<()> {
        write_atomically(path, |tmp| {
            let file = fs::File::create(tmp)?;
            let mut encoder = png::Encoder::new(BufWriter::new(file), self.width, self.height);
            encoder.set_color(color);
            encoder.set_depth(png::BitDepth::Eight);
            let mut writer = encoder.write_header()?;
            writer.write_image_data(pixels)?;
            writer.finish()?;
            Ok(())
        })
    }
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

/// Runs `write` on a temporary file beside `path`, then renames it to `path`; on failure the
/// temporary file is removed and `path` is left as it was.
pub fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = temporary_path(path);
    let result = write(&tmp)
        .and_then(|()| fs::File::open(&tmp)?.sync_all().map_err(Into::into))
        .and_then(|()| fs::rename(&tmp, path).map_err(Into::into));
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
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
