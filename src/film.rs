//! Framebuffers and their output: OpenEXR (colour, depth, normal and id channels, with the camera
//! in the header) and PNG previews, each written to a temporary file beside the target and renamed
//! into place only when complete.

mod atomic;
pub mod channels;

use crate::camera::Camera;
use anyhow::Result;
pub use atomic::{discard_unfinished_outputs, write_atomically};
pub use channels::{Channel, ChannelSet, Compression, ExrOptions, Layout};
use exr::prelude::{f16, FlatSamples, LayerAttributes};
use glam::{DMat4, DVec4};
use std::io::BufWriter;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

/// A rendered image, row-major from the top: linear colour, coverage, planar depth and the
/// pixel-centre hit's surface normal, ids and distance. A channel not in [`Film::channels`] was not
/// computed and is empty.
#[derive(Clone, Debug, PartialEq)]
pub struct Film {
    /// The film's own size: that of [`Film::window`].
    pub width: u32,
    /// The film's own height: that of [`Film::window`].
    pub height: u32,
    /// Where the film lies in the camera's image (all of it, unless `--crop` or `--tile` chose
    /// part): OpenEXR's data window, whose display window is the camera's image.
    pub window: Tile,
    /// The channels computed.
    pub channels: ChannelSet,
    /// Red, linear, premultiplied by coverage.
    pub r: Vec<f32>,
    /// Green, linear, premultiplied by coverage.
    pub g: Vec<f32>,
    /// Blue, linear, premultiplied by coverage.
    pub b: Vec<f32>,
    /// Coverage: 1 where a surface was hit, 0 where the ray missed.
    pub a: Vec<f32>,
    /// Planar view depth `d = t/sinθ`; `+inf` where the ray missed.
    pub z: Vec<f32>,
    /// World-space unit surface normal (`N.X N.Y N.Z`), outward by the mesh's winding; 0 where
    /// the ray missed.
    pub normal: [Vec<f32>; 3],
    /// The hit instance's index in the scene's instance order; [`NO_ID`] where the ray missed.
    pub instance_id: Vec<u32>,
    /// The hit triangle's index in its mesh's (OBJ) triangle order; [`NO_ID`] where missed.
    pub primitive_id: Vec<u32>,
    /// Euclidean distance `‖P − E‖` from the eye; `+inf` where the ray missed.
    pub distance: Vec<f32>,
}

/// The id channels' value where no surface was hit.
pub const NO_ID: u32 = u32::MAX;

/// One pixel's values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Linear `R G B`.
    pub rgb: [f32; 3],
    /// Coverage: 1 hit, 0 missed.
    pub alpha: f32,
    /// Planar view depth `Z`; `+inf` where missed.
    pub depth: f32,
    /// World-space unit normal; 0 where missed.
    pub normal: [f32; 3],
    /// The hit instance's index; [`NO_ID`] where missed.
    pub instance: u32,
    /// The hit triangle's index in its mesh; [`NO_ID`] where missed.
    pub primitive: u32,
    /// Euclidean distance from the eye; `+inf` where missed.
    pub distance: f32,
}

impl Sample {
    /// What a pixel holds when its ray hits nothing.
    pub const MISS: Sample = Sample {
        rgb: [0.0; 3],
        alpha: 0.0,
        depth: f32::INFINITY,
        normal: [0.0; 3],
        instance: NO_ID,
        primitive: NO_ID,
        distance: f32::INFINITY,
    };
}

/// Side of the square tiles that images are rendered in, in parallel.
pub const TILE: u32 = 32;

/// A rectangle of pixels `[x0, x1) × [y0, y1)`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Tile {
    /// First column.
    pub x0: u32,
    /// First row.
    pub y0: u32,
    /// One past the last column.
    pub x1: u32,
    /// One past the last row.
    pub y1: u32,
}

impl Tile {
    /// The pixels of the tile, row by row.
    #[inline(always)]
    pub fn pixels(self) -> impl Iterator<Item = (u32, u32)> {
        (self.y0..self.y1).flat_map(move |j| (self.x0..self.x1).map(move |i| (i, j)))
    }

