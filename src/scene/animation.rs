//! Key-frame animation: tracks of (frame, position, rotation) keys for the camera and instances,
//! and for an affine instance (glTF's non-uniform scale above a rotation) its scale and inner
//! rotation too; positions and scales interpolated linearly and rotations by slerp (docs/math.md)
//! — never matrices or angles.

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
    /// An affine instance's scale and inner rotation at the key; `None` for a rigid key (the
    /// instance keeps its own scale).
    pub shape: Option<Shape>,
}

/// The scale `S` and inner rotation `q_v` of an affine instance (`T + q (S ⊙ (q_v p q_v*)) q*`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shape {
    /// Per-axis scale `S`.
    pub scale: DVec3,
    /// Unit quaternion `q_v`.
    pub inner: Quaternion,
}

/// The keys of one animated object, in strictly increasing frame order (at least one).
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    keys: Vec<Key>,
}

impl Track {
    /// A track from keys in strictly increasing frame order, all with a shape or none, or `None`
    /// if there are none, the order is wrong or some have a shape and some not.
    pub fn new(keys: Vec<Key>) -> Option<Self> {
        let increasing = keys.windows(2).all(|w| w[0].frame < w[1].frame);
        let shaped = keys.first().is_some_and(|k| k.shape.is_some());
        let alike = keys.iter().all(|k| k.shape.is_some() == shaped);
        (!keys.is_empty() && increasing && alike).then_some(Self { keys })
    }

    /// The key at or before `frame` (the first before the first), and the next key with the
    /// fraction `u = (frame − a.frame)/(b.frame − a.frame)` when `frame` lies strictly between.
    fn locate(&self, frame: f64) -> (&Key, Option<(&Key, f64)>) {
        let after = self.keys.partition_point(|k| k.frame <= frame);
        match after {
            0 => (&self.keys[0], None),
            n if n == self.keys.len() => (&self.keys[n - 1], None),
            n if self.keys[n - 1].frame == frame => (&self.keys[n - 1], None),
            n => {
                let (a, b) = (&self.keys[n - 1], &self.keys[n]);
                (a, Some((b, (frame - a.frame) / (b.frame - a.frame))))
            }
        }
    }

    /// The position and rotation at `frame`: before the first key and after the last, the nearest
    /// key holds; between keys `a` and `b`, with `u = (frame − a.frame)/(b.frame − a.frame)`, the
    /// position is `(1 − u)·a + u·b` and the rotation `Slerp(a, b, u)`; at a key's frame, that
    /// key exactly (a slerp at `u = 0` may round it by an ulp, and a frame's pose decides its image
    /// hash).
    pub fn at(&self, frame: f64) -> (DVec3, Quaternion) {
        match self.locate(frame) {
            (a, None) => (a.position, a.rotation),
            (a, Some((b, u))) => (
                a.position.lerp(b.position, u),
                a.rotation.slerp(b.rotation, u),
            ),
        }
    }

    /// The shape at `frame` of a track whose keys have one (`None` otherwise), as [`Self::at`]:
    /// a key's own at its frame, the scale `(1 − u)·a + u·b` and the inner rotation
    /// `Slerp(a, b, u)` between keys.
    pub fn shape_at(&self, frame: f64) -> Option<Shape> {
        let (a, next) = self.locate(frame);
        let shape = a.shape?;
        Some(match next.and_then(|(b, u)| Some((b.shape?, u))) {
            None => shape,
            Some((to, u)) => Shape {
                scale: shape.scale.lerp(to.scale, u),
                inner: shape.inner.slerp(to.inner, u),
            },
        })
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
            shape: None,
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

    /// An affine track's shape is each key's own at its frame, its scale lerped and its inner
    /// rotation slerped between; a rigid track has none, and a track may not mix the two.
    #[test]
    fn shapes_hold_at_keys_and_interpolate_between() {
        let shaped = |frame: f64, sy: f64, angle_deg: f64| Key {
            shape: Some(Shape {
                scale: DVec3::new(1.0, sy, 1.0),
                inner: Quaternion::from_axis_angle(DVec3::Z, angle_deg.to_radians()),
            }),
            ..key(frame, 0.0, 0.0)
        };
        let (a, b) = (shaped(0.0, 2.0, 0.0), shaped(10.0, 4.0, 90.0));
        let track = Track::new(vec![a, b]).unwrap();
        assert_eq!(track.shape_at(0.0), a.shape);
        assert_eq!(track.shape_at(10.0), b.shape);
        assert_eq!(track.shape_at(-3.0), a.shape);
        let half = track.shape_at(5.0).unwrap();
        assert_eq!(half.scale, DVec3::new(1.0, 3.0, 1.0));
        let expected = Quaternion::from_axis_angle(DVec3::Z, 45f64.to_radians());
        assert!((half.inner.dot(expected) - 1.0).abs() < 1e-15);
        assert_eq!(self::track().shape_at(5.0), None);
        assert!(Track::new(vec![a, key(20.0, 0.0, 0.0)]).is_none());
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
                    shape: None,
                })
                .collect();
            let (_, q) = Track::new(keys).unwrap().at(frame);
            prop_assert!((q.norm() - 1.0).abs() <= 1e-14);
        }
    }
}
