//! Surfaces from OBJ/MTL: per-corner normals and texture coordinates, materials (`Kd Ks Ns Ke d
//! illum map_Kd`) and PNG or JPEG textures sampled bilinearly with a wrap mode per axis.

use glam::{Vec2, Vec3};
use std::path::Path;
use std::sync::Arc;

/// An MTL material, in linear RGB.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// `Kd`.
    pub diffuse: Vec3,
    /// `Ks`: the Blinn–Phong highlight's colour, and with `illum` 3, 5 or 7 the mirror
    /// reflectance (its mean).
    pub specular: Vec3,
    /// `Ns`: the highlight's exponent.
    pub shininess: f32,
    /// `Ke`: light the surface emits.
    pub emission: Vec3,
    /// `d`: 1 opaque, 0 invisible; in between, the rest of the light comes from behind.
    pub opacity: f32,
    /// `illum`.
    pub illumination: u8,
    /// `map_Kd`, multiplying `Kd`.
    pub diffuse_texture: Option<Arc<Texture>>,
}

impl Default for Material {
    fn default() -> Self {
        Self {
            diffuse: Vec3::splat(0.8),
            specular: Vec3::ZERO,
            shininess: 1.0,
            emission: Vec3::ZERO,
            opacity: 1.0,
            illumination: 2,
            diffuse_texture: None,
        }
    }
}

impl Material {
    /// The mirror reflectance `illum` asks for: the mean of `Ks` for the ray-traced reflection
    /// models 3, 5 and 7, else none.
    pub fn mirror_reflectance(&self) -> f32 {
        match self.illumination {
            3 | 5 | 7 => self.specular.element_sum() / 3.0,
            _ => 0.0,
        }
    }

    /// The diffuse colour at texture coordinates `uv`.
    pub fn diffuse_at(&self, uv: Option<Vec2>) -> Vec3 {
        match (&self.diffuse_texture, uv) {
            (Some(texture), Some(uv)) => self.diffuse * texture.sample(uv),
            _ => self.diffuse,
        }
    }
}

/// What an OBJ adds to its triangles, each vector empty when the file has none of it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Surface {
    /// Per-corner vertex normals (`vn`), in instance space: smooth shading.
    pub corner_normals: Vec<[Vec3; 3]>,
    /// Per-corner texture coordinates (`vt`).
    pub corner_uvs: Vec<[Vec2; 3]>,
    /// Per-triangle index into `materials`.
    pub triangle_materials: Vec<u32>,
    /// The materials `triangle_materials` indexes.
    pub materials: Vec<Material>,
}

impl Surface {
    /// Triangle `t`'s material, if the mesh has materials.
    pub fn material(&self, t: usize) -> Option<&Material> {
        let index = *self.triangle_materials.get(t)?;
        self.materials.get(index as usize)
    }

    /// The interpolated vertex normal of triangle `t` at barycentrics `(b1, b2)` (weights of its
    /// second and third corners), or `None` without normals.
    pub fn normal_at(&self, t: usize, b: Vec2) -> Option<Vec3> {
        let [n0, n1, n2] = self.corner_normals.get(t)?;
        Some(*n0 * (1.0 - b.x - b.y) + *n1 * b.x + *n2 * b.y)
    }

    /// The interpolated texture coordinates of triangle `t`, or `None` without them.
    pub fn uv_at(&self, t: usize, b: Vec2) -> Option<Vec2> {
        let [u0, u1, u2] = self.corner_uvs.get(t)?;
        Some(*u0 * (1.0 - b.x - b.y) + *u1 * b.x + *u2 * b.y)
    }
}

/// How a texture coordinate outside [0, 1] finds its texel (glTF's sampler `wrapS`/`wrapT`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Wrap {
    /// The texture tiles the plane (OBJ's and glTF's default).
    #[default]
    Repeat,
    /// Coordinates are clamped to the edge texels.
    ClampToEdge,
    /// Every other tile is mirrored, so neighbouring tiles meet edge to edge.
    MirroredRepeat,
}

impl Wrap {
    /// The texel index `i` (any integer) selects in a row of `n` texels.
    fn texel(self, i: i64, n: i64) -> usize {
        let k = match self {
            Wrap::Repeat => i.rem_euclid(n),
            Wrap::ClampToEdge => i.clamp(0, n - 1),
            Wrap::MirroredRepeat => {
                let k = i.rem_euclid(2 * n);
                if k < n {
                    k
                } else {
                    2 * n - 1 - k
                }
            }
        };
        k as usize
    }