    /// Number of pixels.
    #[inline(always)]
    pub fn pixel_count(self) -> usize {
        (self.width() * self.height()) as usize
    }

    /// The whole of a `width × height` image.
    #[inline(always)]
    pub fn full(width: u32, height: u32) -> Self {
        Self {
            x0: 0,
            y0: 0,
            x1: width,
            y1: height,
        }
    }

    #[inline(always)]
    /// Columns in the tile.
    pub fn width(self) -> u32 {
        self.x1 - self.x0
    }

    #[inline(always)]
    /// Rows in the tile.
    pub fn height(self) -> u32 {
        self.y1 - self.y0
    }

    /// Whether the two share a pixel.
    pub fn overlaps(self, other: Tile) -> bool {
        self.x0 < other.x1 && other.x0 < self.x1 && self.y0 < other.y1 && other.y0 < self.y1
    }

    /// Whether every pixel of `other` is one of this tile's.
    pub fn contains(self, other: Tile) -> bool {
        self.x0 <= other.x0 && other.x1 <= self.x1 && self.y0 <= other.y0 && other.y1 <= self.y1
    }
}

impl std::fmt::Display for Tile {
    /// As `--crop` takes it: `X0,Y0,X1,Y1`.
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{},{},{},{}", self.x0, self.y0, self.x1, self.y1)
    }
}

/// The tiles covering `window` of an image, row-major: the image's grid of [`TILE`]-sided squares
/// from its top-left corner, cut to the window (so that a pixel is rendered in the same tile of
/// the grid whatever the window).
pub fn tiles(window: Tile) -> Vec<Tile> {
    (window.y0 / TILE..window.y1.div_ceil(TILE))
        .flat_map(|ty| {
            (window.x0 / TILE..window.x1.div_ceil(TILE)).map(move |tx| Tile {
                x0: (tx * TILE).max(window.x0),
                y0: (ty * TILE).max(window.y0),
                x1: ((tx + 1) * TILE).min(window.x1),
                y1: ((ty + 1) * TILE).min(window.y1),
            })
        })
        .collect()
}

/// One plane of a film, shared by the tiles that write disjoint pixels of it in place (empty,
/// `len == 0`, for a channel that is not computed).
struct Plane<T> {
    start: *mut T,
    len: usize,
}

impl<T: Copy> Plane<T> {
    fn of(values: &mut [T]) -> Self {
        Self {
            start: values.as_mut_ptr(),
            len: values.len(),
        }
    }

    /// Sets value `k` if the plane was computed.
    ///
    /// # Safety
    /// No other thread accesses value `k` meanwhile, and the plane's film outlives the call.
    #[inline(always)]
    unsafe fn put(&self, k: usize, value: T) {
        if k < self.len {
            // SAFETY: in bounds, and exclusive by the caller's contract.
            unsafe { self.start.add(k).write(value) }
        }
    }

    /// Sets values `k..k + n` to `value` if the plane was computed.
    ///
    /// # Safety
    /// No other thread accesses these values meanwhile, and the plane's film outlives the call.
    unsafe fn fill(&self, k: usize, n: usize, value: T) {
        if k + n <= self.len {
            // SAFETY: in bounds, and exclusive by the caller's contract.
            unsafe { std::slice::from_raw_parts_mut(self.start.add(k), n).fill(value) }
        }
    }
}

/// Every plane of a film, written in place by [`TileWriter`]s of disjoint tiles.
struct Planes {
    /// The window's width, and the index its top-left pixel would have in a plane of the whole
    /// image that wide (so that a pixel's index is one multiply-add and a subtraction).
    width: usize,
    origin: usize,
    r: Plane<f32>,
    g: Plane<f32>,
    b: Plane<f32>,
    a: Plane<f32>,
    z: Plane<f32>,
    normal: [Plane<f32>; 3],
    instance_id: Plane<u32>,
    primitive_id: Plane<u32>,
    distance: Plane<f32>,
}

// SAFETY: the planes are only written through `TileWriter`s, one per tile of a set of disjoint
// tiles (`Film::from_tiles`), each of which writes only its own tile's pixels.
unsafe impl Sync for Planes {}

