//! Comparing the two paths: the ray tracer (inverse sandwich, `Z = t/sinθ`) against the rasterizer
//! (forward sandwich, `Z = m/sinθ`), pixel by pixel — the project's proof of correctness.

use crate::film::{write_exr_channels, Compression, Film};
use anyhow::Result;
use exr::prelude::{FlatSamples, LayerAttributes};
use std::path::Path;

/// Default bound on the relative depth error over pixels both paths cover.
pub const DEFAULT_REL_TOL: f64 = 1e-5;
/// Default bound on the fraction of the image covered by only one path.
pub const DEFAULT_COVERAGE_TOL: f64 = 1e-4;

/// What the comparison found.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Comparison {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Pixels both paths cover.
    pub both: usize,
    /// Pixels only the ray tracer covers.
    pub ray_only: usize,
    /// Pixels only the rasterizer covers.
    pub raster_only: usize,
    /// `(ray_only + raster_only) / (width · height)`.
    pub mismatch_fraction: f64,
    /// `|Z_ray − Z_raster|`, largest over pixels both cover.
    pub max_abs_error: f64,
    /// `|Z_ray − Z_raster|`, mean over pixels both cover.
    pub mean_abs_error: f64,
    /// `|Z_ray − Z_raster| / max(|Z_ray|, |Z_raster|)`, over pixels both cover.
    pub max_rel_error: f64,
    /// The relative error's mean over pixels both cover.
    pub mean_rel_error: f64,
    /// `[i, j]` of the largest relative error, if any pixel is covered by both.
    pub worst_pixel: Option<[u32; 2]>,
}

/// What `depth-check --json` writes: the comparison, the tolerances and the verdict.
#[derive(Debug, serde::Serialize)]
pub struct CheckReport<'a> {
    #[serde(flatten)]
    /// The figures.
    pub comparison: &'a Comparison,
    /// The bound on the relative depth error (`--rel-tol`).
    pub rel_tol: f64,
    /// The bound on the fraction of one-path-only pixels (`--coverage-tol`).
    pub coverage_tol: f64,
    /// Whether both bounds hold.
    pub pass: bool,
}

/// Relative depth error of two depths (0 when both are 0).
fn relative_error(a: f64, b: f64) -> f64 {
    let scale = a.abs().max(b.abs());
    if scale == 0.0 {
        0.0
    } else {
        (a - b).abs() / scale
    }
}

/// Compares two films of the same size: coverage from `A`, depth from `Z`.
pub fn compare(ray: &Film, raster: &Film) -> Comparison {
    assert_eq!((ray.width, ray.height), (raster.width, raster.height));
    let mut c = Comparison {
        width: ray.width,
        height: ray.height,
        both: 0,
        ray_only: 0,
        raster_only: 0,
        mismatch_fraction: 0.0,
        max_abs_error: 0.0,
        mean_abs_error: 0.0,
        max_rel_error: 0.0,
        mean_rel_error: 0.0,
        worst_pixel: None,
    };
    let (mut abs_sum, mut rel_sum) = (0.0, 0.0);
    for (index, (&za, &zb)) in ray.z.iter().zip(&raster.z).enumerate() {
        match (ray.a[index] > 0.0, raster.a[index] > 0.0) {
            (true, true) => {
                let (za, zb) = (f64::from(za), f64::from(zb));
                let (abs, rel) = ((za - zb).abs(), relative_error(za, zb));
                c.both += 1;
                abs_sum += abs;
                rel_sum += rel;
                c.max_abs_error = c.max_abs_error.max(abs);
                if c.worst_pixel.is_none() || rel > c.max_rel_error {
                    c.max_rel_error = rel;
                    let i = index as u32;
                    c.worst_pixel = Some([i % ray.width, i / ray.width]);
                }
            }
            (true, false) => c.ray_only += 1,
            (false, true) => c.raster_only += 1,
            (false, false) => {}
        }
    }
    if c.both > 0 {
        c.mean_abs_error = abs_sum / c.both as f64;
        c.mean_rel_error = rel_sum / c.both as f64;
    }
    c.mismatch_fraction = (c.ray_only + c.raster_only) as f64 / ray.z.len() as f64;
    c
}

impl Comparison {
    /// True when the paths agree within the tolerances.
    pub fn passes(&self, rel_tol: f64, coverage_tol: f64) -> bool {
        self.max_rel_error <= rel_tol && self.mismatch_fraction <= coverage_tol
    }

    /// A human-readable report.
    pub fn report(&self, rel_tol: f64, coverage_tol: f64) -> String {
        let pixels = u64::from(self.width) * u64::from(self.height);
        let worst = self
            .worst_pixel
            .map_or("none".to_string(), |[i, j]| format!("({i}, {j})"));
        let verdict = if self.passes(rel_tol, coverage_tol) {
            "AGREE"
        } else {
            "DISAGREE"
        };
        format!(
            "depth check {}×{} ({pixels} pixels)\n\
             covered by both      {}\n\
             ray only             {}\n\
             raster only          {}\n\
             mismatch fraction    {:.3e} (tolerance {coverage_tol:e})\n\
             abs depth error      max {:.3e}, mean {:.3e}\n\
             rel depth error      max {:.3e}, mean {:.3e} (tolerance {rel_tol:e})\n\
             worst pixel          {worst}\n\
             {verdict}",
            self.width,
            self.height,
            self.both,
            self.ray_only,
            self.raster_only,
            self.mismatch_fraction,
            self.max_abs_error,
            self.mean_abs_error,
            self.max_rel_error,
            self.mean_rel_error,
        )
    }
}

