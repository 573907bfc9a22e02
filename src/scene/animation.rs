//! Key-frame animation: tracks of (frame, position, rotation) keys for the camera and instances,
//! positions interpolated linearly and rotations by slerp (docs/math.md) — never matrices or angles.

use super::gltf::Deformation;
use crate::quat::Quaternion;
use glam::DVec3;

/// One key: at `frame`, the camera's position or an instance's translation, and the rotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Key {
    /// The key's frame number.
    pub frame: f64,
    /// The position (camera) or translation (instance) at the key.
    pub position: DVec3,
    /// A unit quaternion.
    pub rotation: Quaternion,
}

/// The keys of one animated object, in strictly increasing frame order (at least one).
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    keys: Vec<Key>,
}

impl Track {
    /// A track from keys in strictly increasing frame order, or `None` if there are none or the
    /// order is wrong.
    pub fn new(keys: Vec<Key>) -> Option<Self> {
        let increasing = keys.windows(2).all(|w| w[0].frame < w[1].frame);
        (!keys.is_empty() && increasing).then_some(Self { keys })
    }

    /// The position and rotation at `frame`: before the first key and after the last, the nearest
    /// key holds; between keys `a` and `b`, with `u = (frame − a.frame)/(b.frame − a.frame)`, the
    /// position is `(1 − u)·a + u·b` and the rotation `Slerp(a, b, u)`; at a key's frame, that
    /// key exactly (a slerp at `u = 0` may round it by an ulp, and a frame's pose decides its image
    /// hash).
    pub fn at(&self, frame: f64) -> (DVec3, Quaternion) {
        let after = self.keys.partition_point(|k| k.frame <= frame);
        let pose = |k: &Key| (k.position, k.rotation);
        match after {
            0 => pose(&self.keys[0]),
            n if n == self.keys.len() => pose(&self.keys[n - 1]),
            n if self.keys[n - 1].frame == frame => pose(&self.keys[n - 1]),
            n => {
                let (a, b) = (&self.keys[n - 1], &self.keys[n]);
                let u = (frame - a.frame) / (b.frame - a.frame);
                (
                    a.position.lerp(b.position, u),
                    a.rotation.slerp(b.rotation, u),
                )
            }
        }
    }

    /// The keys' positions.
    pub fn positions(&self) -> impl Iterator<Item = DVec3> + '_ {
        self.keys.iter().map(|k| k.position)
    }

    /// How many keys the track has.
    pub fn key_count(&self) -> usize {
        self.keys.len()
    }

    /// The first and last key frames.
    pub fn frames(&self) -> (f64, f64) {
        (self.keys[0].frame, self.keys[self.keys.len() - 1].frame)
    }
}

/// A scene's tracks: the camera's, and those of the instances that move (by instance index).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Animation {
    /// The camera's track, if it moves.
    pub camera: Option<Track>,
    /// The moving instances' tracks.
    pub instances: InstanceTracks,
    /// The meshes whose vertices move (glTF skins and morph targets), each posing itself.
    pub deformations: Vec<Deformation>,
}

/// The tracks of the instances that move, each with its instance index.
pub type InstanceTracks = Vec<(usize, Track)>;

impl Animation {
    /// Whether nothing moves.
    pub fn is_empty(&self) -> bool {
        self.camera.is_none() && self.instances.is_empty() && self.deformations.is_empty()
    }

    /// The meshes whose vertices the animation poses (by index), which change from frame to frame.
    pub fn posed_meshes(&self) -> Vec<usize> {
        self.deformations.iter().map(|d| d.mesh).collect()
    }

    /// How many keys all the tracks have together.
    pub fn key_count(&self) -> usize {
        let instances = self.instances.iter().map(|(_, track)| track.key_count());
        self.camera
            .iter()
            .map(Track::key_count)
            .chain(instances)
            .sum()
    }

    /// The frames from the earliest key to the latest, or `None` for a still scene.
    pub fn frames(&self) -> Option<(f64, f64)> {
        self.camera
            .iter()
            .chain(self.instances.iter().map(|(_, track)| track))
            .map(Track::frames)
            .chain(self.deformations.iter().filter_map(Deformation::frames))
            .reduce(|(lo, hi), (a, b)| (lo.min(a), hi.max(b)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn key(frame: f64, x: f64, angle_deg: f64) -> Key {
        Key {
            frame,
            position: DVec3::new(x, 0.0, 0.0),
            rotation: Quaternion::from_axis_angle(DVec3::Y, angle_deg.to_radians()),
        }
    }

    fn track() -> Track {
        Track::new(vec![
            key(0.0, 0.0, 0.0),
            key(24.0, 1.0, 90.0),
            key(30.0, 4.0, 90.0),
        ])
        .unwrap()
    }

    #[test]
    fn keys_hold_outside_their_range_and_interpolate_inside() {
        let track = track();
        assert_eq!(track.at(-5.0), (DVec3::ZERO, key(0.0, 0.0, 0.0).rotation));
        assert_eq!(track.at(0.0), (DVec3::ZERO, key(0.0, 0.0, 0.0).rotation));
        assert_eq!(track.at(99.0).0, DVec3::new(4.0, 0.0, 0.0));
        let (position, rotation) = track.at(12.0);
        assert_eq!(position, DVec3::new(0.5, 0.0, 0.0));
        // Halfway in time is halfway in angle: 45° about Y.
        let expected = Quaternion::from_axis_angle(DVec3::Y, 45f64.to_radians());
        assert!((rotation.dot(expected) - 1.0).abs() < 1e-15, "{rotation:?}");
        assert_eq!(track.at(27.0).1, key(0.0, 0.0, 90.0).rotation);
        assert_eq!(track.frames(), (0.0, 30.0));
    }

    #[test]
    fn keys_must_be_in_increasing_frame_order() {
        assert!(Track::new(Vec::new()).is_none());
        assert!(Track::new(vec![key(3.0, 0.0, 0.0), key(3.0, 1.0, 0.0)]).is_none());
        assert!(Track::new(vec![key(3.0, 0.0, 0.0), key(1.0, 1.0, 0.0)]).is_none());
    }

    #[test]
    fn the_animation_spans_every_track() {
        let animation = Animation {
            camera: Track::new(vec![key(2.0, 0.0, 0.0), key(10.0, 0.0, 0.0)]),
            instances: vec![(3, track())],
            deformations: Vec::new(),
        };
        assert_eq!(animation.frames(), Some((0.0, 30.0)));
        assert_eq!(animation.key_count(), 2 + 3);
        assert_eq!(Animation::default().frames(), None);
    }

    proptest! {
        /// Every interpolated orientation is a unit quaternion, whatever the keys' rotations.
        #[test]
        fn interpolated_rotations_are_unit(
            angles in proptest::collection::vec(-360.0..360.0f64, 2..6),
            axis in proptest::array::uniform3(-1.0..1.0f64),
            frame in -10.0..60.0f64,
        ) {
            let axis = DVec3::from(axis).try_normalize().unwrap_or(DVec3::X);
            let keys = angles
                .iter()
                .enumerate()
                .map(|(k, &a)| Key {
                    frame: 10.0 * k as f64,
                    position: DVec3::ZERO,
                    rotation: Quaternion::from_axis_angle(axis, a.to_radians()),
                })
                .collect();
            let (_, q) = Track::new(keys).unwrap().at(frame);
            prop_assert!((q.norm() - 1.0).abs() <= 1e-14);
        }
    }
}