impl Planes {
    /// The index in each plane of image pixel `(i, j)`, which lies in the window.
    #[inline(always)]
    fn index(&self, i: u32, j: u32) -> usize {
        j as usize * self.width + i as usize - self.origin
    }

    fn of(film: &mut Film) -> Self {
        let [nx, ny, nz] = &mut film.normal;
        Self {
            width: film.window.width() as usize,
            origin: film.window.y0 as usize * film.window.width() as usize
                + film.window.x0 as usize,
            r: Plane::of(&mut film.r),
            g: Plane::of(&mut film.g),
            b: Plane::of(&mut film.b),
            a: Plane::of(&mut film.a),
            z: Plane::of(&mut film.z),
            normal: [Plane::of(nx), Plane::of(ny), Plane::of(nz)],
            instance_id: Plane::of(&mut film.instance_id),
            primitive_id: Plane::of(&mut film.primitive_id),
            distance: Plane::of(&mut film.distance),
        }
    }
}

/// Writes the pixels of one tile straight into the film's planes (only the computed ones).
pub struct TileWriter<'a> {
    tile: Tile,
    planes: &'a Planes,
}

impl TileWriter<'_> {
    /// Sets pixel `(i, j)`, which must lie in the writer's tile. (Not `fill` of one pixel: its
    /// run-length writes cost the depth-only trace ~5 ms a frame.)
    #[inline(always)]
    pub fn set(&mut self, i: u32, j: u32, sample: &Sample) {
        let t = self.tile;
        assert!(
            (t.x0..t.x1).contains(&i) && (t.y0..t.y1).contains(&j),
            "pixel ({i}, {j}) outside {t:?}"
        );
        let p = self.planes;
        let k = p.index(i, j);
        let [r, g, b] = sample.rgb;
        // SAFETY: the pixel lies in this writer's tile, which no other writer shares
        // (`Film::from_tiles`), and the film outlives the writer.
        unsafe {
            p.r.put(k, r);
            p.g.put(k, g);
            p.b.put(k, b);
            p.a.put(k, sample.alpha);
            p.z.put(k, sample.depth);
            for (plane, value) in p.normal.iter().zip(sample.normal) {
                plane.put(k, value);
            }
            p.instance_id.put(k, sample.instance);
            p.primitive_id.put(k, sample.primitive);
            p.distance.put(k, sample.distance);
        }
    }

    /// Sets every pixel of `pixels`, which must lie in the writer's tile, to `sample`.
    #[inline(always)]
    pub fn fill(&mut self, pixels: Tile, sample: &Sample) {
        let t = self.tile;
        assert!(
            t.x0 <= pixels.x0 && pixels.x1 <= t.x1 && t.y0 <= pixels.y0 && pixels.y1 <= t.y1,
            "pixels {pixels:?} outside {t:?}"
        );
        let p = self.planes;
        let n = (pixels.x1 - pixels.x0) as usize;
        let [r, g, b] = sample.rgb;
        for j in pixels.y0..pixels.y1 {
            let k = p.index(pixels.x0, j);
            // SAFETY: the pixels lie in this writer's tile, which no other writer shares
            // (`Film::from_tiles`), and the film outlives the writer.
            unsafe {
                p.r.fill(k, n, r);
                p.g.fill(k, n, g);
                p.b.fill(k, n, b);
                p.a.fill(k, n, sample.alpha);
                p.z.fill(k, n, sample.depth);
                for (plane, value) in p.normal.iter().zip(sample.normal) {
                    plane.fill(k, n, value);
                }
                p.instance_id.fill(k, n, sample.instance);
                p.primitive_id.fill(k, n, sample.primitive);
                p.distance.fill(k, n, sample.distance);
            }
        }
    }
}

impl Film {
    /// A film of the pixels of `window` holding `channels`, all zero (each is written before
    /// use); the other channels are empty.
    fn zeroed(window: Tile, channels: ChannelSet) -> Self {
        let pixels = window.pixel_count();
        let channel = |c: Channel| vec![0.0; if channels.contains(c) { pixels } else { 0 }];
        let ids = |c: Channel| vec![0; if channels.contains(c) { pixels } else { 0 }];
        Self {
            width: window.width(),
            height: window.height(),
            window,
            channels,
            r: channel(Channel::R),
            g: channel(Channel::G),
            b: channel(Channel::B),
            a: channel(Channel::A),
            z: channel(Channel::Z),
            normal: [
                channel(Channel::NormalX),
                channel(Channel::NormalY),
                channel(Channel::NormalZ),
            ],
            instance_id: ids(Channel::InstanceId),
            primitive_id: ids(Channel::PrimitiveId),
            distance: channel(Channel::Distance),
        }
    }

