//! glTF cameras: the one looked through, chosen by name or index, and its projection.

use super::error;
use super::nodes::{CameraNode, Placement};
use super::CameraChoice;
use crate::scene::SceneError;
use std::path::Path;

/// The camera looked through: its placement, `yfov`, aspect ratio and node index.
pub(super) type ChosenCamera = (Placement, f64, Option<f64>, usize);

/// The camera to look through: its placement, `yfov` and aspect ratio; `None` when the file has
/// no camera node (the framing camera is used).
pub(super) fn choose_camera(
    file: &Path,
    document: &gltf::Document,
    cameras: &[CameraNode],
    choice: &CameraChoice,
) -> Result<Option<ChosenCamera>, SceneError> {
    let names = || {
        let listed: Vec<String> = (document.cameras())
            .map(|c| format!("{} ({})", c.index(), c.name().unwrap_or("unnamed")))
            .collect();
        if listed.is_empty() {
            "none".to_string()
        } else {
            listed.join(", ")
        }
    };
    let found = match choice {
        CameraChoice::First => cameras.first(),
        CameraChoice::Named(wanted) => {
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
            if found.is_none() {
                return Err(error(
                    file,
                    "cameras",
                    format!("camera {wanted}: no camera node of the default scene is named or numbered so (cameras: {})", names()),
                ));
            }
            found
        }
    };
    let Some((placement, index, node)) = found.cloned() else {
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
            Ok(Some((
                placement,
                yfov,
                p.aspect_ratio().map(f64::from),
                node,
            )))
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
