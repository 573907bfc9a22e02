//! glTF cameras: the one looked through, chosen by name or index (by default the first
//! perspective one), its projection and the image size its aspect ratio asks for.

use super::error;
use super::nodes::{CameraNode, Placement};
use super::{CameraChoice, DEFAULT_WIDTH};
use crate::scene::{SceneError, MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE};
use std::path::Path;

/// The camera looked through: its placement, `yfov`, image size and node index.
pub(super) type ChosenCamera = (Placement, f64, (u32, u32), usize);

/// The camera to look through: its placement, `yfov` and image size; `None` when the file has
/// no camera node, or by default ([`CameraChoice::First`]) none that is perspective (the framing
/// camera is used). Orthographic cameras skipped by default are warned about; one chosen by
/// name or index is an error.
pub(super) fn choose_camera(
    file: &Path,
    document: &gltf::Document,
    cameras: &[CameraNode],
    choice: &CameraChoice,
    warnings: &mut Vec<String>,
) -> Result<Option<ChosenCamera>, SceneError> {
    let perspective: Vec<bool> = (document.cameras())
        .map(|c| matches!(c.projection(), gltf::camera::Projection::Perspective(_)))
        .collect();
    let is_perspective = |c: usize| perspective[c];
    let found = match choice {
        CameraChoice::First => {
            let found = cameras.iter().find(|&&(_, c, _)| is_perspective(c));
            let skipped = cameras.iter().take_while(|&&(_, c, _)| !is_perspective(c));
            for &(_, c, node) in skipped {
                warnings.push(format!(
                    "{}: cameras[{c}] (at nodes[{node}]) is orthographic; quatrace's cameras are \
                     perspective sandwiches, so it is passed over for {}",
                    file.display(),
                    if found.is_some() {
                        "the first perspective camera"
                    } else {
                        "the framing camera"
                    }
                ));
            }
            found
        }
        CameraChoice::Named(wanted) => Some(named(file, document, cameras, wanted)?),
    };
    let Some(&(placement, index, node)) = found else {
        return Ok(None);
    };
    let camera = document.cameras().nth(index).expect("checked index");
    let at = format!("cameras[{index}]");
    match camera.projection() {
        gltf::camera::Projection::Perspective(p) => {
            let yfov = f64::from(p.yfov());
            if !(yfov > 0.0 && yfov < std::f64::consts::PI) {
                return Err(error(
                    file,
                    format!("{at}.perspective.yfov"),
                    format!("must be in (0, π), got {yfov}"),
                ));
            }
            let size = image_size(p.aspect_ratio().map(f64::from))
                .map_err(|why| error(file, format!("{at}.perspective.aspectRatio"), why))?;
            Ok(Some((placement, yfov, size, node)))
        }
        gltf::camera::Projection::Orthographic(_) => Err(error(
            file,
            at,
            format!(
                "'{}' is orthographic; quatrace's cameras are perspective sandwiches",
                camera.name().unwrap_or("unnamed")
            ),
        )),
    }
}

/// The camera node `wanted` names: by camera index, camera name or node name.
fn named<'c>(
    file: &Path,
    document: &gltf::Document,
    cameras: &'c [CameraNode],
    wanted: &str,
) -> Result<&'c CameraNode, SceneError> {
    let node_name = |n: usize| {
        document
            .nodes()
            .nth(n)
            .and_then(|n| n.name().map(str::to_string))
    };
    let camera_name = |c: usize| {
        document
            .cameras()
            .nth(c)
            .and_then(|c| c.name().map(str::to_string))
    };
    let by_index = wanted.parse::<usize>().ok();
    let found = cameras.iter().find(|&&(_, c, node)| {
        Some(c) == by_index
            || camera_name(c).as_deref() == Some(wanted)
            || node_name(node).as_deref() == Some(wanted)
    });
    found.ok_or_else(|| {
        let listed: Vec<String> = (document.cameras())
            .map(|c| format!("{} ({})", c.index(), c.name().unwrap_or("unnamed")))
            .collect();
        let names = if listed.is_empty() {
            "none".to_string()
        } else {
            listed.join(", ")
        };
        error(
            file,
            "cameras",
            format!("camera {wanted}: no camera node of the default scene is named or numbered so (cameras: {names})"),
        )
    })
}

/// The image size a camera's aspect ratio asks for: [`DEFAULT_WIDTH`] wide and as high as the
/// ratio makes it (4:3 without one), within [`MAX_IMAGE_SIDE`] and [`MAX_IMAGE_PIXELS`].
fn image_size(aspect: Option<f64>) -> Result<(u32, u32), String> {
    let aspect = aspect.filter(|a| *a > 0.0).unwrap_or(4.0 / 3.0);
    let height = (f64::from(DEFAULT_WIDTH) / aspect).round().max(1.0);
    let pixels = height * f64::from(DEFAULT_WIDTH);
    if height > f64::from(MAX_IMAGE_SIDE) || pixels > MAX_IMAGE_PIXELS as f64 {
        return Err(format!(
            "{aspect} makes an image {DEFAULT_WIDTH} wide and {height} high, beyond the largest \
             side {MAX_IMAGE_SIDE} or {MAX_IMAGE_PIXELS} pixels"
        ));
    }
    Ok((DEFAULT_WIDTH, height as u32))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The derived height is the width over the ratio, rounded, and refused past the image limits
    /// (0.01 asks for 64000 rows, 1e-30 for more than any integer).
    #[test]
    fn the_aspect_ratio_gives_the_height_within_the_image_limits() {
        assert_eq!(image_size(None), Ok((640, 480)));
        assert_eq!(image_size(Some(2.0)), Ok((640, 320)));
        assert_eq!(image_size(Some(1e9)), Ok((640, 1)));
        assert_eq!(image_size(Some(640.0 / 32768.0)), Ok((640, 32768)));
        for aspect in [0.01, 1e-30, 640.0 / 32769.0] {
            assert!(image_size(Some(aspect)).is_err(), "{aspect}");
        }
    }
}