    /// Renders `window` of an image tile by tile in parallel ([`tiles`]): `render_tile(tile,
    /// writer)` sets every pixel of its tile
    /// through `writer`, straight into the film's planes (allocated once, untouched until then so
    /// that their pages are first touched by the threads that fill them), of which only
    /// `channels` exist. The result does not depend on the thread count. `progress` advances once
    /// per tile.
    pub fn from_tiles(
        window: Tile,
        channels: ChannelSet,
        progress: &indicatif::ProgressBar,
        render_tile: impl Fn(Tile, &mut TileWriter) + Sync,
    ) -> Self {
        let never = AtomicBool::new(false);
        Self::from_tiles_until(window, channels, progress, &never, render_tile)
            .expect("a film that is never stopped is finished")
    }

    /// [`Film::from_tiles`], stopping once `stop` is set: the tiles begun finish and no other
    /// begins, and the unfinished film is `None`.
    pub fn from_tiles_until(
        window: Tile,
        channels: ChannelSet,
        progress: &indicatif::ProgressBar,
        stop: &AtomicBool,
        render_tile: impl Fn(Tile, &mut TileWriter) + Sync,
    ) -> Option<Self> {
        use rayon::prelude::*;
        let tiles = tiles(window);
        progress.set_length(tiles.len() as u64);
        let mut film = Self::zeroed(window, channels);
        let planes = Planes::of(&mut film);
        tiles.par_iter().for_each(|&tile| {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            render_tile(
                tile,
                &mut TileWriter {
                    tile,
                    planes: &planes,
                },
            );
            progress.inc(1);
        });
        (!stop.load(Ordering::Relaxed)).then_some(film)
    }

    /// A film of the given size with every channel, from its pixels in row-major order.
    pub fn from_samples(width: u32, height: u32, samples: &[Sample]) -> Self {
        assert_eq!(samples.len(), width as usize * height as usize);
        let progress = indicatif::ProgressBar::hidden();
        let window = Tile::full(width, height);
        Self::from_tiles(window, ChannelSet::ALL, &progress, |tile, writer| {
            for (i, j) in tile.pixels() {
                writer.set(i, j, &samples[(j * width + i) as usize]);
            }
        })
    }

    /// Number of pixels whose ray hit a surface, from the first computed channel that tells
    /// (see [`ChannelSet::tells_coverage`]; 0 if none does).
    pub fn covered_pixels(&self) -> usize {
        let c = self.channels;
        if c.contains(Channel::A) {
            self.a.iter().filter(|&&a| a > 0.0).count()
        } else if c.contains(Channel::Z) {
            self.z.iter().filter(|z| z.is_finite()).count()
        } else if c.contains(Channel::Distance) {
            self.distance.iter().filter(|d| d.is_finite()).count()
        } else {
            let ids = [&self.instance_id, &self.primitive_id];
            let ids = ids.iter().find(|ids| !ids.is_empty());
            ids.map_or(0, |ids| ids.iter().filter(|&&id| id != NO_ID).count())
        }
    }

    /// Moves a computed channel out of the film as EXR samples: `Z` and `distance` with misses
    /// set to `miss_value`, colour, coverage and normals as halves if `half`.
    pub fn take(&mut self, channel: Channel, miss_value: f32, half: bool) -> FlatSamples {
        use std::mem::take;
        let floats = match channel {
            Channel::InstanceId => return FlatSamples::U32(take(&mut self.instance_id)),
            Channel::PrimitiveId => return FlatSamples::U32(take(&mut self.primitive_id)),
            Channel::R => take(&mut self.r),
            Channel::G => take(&mut self.g),
            Channel::B => take(&mut self.b),
            Channel::A => take(&mut self.a),
            Channel::Z => take(&mut self.z),
            Channel::NormalX => take(&mut self.normal[0]),
            Channel::NormalY => take(&mut self.normal[1]),
            Channel::NormalZ => take(&mut self.normal[2]),
            Channel::Distance => take(&mut self.distance),
        };
        match channel {
            Channel::Z | Channel::Distance => FlatSamples::F32(with_misses_as(floats, miss_value)),
            _ if half && channel.may_be_half() => {
                FlatSamples::F16(floats.into_iter().map(f16::from_f32).collect())
            }
            _ => FlatSamples::F32(floats),
        }
    }