/// Writes both depths and their differences as EXR channels: `ray.Z`, `raster.Z`, `ray.A`,
/// `raster.A`, `diff.Z` (ray − raster, NaN unless both cover) and `rel` (relative error).
pub fn write_diff_exr(ray: &Film, raster: &Film, path: &Path) -> Result<()> {
    let both = |i: usize| ray.a[i] > 0.0 && raster.a[i] > 0.0;
    let per_pixel = |f: &dyn Fn(f64, f64) -> f64| -> Vec<f32> {
        (0..ray.z.len())
            .map(|i| {
                if both(i) {
                    f(f64::from(ray.z[i]), f64::from(raster.z[i])) as f32
                } else {
                    f32::NAN
                }
            })
            .collect()
    };
    let diff = per_pixel(&|a, b| a - b);
    let rel = per_pixel(&relative_error);
    write_exr_channels(
        path,
        ray.window,
        (ray.width, ray.height),
        [
            ("ray.Z", ray.z.clone()),
            ("raster.Z", raster.z.clone()),
            ("ray.A", ray.a.clone()),
            ("raster.A", raster.a.clone()),
            ("diff.Z", diff),
            ("rel", rel),
        ]
        .into_iter()
        .map(|(name, values)| (name, FlatSamples::F32(values)))
        .collect(),
        LayerAttributes::default(),
        Compression::default(),
    )
}

/// A picture of where the paths differ: grey where they agree exactly (brighter nearer), yellow to
/// red as the relative error grows from 10⁻³·tol to tol, magenta beyond tol, cyan where only the
/// ray tracer sees a surface, green where only the rasterizer does, black where neither does.
pub fn write_heatmap(ray: &Film, raster: &Film, rel_tol: f64, path: &Path) -> Result<()> {
    let finite = ray
        .z
        .iter()
        .chain(&raster.z)
        .copied()
        .filter(|z| z.is_finite());
    let (near, far) = finite.fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), z| {
        (lo.min(z), hi.max(z))
    });
    let span = (far - near).max(f32::MIN_POSITIVE);
    let pixels: Vec<u8> = (0..ray.z.len())
        .flat_map(|i| match (ray.a[i] > 0.0, raster.a[i] > 0.0) {
            (true, true) => {
                let rel = relative_error(f64::from(ray.z[i]), f64::from(raster.z[i]));
                if rel > rel_tol {
                    [255, 0, 255]
                } else if rel > rel_tol * 1e-3 {
                    let t = ((rel / (rel_tol * 1e-3)).log10() / 3.0).clamp(0.0, 1.0);
                    [255, (220.0 * (1.0 - t)) as u8, 0]
                } else {
                    let grey = 60.0 + 100.0 * (1.0 - (ray.z[i] - near) / span);
                    [grey as u8; 3]
                }
            }
            (true, false) => [0, 255, 255],
            (false, true) => [0, 255, 0],
            (false, false) => [0, 0, 0],
        })
        .collect();
    crate::film::write_rgb_png(path, ray.width, ray.height, &pixels)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::film::Sample;

    fn film(depths: &[Option<f32>]) -> Film {
        let samples: Vec<Sample> = depths
            .iter()
            .map(|d| {
                d.map_or(Sample::MISS, |depth| Sample {
                    rgb: [1.0; 3],
                    alpha: 1.0,
                    depth,
                    normal: [0.0, 0.0, 1.0],
                    instance: 0,
                    primitive: 0,
                    distance: depth,
                })
            })
            .collect();
        Film::from_samples(depths.len() as u32, 1, &samples)
    }

    #[test]
    fn counts_coverage_and_errors() {
        let ray = film(&[Some(10.0), Some(2.0), None, Some(4.0), None]);
        let raster = film(&[Some(10.0), Some(2.002), Some(1.0), None, None]);
        let c = compare(&ray, &raster);
        assert_eq!((c.both, c.ray_only, c.raster_only), (2, 1, 1));
        assert!((c.max_rel_error - 0.002 / 2.002).abs() < 1e-6);
        assert_eq!(c.worst_pixel, Some([1, 0]));
        assert!((c.mismatch_fraction - 0.4).abs() < 1e-12);
        assert!(!c.passes(1e-5, 1e-4));
        assert!(c.passes(1e-2, 0.5));
    }

    /// The two paths, each producing its own film of a wall filling the frame at planar depth 5
    /// (exact in binary), agree exactly: every pixel covered by both, no error at all.
    #[test]
    fn both_paths_agree_exactly_on_a_wall() {
        use crate::accel::{Accel, BvhQuality};
        use crate::film::{Channel, ChannelSet};
        use crate::scene::Scene;
        use indicatif::ProgressBar;
        let scene = Scene::from_toml(
            "[camera]\nposition = [0, 0, 0]\n[image]\nwidth = 40\nheight = 30\n\
             [[mesh]]\nname = \"wall\"\nbuiltin = \"plane\"\n\
             [[instance]]\nmesh = \"wall\"\ntranslation = [0, 0, -5]\naxis = [1, 0, 0]\n\
             angle_deg = 90\nscale = 100\n",
            std::path::Path::new("wall.toml"),
            std::path::Path::new("."),
        )
        .unwrap();
        let channels = ChannelSet::of(&[Channel::A, Channel::Z]);
        let accel = Accel::build(&scene, BvhQuality::Fast.settings());
        let ray = crate::render::render(&scene, &accel, &ProgressBar::hidden(), channels);
        let raster = crate::raster::rasterize(&scene, &ProgressBar::hidden(), channels);
        assert!(ray.z.iter().all(|&z| z == 5.0), "the ray tracer's depths");
        let c = compare(&ray, &raster);
        assert_eq!((c.both, c.ray_only, c.raster_only), (1200, 0, 0));
        assert_eq!((c.max_abs_error, c.max_rel_error), (0.0, 0.0));
        assert!(c.passes(0.0, 0.0));
    }
}
