//! `quatrace merge`: parts of one image (`--crop`, `--tile`) read back, checked to be windows of
//! the same image that tile it exactly, and written as the one EXR a whole render writes.

use crate::film::{write_exr_channels, Compression, Tile};
use anyhow::Result;
use exr::prelude::{AnyChannels, FlatSamples, Image, Layer, LayerAttributes};
use std::path::{Path, PathBuf};

/// A part as read: its file, its EXR, and what its header says it is.
pub struct Part {
    /// The part's file.
    pub path: PathBuf,
    image: Image<Layer<AnyChannels<FlatSamples>>>,
    /// The `quatrace.camera` text of its header.
    camera_text: String,
    /// The header's `image_hash`: parts of one image share it.
    pub image_hash: String,
    /// The pixels the part holds (its data window).
    pub window: Tile,
    /// The full image's size (the display window).
    pub display: (u32, u32),
    compression: Compression,
}

/// Why parts cannot be merged (exit code 2), naming the files.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct MergeError(pub String);

fn refuse(message: String) -> anyhow::Error {
    MergeError(message).into()
}

impl Part {
    /// Reads a whole part, strictly (a truncated or damaged file is an error), and what its header
    /// says of it, its pixels verified against the checksum the header records
    /// ([`crate::film::pixel_checksum`]); a file that is not an EXR written by quatrace is refused.
    pub fn read(path: &Path) -> Result<Part> {
        use exr::meta::attribute::AttributeValue;
        use exr::prelude::{read, ReadChannels, ReadLayers, Text, Vec2};
        let name = path.display();
        let image = read()
            .no_deep_data()
            .largest_resolution_level()
            .all_channels()
            .all_layers()
            .all_attributes()
            .pedantic()
            .from_file(path)
            .map_err(|e| {
                refuse(format!(
                    "{name}: not a readable, complete OpenEXR file ({e})"
                ))
            })?;
        let not_ours =
            |why: &str| refuse(format!("{name}: not a part written by quatrace ({why})"));
        let mut layers = image.layer_data.into_iter();
        let (Some(layer), None) = (layers.next(), layers.next()) else {
            return Err(not_ours("it has more than one layer"));
        };
        let image = Image::new(image.attributes, layer);
        let layer = &image.layer_data;
        if layer
            .attributes
            .software_name
            .as_ref()
            .map(|t| t.to_string())
            .as_deref()
            != Some("quatrace")
        {
            return Err(not_ours("no `software` attribute naming quatrace"));
        }
        let camera_text = match layer.attributes.other.get(&Text::from("quatrace.camera")) {
            Some(AttributeValue::Text(text)) => text.to_string(),
            _ => return Err(not_ours("no quatrace.camera attribute")),
        };
        let Some((image_hash, window)) = super::parse_part_lines(&camera_text) else {
            return Err(not_ours("its header has no image_hash and window"));
        };
        let Some(recorded) = super::recorded_pixel_checksum(&camera_text) else {
            return Err(not_ours(
                "its header records no pixel checksum: it was written by an older quatrace",
            ));
        };
        if crate::film::pixel_checksum(&layer.channel_data.list) != recorded {
            return Err(refuse(format!(
                "{name}: damaged: its pixels are not those whose checksum its header records"
            )));
        }
        let position = layer.attributes.layer_position;
        // In i64, so that no position or size a file holds can overflow.
        let data_window = [
            i64::from(position.x()),
            i64::from(position.y()),
            i64::from(position.x()) + layer.size.width() as i64,
            i64::from(position.y()) + layer.size.height() as i64,
        ];
        let recorded = [window.x0, window.y0, window.x1, window.y1].map(i64::from);
        let display = image.attributes.display_window;
        if data_window != recorded || display.position != Vec2(0, 0) {
            return Err(not_ours(
                "its data window is not the window its header records",
            ));
        }
        let compression = <crate::film::Compression as clap::ValueEnum>::value_variants()
            .iter()
            .copied()
            .find(|c| c.encoding() == layer.encoding)
            .ok_or_else(|| not_ours("an encoding quatrace does not write"))?;
        let display = (display.size.width() as u32, display.size.height() as u32);
        if crate::scene::check_image_size(display.0, display.1).is_err()
            || !Tile::full(display.0, display.1).contains(window)
        {
            return Err(not_ours(
                "its image size or window is not one quatrace renders",
            ));
        }
        Ok(Part {
            path: path.to_path_buf(),
            image,
            camera_text,
            image_hash,
            window,
            display,
            compression,
        })
    }

    /// The channels' names and sample types.
    fn channel_kinds(&self) -> Vec<(String, &'static str)> {
        let kind = |samples: &FlatSamples| match samples {
            FlatSamples::F16(_) => "half",
            FlatSamples::F32(_) => "float",
            FlatSamples::U32(_) => "uint",
        };
        (self.image.layer_data.channel_data.list.iter())
            .map(|c| (c.name.to_string(), kind(&c.sample_data)))
            .collect()
    }
}