    /// `t` brought into one period of the wrap (exact for the repeats, whose periods are 1 and
    /// 2; the identity for the clamp), so that large coordinates keep their fraction's precision.
    fn reduce(self, t: f32) -> f32 {
        match self {
            Wrap::Repeat => t.rem_euclid(1.0),
            Wrap::ClampToEdge => t.clamp(0.0, 1.0),
            Wrap::MirroredRepeat => t.rem_euclid(2.0),
        }
    }
}

/// An RGB texture in linear light, row 0 at the top of the image (`v = 1`). Clones share the
/// texels.
#[derive(Clone, PartialEq)]
pub struct Texture {
    width: usize,
    height: usize,
    texels: Arc<[Vec3]>,
    /// Along `u` and along `v`.
    wrap: [Wrap; 2],
}

/// Size and wrap only: the texels would flood a log (and the scene's content hash reads them
/// itself, through [`Texture::texels`]).
impl std::fmt::Debug for Texture {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Texture({}×{}, {:?})",
            self.width, self.height, self.wrap
        )
    }
}

/// Texels a texture may have (16384 × 8192, 1.5 GiB once decoded to linear RGB): a larger image
/// is refused before its pixels are allocated.
pub const MAX_TEXELS: u64 = 1 << 27;

/// The linear value of an 8-bit sRGB code (IEC 61966-2-1).
fn linear_from_srgb8(code: u8) -> f32 {
    let c = f32::from(code) / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Bytes of decoded samples per texel of a JPEG at most: its 8-bit RGB output, and for a progressive
/// one the 16-bit coefficients of its three components, kept until the last scan.
const JPEG_SAMPLE_BYTES_PER_TEXEL: u64 = 3 + 3 * 2;

/// An error unless `width × height` is at most [`MAX_TEXELS`].
fn check_size(width: u64, height: u64) -> Result<(), String> {
    if width * height > MAX_TEXELS {
        return Err(format!(
            "the image is {width} × {height} texels, more than the {MAX_TEXELS} \
             (16384 × 8192) a texture may have"
        ));
    }
    Ok(())
}

/// Whether every component of a colour (or factor) is a finite, non-negative number, as an MTL
/// colour and a glTF factor must be: a negative or infinite one makes negative or infinite pixels.
pub(crate) fn is_colour(components: &[f32]) -> bool {
    components.iter().all(|c| c.is_finite() && *c >= 0.0)
}

/// An error unless decoding `width × height` texels, `samples` bytes of decoded samples and then
/// the linear texels, takes at most `max_bytes`.
fn check_memory(width: u64, height: u64, samples: u64, max_bytes: u64) -> Result<(), String> {
    let bytes = samples + width * height * std::mem::size_of::<Vec3>() as u64;
    if bytes > max_bytes {
        return Err(format!(
            "decoding its {width} × {height} texels would take {}, more than the {} that the \
             memory limit leaves (refused from the image header): raise --memory-limit or use a \
             smaller image",
            super::budget::size(bytes),
            super::budget::size(max_bytes)
        ));
    }
    Ok(())
}

/// Linear texels from 8-bit sRGB samples of `channels` per pixel (grey, grey + alpha, RGB or
/// RGBA; alpha is ignored), made in place (one allocation of the texels, no copy).
fn texels_from_srgb8(samples: &[u8], channels: usize) -> Arc<[Vec3]> {
    let table: Vec<f32> = (0..=255).map(linear_from_srgb8).collect();
    samples
        .chunks_exact(channels)
        .map(|px| {
            let rgb = if channels >= 3 {
                [px[0], px[1], px[2]]
            } else {
                [px[0]; 3]
            };
            Vec3::from(rgb.map(|c| table[usize::from(c)]))
        })
        .collect()
}

impl Texture {
    /// A texture of `width × height` linear texels, row by row from the top, repeating.
    pub fn new(width: usize, height: usize, texels: Vec<Vec3>) -> Option<Self> {
        Self::from_texels(width, height, texels.into())
    }

    /// [`Texture::new`] from texels already shared.
    fn from_texels(width: usize, height: usize, texels: Arc<[Vec3]>) -> Option<Self> {
        (width > 0 && height > 0 && texels.len() == width * height).then_some(Self {
            width,
            height,
            texels,
            wrap: [Wrap::Repeat; 2],
        })
    }

    /// The same texels wrapped by `u` along `u` and `v` along `v`.
    pub fn with_wrap(mut self, u: Wrap, v: Wrap) -> Self {
        self.wrap = [u, v];
        self
    }

    /// The wrap along `u` and along `v`.
    pub fn wrap(&self) -> [Wrap; 2] {
        self.wrap
    }

    /// Every texel, row by row from the top.
    pub fn texels(&self) -> &[Vec3] {
        &self.texels
    }

    /// The bytes the texels take (shared by the clones).
    pub fn bytes(&self) -> u64 {
        super::budget::bytes_of(&self.texels, self.texels.len() as u64)
    }

    /// The built-in `"checker"`: one period of a light and a dark grey square each way (16 × 16
    /// texels, so that bilinear filtering softens only the squares' edges).
    pub fn checker() -> Self {
        let (light, dark) = (Vec3::splat(0.8), Vec3::splat(0.25));
        let texels = (0..16 * 16)
            .map(|k| {
                if ((k % 16) / 8 + (k / 16) / 8) % 2 == 0 {
                    light
                } else {
                    dark
                }
            })
            .collect();
        Self::new(16, 16, texels).expect("16 × 16 texels")
    }

    /// Reads an image file ([`Texture::decode`]), without a memory limit.
    pub fn load(path: &Path) -> Result<Self, String> {
        Self::load_within(path, u64::MAX)
    }

    /// Reads an image file whose bytes and decoding take at most `max_bytes` together (the file
    /// is refused by its size before it is read, its decoding from the image header).
    pub fn load_within(path: &Path, max_bytes: u64) -> Result<Self, String> {
        if let Some(problem) = super::unreadable_input(path) {
            return Err(format!("it {problem}"));
        }
        let length = super::file_len(path);
        if length > max_bytes {
            return Err(format!(
                "the file of {} is more than the {} that the memory limit leaves",
                super::budget::size(length),
                super::budget::size(max_bytes)
            ));
        }
        let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
        Self::decode(&bytes, max_bytes - length)
    }

    /// Decodes an 8-bit sRGB PNG or a baseline or progressive JPEG (told apart by their
    /// signatures) of at most [`MAX_TEXELS`] texels into linear RGB, refusing from its header an
    /// image whose decoding would take more than `max_bytes`.
    pub fn decode(bytes: &[u8], max_bytes: u64) -> Result<Self, String> {
        if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
            Self::decode_png(bytes, max_bytes)
        } else if bytes.starts_with(&[0xff, 0xd8, 0xff]) {
            Self::decode_jpeg(bytes, max_bytes)
        } else {
            Err("neither a PNG nor a JPEG image (its first bytes are neither signature)".into())
        }
    }

    fn decode_png(bytes: &[u8], max_bytes: u64) -> Result<Self, String> {
        let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        let mut reader = decoder.read_info().map_err(|e| format!("PNG: {e}"))?;
        let (width, height) = (reader.info().width, reader.info().height);
        check_size(width.into(), height.into())?;
        let size = reader
            .output_buffer_size()
            .ok_or("the image is too large")?;
        check_memory(width.into(), height.into(), size as u64, max_bytes)?;
        let mut samples = vec![0; size];
        let info = reader
            .next_frame(&mut samples)
            .map_err(|e| format!("PNG: {e}"))?;
        let texels = texels_from_srgb8(&samples[..info.buffer_size()], info.color_type.samples());
        Self::from_texels(info.width as usize, info.height as usize, texels)
            .ok_or_else(|| "the image is empty".to_string())
    }

    fn decode_jpeg(bytes: &[u8], max_bytes: u64) -> Result<Self, String> {
        use zune_core::{bytestream::ZCursor, colorspace::ColorSpace, options::DecoderOptions};
        let options = (DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::RGB))
            .set_max_width(usize::from(u16::MAX))
            .set_max_height(usize::from(u16::MAX));
        let mut decoder = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(bytes), options);
        decoder
            .decode_headers()
            .map_err(|e| format!("JPEG: {e:?}"))?;
        let (width, height) = decoder.dimensions().ok_or("JPEG: no frame header")?;
        let (width64, height64) = (width as u64, height as u64);
        check_size(width64, height64)?;
        let samples = width64 * height64 * JPEG_SAMPLE_BYTES_PER_TEXEL;
        check_memory(width64, height64, samples, max_bytes)?;
        let samples = decoder.decode().map_err(|e| format!("JPEG: {e:?}"))?;
        let texels = texels_from_srgb8(&samples, 3);
        Self::from_texels(width, height, texels).ok_or_else(|| "the image is empty".to_string())
    }

    /// Bilinear lookup at `uv`, `v` pointing up, the texel centres at `(k + ½)/size`, with the
    /// texture's wrap along each axis (wrapping the texel indices, as OpenGL's samplers do).
    pub fn sample(&self, uv: Vec2) -> Vec3 {
        let [wrap_u, wrap_v] = self.wrap;
        let x = wrap_u.reduce(uv.x) * self.width as f32 - 0.5;
        let y = wrap_v.reduce(1.0 - uv.y) * self.height as f32 - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (i, j) = (x0 as i64, y0 as i64);
        let (w, h) = (self.width as i64, self.height as i64);
        let texel =
            |i: i64, j: i64| self.texels[wrap_v.texel(j, h) * self.width + wrap_u.texel(i, w)];
        let top = texel(i, j).lerp(texel(i + 1, j), fx);
        let bottom = texel(i, j + 1).lerp(texel(i + 1, j + 1), fx);
        top.lerp(bottom, fy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checker() -> Texture {
        // 2 × 2: black, white / red, green (top row first).
        Texture::new(2, 2, vec![Vec3::ZERO, Vec3::ONE, Vec3::X, Vec3::Y]).unwrap()
    }

    #[test]
    fn texel_centres_give_the_texels_and_v_points_up() {
        let t = checker();
        assert_eq!(t.sample(Vec2::new(0.25, 0.75)), Vec3::ZERO);
        assert_eq!(t.sample(Vec2::new(0.75, 0.75)), Vec3::ONE);
        assert_eq!(t.sample(Vec2::new(0.25, 0.25)), Vec3::X);
        assert_eq!(t.sample(Vec2::new(0.75, 0.25)), Vec3::Y);
        // Repeat: one unit over is the same texel.
        assert_eq!(t.sample(Vec2::new(1.25, -0.75)), Vec3::X);
        // Halfway between two texel centres is their mean.
        assert_eq!(t.sample(Vec2::new(0.5, 0.75)), Vec3::splat(0.5));
    }

    /// One row of four texels, 0.0, 0.1, 0.2, 0.3 grey (an image one texel high).
    fn row(wrap: Wrap) -> Texture {
        let texels = (0..4).map(|k| Vec3::splat(k as f32 / 10.0)).collect();
        Texture::new(4, 1, texels).unwrap().with_wrap(wrap, wrap)
    }

    #[test]
    fn each_wrap_mode_finds_its_texel_outside_the_unit_square() {
        // u = k/4 + 1/8 is texel k's centre; each case is (u, the texel each mode reads there).
        let cases = [
            (1.125, [0, 3, 3]),
            (-0.125, [3, 0, 0]),
            (2.125, [0, 3, 0]),
            (1.875, [3, 3, 0]),
            (-1.125, [3, 0, 3]),
        ];
        let modes = [Wrap::Repeat, Wrap::ClampToEdge, Wrap::MirroredRepeat];
        for (u, texels) in cases {
            for (mode, k) in modes.into_iter().zip(texels) {
                assert_eq!(
                    row(mode).sample(Vec2::new(u, 0.5)),
                    Vec3::splat(k as f32 / 10.0),
                    "{mode:?} at u = {u}"
                );
            }
        }
        // At the edge u = 0, bilinear filtering blends across the seam only when repeating.
        assert_eq!(
            row(Wrap::Repeat).sample(Vec2::new(0.0, 0.5)),
            Vec3::splat(0.15)
        );
        assert_eq!(row(Wrap::ClampToEdge).sample(Vec2::ZERO), Vec3::ZERO);
        assert_eq!(row(Wrap::MirroredRepeat).sample(Vec2::ZERO), Vec3::ZERO);
        // And v wraps on its own: the row is the whole texture whatever v is.
        let column = Texture::new(1, 2, vec![Vec3::ONE, Vec3::ZERO]).unwrap();
        let clamped = column.clone().with_wrap(Wrap::Repeat, Wrap::ClampToEdge);
        assert_eq!(clamped.sample(Vec2::new(0.5, 7.0)), Vec3::ONE);
        assert_eq!(clamped.sample(Vec2::new(0.5, -7.0)), Vec3::ZERO);
        assert_eq!(column.sample(Vec2::new(0.5, 7.25)), Vec3::ZERO);
    }

    /// An 8 × 4 image of one colour, encoded by the `image` crate.
    fn encoded(format: image::ImageFormat, rgb: [u8; 3]) -> Vec<u8> {
        let picture = image::RgbImage::from_pixel(8, 4, image::Rgb(rgb));
        let mut bytes = std::io::Cursor::new(Vec::new());
        picture.write_to(&mut bytes, format).unwrap();
        bytes.into_inner()
    }

    #[test]
    fn png_and_jpeg_decode_to_linear_light() {
        let rgb = [188, 20, 255];
        let linear = Vec3::from(rgb.map(linear_from_srgb8));
        let png = Texture::decode(&encoded(image::ImageFormat::Png, rgb), u64::MAX).unwrap();
        assert_eq!((png.width, png.height), (8, 4));
        assert!(png.texels().iter().all(|&t| t == linear));
        let jpeg = Texture::decode(&encoded(image::ImageFormat::Jpeg, rgb), u64::MAX).unwrap();
        assert_eq!((jpeg.width, jpeg.height), (8, 4));
        // JPEG is lossy (chroma is subsampled and quantised): each code within 8 of the colour's.
        let code = |linear: f32| {
            let error = |c: u8| (linear_from_srgb8(c) - linear).abs();
            (0..=255u8)
                .min_by(|&a, &b| error(a).total_cmp(&error(b)))
                .unwrap()
        };
        let near = |t: Vec3| (0..3).all(|i| code(t[i]).abs_diff(rgb[i]) <= 8);
        assert!(
            jpeg.texels().iter().all(|&t| near(t)),
            "{:?}",
            jpeg.texels()[0]
        );
    }

    #[test]
    fn images_that_are_neither_broken_nor_too_large_are_refused_with_the_reason() {
        let not_an_image = Texture::decode(b"GIF89a....", u64::MAX).unwrap_err();
        assert!(
            not_an_image.contains("neither a PNG nor a JPEG"),
            "{not_an_image}"
        );
        let mut truncated = encoded(image::ImageFormat::Jpeg, [1, 2, 3]);
        truncated.truncate(truncated.len() / 2);
        assert!(Texture::decode(&truncated, u64::MAX).is_err());
        // A real JPEG whose frame header is made to claim 65535 × 65535 pixels.
        let mut huge = encoded(image::ImageFormat::Jpeg, [1, 2, 3]);
        let frame = huge.windows(2).position(|m| m == [0xff, 0xc0]).unwrap();
        huge[frame + 5..frame + 9].fill(0xff);
        let refused = Texture::decode(&huge, u64::MAX).unwrap_err();
        assert!(refused.contains("more than the"), "{refused}");
    }

    #[test]
    fn srgb_decoding_is_the_standard_curve() {
        assert_eq!(linear_from_srgb8(0), 0.0);
        assert_eq!(linear_from_srgb8(255), 1.0);
        assert!((linear_from_srgb8(188) - 0.5029).abs() < 1e-4);
    }

    #[test]
    fn interpolation_uses_the_second_and_third_corner_weights() {
        let surface = Surface {
            corner_normals: vec![[Vec3::X, Vec3::Y, Vec3::Z]],
            corner_uvs: vec![[Vec2::ZERO, Vec2::X, Vec2::Y]],
            ..Default::default()
        };
        let b = Vec2::new(0.25, 0.5);
        assert_eq!(surface.normal_at(0, b), Some(Vec3::new(0.25, 0.25, 0.5)));
        assert_eq!(surface.uv_at(0, b), Some(Vec2::new(0.25, 0.5)));
        assert_eq!(surface.material(0), None);
    }

    #[test]
    fn only_ray_traced_illumination_models_mirror() {
        let m = Material {
            specular: Vec3::new(0.3, 0.6, 0.9),
            illumination: 3,
            ..Default::default()
        };
        assert!((m.mirror_reflectance() - 0.6).abs() < 1e-7);
        let plain = Material {
            illumination: 2,
            ..m
        };
        assert_eq!(plain.mirror_reflectance(), 0.0);
    }
}