    /// Writes `options.channels` (which the film must hold) under the names of `options.layout`
    /// as 32-bit floats (halves for colour, coverage and normals with `options.half`) and 32-bit
    /// uints (ids), compressed as `options.compression`, with `camera` and the options in the
    /// header with `image_hash` and the film's window ([`camera_attributes`]), atomically; the
    /// channels move into the encoder uncopied.
    pub fn write_exr(
        mut self,
        path: &Path,
        camera: &Camera,
        options: &ExrOptions,
        image_hash: &str,
    ) -> Result<()> {
        let channels = options
            .channels
            .iter()
            .map(|c| {
                debug_assert!(self.channels.contains(c), "{c:?} was not computed");
                let samples = self.take(c, options.miss_value, options.half);
                (c.name(options.layout), samples)
            })
            .collect();
        write_exr_channels(
            path,
            self.window,
            (camera.width, camera.height),
            channels,
            camera_attributes(camera, options, image_hash, self.window),
            options.compression,
        )
    }

    /// Writes a tone-mapped sRGB preview, composited over a dark background (colour is
    /// premultiplied by coverage, as in EXR: an uncovered pixel's colour, such as the environment
    /// seen by a lit scene's camera ray, adds to the background), atomically.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        let background = [0.05f32, 0.055, 0.07];
        let pixels = (0..self.r.len())
            .flat_map(|i| {
                let a = self.a[i];
                [self.r[i], self.g[i], self.b[i]]
                    .into_iter()
                    .zip(background)
                    .map(move |(c, bg)| srgb8(c + bg * (1.0 - a)))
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

/// `values` with every `+inf` (a miss: hits are finite) replaced by `miss_value`.
fn with_misses_as(mut values: Vec<f32>, miss_value: f32) -> Vec<f32> {
    if miss_value != f32::INFINITY {
        for v in values.iter_mut().filter(|v| **v == f32::INFINITY) {
            *v = miss_value;
        }
    }
    values
}

/// Writes named channels (each of the pixels of `window`, row-major) as one scanline OpenEXR
/// layer whose data window is `window` and whose display window is the `display` size's whole
/// image, with `attributes`, compressed as `compression` (scanlines in increasing order),
/// atomically.
pub fn write_exr_channels(
    path: &Path,
    window: Tile,
    (display_width, display_height): (u32, u32),
    channels: Vec<(&str, FlatSamples)>,
    mut attributes: LayerAttributes,
    compression: Compression,
) -> Result<()> {
    use exr::prelude::*;
    let list = channels
        .into_iter()
        // pLinear (a hint to lossy compression only) off for every channel, as the OpenEXR library
        // and Blender write it: the exr crate would guess it from the name, and a layout must
        // change names only.
        .map(|(name, data)| AnyChannel {
            quantize_linearly: false,
            ..AnyChannel::new(name, data)
        })
        .collect::<Vec<_>>();
    attributes.software_name = Some(Text::from("quatrace"));
    attributes.layer_position = Vec2(window.x0 as i32, window.y0 as i32);
    let channels = AnyChannels::sort(SmallVec::from_vec(list));
    record_pixel_checksum(&mut attributes, &channels.list);
    let layer = Layer::new(
        (window.width() as usize, window.height() as usize),
        attributes,
        compression.encoding(),
        channels,
    );
    write_atomically(path, |file| {
        let display = (display_width as usize, display_height as usize);
        Image::new(ImageAttributes::with_size(display), layer)
            .write()
            .to_unbuffered(file)
            .map_err(|e| match e {
                // Its message already is the I/O error's, which it also gives as its source.
                exr::error::Error::Io(io) => io.into(),
                other => other.into(),
            })
    })
}

/// OpenEXR's `worldToCamera` as a column-vector matrix: camera space is RenderMan's (left-handed,
/// x right, y up, z forward), so a point's `z` is its planar depth `(P − E)·N`.
pub fn world_to_camera(camera: &Camera) -> DMat4 {
    let (r, u, n, e) = (
        camera.right(),
        camera.up(),
        camera.view_normal(),
        camera.position,
    );
    DMat4::from_cols(
        DVec4::new(r.x, u.x, n.x, 0.0),
        DVec4::new(r.y, u.y, n.y, 0.0),
        DVec4::new(r.z, u.z, n.z, 0.0),
        DVec4::new(-r.dot(e), -u.dot(e), -n.dot(e), 1.0),
    )
}

/// OpenEXR's `worldToNDC` as a column-vector matrix: after the homogeneous divide, x and y are
/// RenderMan's NDC ((0, 0) the image's top-left corner, (1, 1) its bottom-right; pixel (i, j)'s
/// centre at ((i + ½)/W, (j + ½)/H)), and z is `1/Z`, so that the inverse matrix applied to
/// `(x, y, 1/Z, 1)` gives back the world point (homogeneously).
pub fn world_to_ndc(camera: &Camera) -> DMat4 {
    let t = (camera.fov_y / 2.0).tan();
    let a = camera.aspect();
    let projection = DMat4::from_cols(
        DVec4::new(0.5 / (t * a), 0.0, 0.0, 0.0),
        DVec4::new(0.0, -0.5 / t, 0.0, 0.0),
        DVec4::new(0.5, 0.5, 0.0, 1.0),
        DVec4::new(0.0, 0.0, 1.0, 0.0),
    );
    projection * world_to_camera(camera)
}

/// OpenEXR stores matrices for row vectors (`p' = p·M`, Imath): the transpose of a column-vector
/// matrix, row by row — which is the column-vector matrix's columns in order.
fn imath_matrix(m: DMat4) -> [f32; 16] {
    m.to_cols_array().map(|x| x as f32)
}

/// What `Z` is, for the header.
const DEPTH_DEFINITION: &str = "Z is the planar view depth (P - E).N = t/sin(theta) of the \
pixel-centre ray's hit P (t: the ray parameter along the unnormalised direction); distance is |P - E|";

/// What a pixel that saw nothing holds, for the header.
fn miss_values(miss_value: f32) -> String {
    let depth = if miss_value == f32::INFINITY {
        "+inf".to_string()
    } else {
        format!("{miss_value:?}")
    };
    format!("A = 0, Z = distance = {depth}, N = (0, 0, 0), id.instance = id.primitive = {NO_ID}")
}

/// The camera in the EXR header: OpenEXR's standard `worldToCamera` and `worldToNDC` (32-bit
/// float, see [`world_to_camera`] and [`world_to_ndc`]) and the text attribute `quatrace.camera`:
/// TOML in the scene file's `[camera]` syntax, exact to the last bit (`position`, `rotation` as
/// `[x, y, z, w]`, `fov_y_deg`, `theta_deg`), plus `width`, `height`, `depth` (which depth `Z` is),
/// `miss` (what a missed pixel holds), `miss_value` (that of `Z` and `distance`, a TOML float),
/// `layout` (whose channel names the file uses), `image_hash` (of the scene, its files and the
/// options that change pixels: [`crate::farm::ImageIdentity`]) and `window` (`[x0, y0, x1, y1]`,
/// the pixels the file holds); [`write_exr_channels`] adds `pixels_blake3` ([`pixel_checksum`]). One attribute rather than several, because the encoder writes
/// extra attributes in hash order and the files must be identical run to run.
pub fn camera_attributes(
    camera: &Camera,
    options: &ExrOptions,
    image_hash: &str,
    window: Tile,
) -> LayerAttributes {
    use exr::meta::attribute::{AttributeValue, Text};
    let mut attributes = LayerAttributes {
        world_to_camera: Some(imath_matrix(world_to_camera(camera))),
        world_to_normalized_device: Some(imath_matrix(world_to_ndc(camera))),
        ..LayerAttributes::default()
    };
    let (e, q) = (camera.position, camera.orientation);
    let toml = format!(
        "position = [{:?}, {:?}, {:?}]\nrotation = [{:?}, {:?}, {:?}, {:?}]\nfov_y_deg = {:?}\n\
         theta_deg = {:?}\nwidth = {}\nheight = {}\ndepth = \"{DEPTH_DEFINITION}\"\n\
         miss = \"{}\"\nmiss_value = {:?}\nlayout = \"{}\"\n{}",
        e.x,
        e.y,
        e.z,
        q.vector.x,
        q.vector.y,
        q.vector.z,
        q.mass,
        camera.fov_y.to_degrees(),
        camera.theta.to_degrees(),
        camera.width,
        camera.height,
        miss_values(options.miss_value),
        options.miss_value,
        options.layout,
        part_lines(image_hash, window),
    );
    attributes.other.insert(
        Text::from("quatrace.camera"),
        AttributeValue::Text(Text::from(toml.as_str())),
    );
    attributes
}

/// The lines of the `quatrace.camera` header that tell which image a file is (part) of and which
/// pixels it holds.
pub fn part_lines(image_hash: &str, window: Tile) -> String {
    format!(
        "image_hash = \"{image_hash}\"\nwindow = [{}, {}, {}, {}]\n",
        window.x0, window.y0, window.x1, window.y1
    )
}

/// The key of the `quatrace.camera` line that records [`pixel_checksum`].
pub const PIXEL_CHECKSUM_KEY: &str = "pixels_blake3";

/// BLAKE3 (64 hex digits) of a layer's decoded samples: for each channel in the file's order, its
/// name, sample type, count and the samples' bits in memory (little-endian on every machine
/// quatrace is built for; one of the other byte order would only see a mismatch and redo the
/// work). Lossless compression round-trips
/// them exactly, so a file reads back to its recorded checksum unless a byte of it changed.
pub fn pixel_checksum(channels: &[exr::prelude::AnyChannel<FlatSamples>]) -> String {
    use half::slice::HalfFloatSliceExt;
    let mut hasher = blake3::Hasher::new();
    for channel in channels {
        let (kind, count) = match &channel.sample_data {
            FlatSamples::F16(v) => ("half", v.len()),
            FlatSamples::F32(v) => ("float", v.len()),
            FlatSamples::U32(v) => ("uint", v.len()),
        };
        hasher.update(format!("{} {kind} {count}\n", channel.name).as_bytes());
        let bytes: &[u8] = match &channel.sample_data {
            FlatSamples::F16(v) => bytemuck::cast_slice(v.reinterpret_cast()),
            FlatSamples::F32(v) => bytemuck::cast_slice(v),
            FlatSamples::U32(v) => bytemuck::cast_slice(v),
        };
        hasher.update(bytes);
    }
    hasher.finalize().to_hex().to_string()
}

/// Sets the [`PIXEL_CHECKSUM_KEY`] line of the `quatrace.camera` text (if there is one) to the
/// checksum of `channels`, so that `--skip-existing` and `merge` can verify the pixels later.
fn record_pixel_checksum(
    attributes: &mut LayerAttributes,
    channels: &[exr::prelude::AnyChannel<FlatSamples>],
) {
    use exr::meta::attribute::{AttributeValue, Text};
    let key = Text::from("quatrace.camera");
    let Some(AttributeValue::Text(text)) = attributes.other.get(&key) else {
        return;
    };
    let prefix = format!("{PIXEL_CHECKSUM_KEY} = ");
    let mut lines: String = (text.to_string().lines())
        .filter(|line| !line.starts_with(&prefix))
        .map(|line| format!("{line}\n"))
        .collect();
    lines += &format!("{prefix}\"{}\"\n", pixel_checksum(channels));
    attributes
        .other
        .insert(key, AttributeValue::Text(Text::from(lines.as_str())));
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
    write_atomically(path, |file| {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_endpoints() {
        assert_eq!(srgb8(0.0), 0);
        assert_eq!(srgb8(1.0), 255);
        assert_eq!(srgb8(0.18), 118);
    }
}