/// Checks that `parts` are windows of one image (same hash, size, channels and compression) that
/// tile it without overlap or gap.
pub fn check_parts(parts: &[Part]) -> Result<()> {
    let first = &parts[0];
    for part in &parts[1..] {
        let pair = format!("{} and {}", first.path.display(), part.path.display());
        if part.image_hash != first.image_hash {
            return Err(refuse(format!(
                "{pair} are parts of different images (their image_hash differ: another scene, \
                 scene file, frame or option that changes pixels)"
            )));
        }
        if shared_header(part) != shared_header(first) {
            return Err(refuse(format!(
                "{pair} record different cameras or options in their quatrace.camera headers \
                 (beyond their windows and pixel checksums)"
            )));
        }
        if part.display != first.display
            || part.channel_kinds() != first.channel_kinds()
            || part.compression != first.compression
        {
            return Err(refuse(format!(
                "{pair} differ in image size, channels or compression"
            )));
        }
    }
    for (a, part) in parts.iter().enumerate() {
        if let Some(other) = parts[..a].iter().find(|o| o.window.overlaps(part.window)) {
            return Err(refuse(format!(
                "{} ({}) and {} ({}) overlap",
                other.path.display(),
                other.window,
                part.path.display(),
                part.window
            )));
        }
    }
    let (width, height) = first.display;
    let covered: u64 = parts.iter().map(|p| p.window.pixel_count() as u64).sum();
    let whole = u64::from(width) * u64::from(height);
    if covered < whole {
        return Err(refuse(format!(
            "the parts leave a gap: they cover {covered} of the {width}×{height} image's {whole} \
             pixels (first uncovered: {})",
            first_uncovered(parts, width, height)
        )));
    }
    Ok(())
}

/// A part's `quatrace.camera` text without the lines that differ between the parts of one image
/// (its window and pixel checksum).
fn shared_header(part: &Part) -> String {
    let own = [
        "window = ".to_string(),
        format!("{} = ", crate::film::PIXEL_CHECKSUM_KEY),
    ];
    (part.camera_text.lines())
        .filter(|line| !own.iter().any(|key| line.starts_with(key.as_str())))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The first pixel, row by row, in no part's window (the parts are known not to cover all).
fn first_uncovered(parts: &[Part], width: u32, height: u32) -> String {
    let mut row_starts: Vec<u32> = parts
        .iter()
        .flat_map(|p| [p.window.y0, p.window.y1])
        .collect();
    row_starts.push(0);
    row_starts.sort_unstable();
    row_starts.dedup();
    for &j in row_starts.iter().filter(|&&j| j < height) {
        let mut spans: Vec<(u32, u32)> = (parts.iter())
            .filter(|p| (p.window.y0..p.window.y1).contains(&j))
            .map(|p| (p.window.x0, p.window.x1))
            .collect();
        spans.sort_unstable();
        let mut i = 0;
        for (x0, x1) in spans {
            if x0 > i {
                break;
            }
            i = i.max(x1);
        }
        if i < width {
            return format!("pixel ({i}, {j})");
        }
    }
    "none".into()
}

/// Assembles checked parts into the whole image and writes it to `out`, atomically, with the
/// parts' header (its window the whole image), channels and compression: the same file, byte for
/// byte, as a whole render with the same options.
pub fn write_merged(parts: Vec<Part>, out: &Path) -> Result<()> {
    let (width, height) = parts[0].display;
    let full = Tile::full(width, height);
    let compression = parts[0].compression;
    let mut attributes: LayerAttributes = parts[0].image.layer_data.attributes.clone();
    let text = super::with_window(&parts[0].camera_text, full);
    attributes.other.insert(
        exr::prelude::Text::from("quatrace.camera"),
        exr::meta::attribute::AttributeValue::Text(exr::prelude::Text::from(text.as_str())),
    );
    let template = &parts[0].image.layer_data.channel_data.list;
    let pixels = full.pixel_count();
    let names: Vec<String> = template.iter().map(|c| c.name.to_string()).collect();
    let mut planes: Vec<FlatSamples> = (template.iter())
        .map(|c| match c.sample_data {
            FlatSamples::F16(_) => FlatSamples::F16(vec![Default::default(); pixels]),
            FlatSamples::F32(_) => FlatSamples::F32(vec![0.0; pixels]),
            FlatSamples::U32(_) => FlatSamples::U32(vec![0; pixels]),
        })
        .collect();
    for part in &parts {
        let source = &part.image.layer_data.channel_data.list;
        for (target, channel) in planes.iter_mut().zip(source) {
            copy_window(target, &channel.sample_data, part.window, width);
        }
    }
    let named = names.iter().map(String::as_str).zip(planes).collect();
    write_exr_channels(out, full, (width, height), named, attributes, compression)
}

/// Copies a window's rows into the same pixels of a whole image `width` wide.
fn copy_window(target: &mut FlatSamples, source: &FlatSamples, window: Tile, width: u32) {
    fn rows<T: Copy>(target: &mut [T], source: &[T], window: Tile, width: u32) {
        let w = window.width() as usize;
        for (row, j) in source.chunks_exact(w).zip(window.y0..window.y1) {
            let start = j as usize * width as usize + window.x0 as usize;
            target[start..start + w].copy_from_slice(row);
        }
    }
    match (target, source) {
        (FlatSamples::F16(t), FlatSamples::F16(s)) => rows(t, s, window, width),
        (FlatSamples::F32(t), FlatSamples::F32(s)) => rows(t, s, window, width),
        (FlatSamples::U32(t), FlatSamples::U32(s)) => rows(t, s, window, width),
        _ => unreachable!("check_parts compared the channels' types"),
    }
}
