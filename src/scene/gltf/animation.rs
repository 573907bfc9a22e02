//! glTF animation: the translation, rotation and weights channels of nodes, read and sampled,
//! and the tracks of the meshes and cameras below the animated nodes.

use super::error;
use super::morphs::MorphWeights;
use super::nodes::{local_placement, node_path, Placement};
use crate::quat::Quaternion;
use crate::scene::budget::bytes_of;
use crate::scene::{Key, LoadBudget, SceneError, Track};
use glam::DVec3;
use std::collections::HashMap;
use std::path::Path;

/// A node's animated translation or rotation: key times in seconds and values, LINEAR (lerp,
/// slerp) or STEP.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Sampler<T> {
    pub(super) times: Vec<f64>,
    pub(super) values: Vec<T>,
    pub(super) step: bool,
}

impl<T: Copy> Sampler<T> {
    /// The value at `time` seconds: the first or last key's before and after the keys, a key's own
    /// at its time.
    pub(super) fn at(&self, time: f64, lerp: impl Fn(T, T, f64) -> T) -> T {
        let after = self.times.partition_point(|&t| t <= time);
        match after {
            0 => self.values[0],
            n if n == self.times.len() => self.values[n - 1],
            n if self.step || self.times[n - 1] == time => self.values[n - 1],
            n => {
                let (t0, t1) = (self.times[n - 1], self.times[n]);
                lerp(self.values[n - 1], self.values[n], (time - t0) / (t1 - t0))
            }
        }
    }
}

/// The animated parts of one node.
#[derive(Clone, Debug, Default, PartialEq)]
pub(super) struct NodeChannels {
    pub(super) translation: Option<Sampler<DVec3>>,
    pub(super) rotation: Option<Sampler<Quaternion>>,
    /// The weights of its mesh's morph targets ([`MorphWeights`]).
    pub(super) weights: Option<MorphWeights>,
}

/// Every node's translation, rotation and morph target weights channels, by node index (scale
/// channels and CUBICSPLINE interpolation are warned about and left out), and the bytes reserved
/// for them (each channel's key times and values, before they are read).
pub(super) fn channels(
    file: &Path,
    document: &gltf::Document,
    buffers: &[Vec<u8>],
    warnings: &mut Vec<String>,
    budget: &mut LoadBudget,
) -> Result<(HashMap<usize, NodeChannels>, u64), SceneError> {
    use gltf::animation::util::ReadOutputs;
    use gltf::animation::Interpolation;
    let mut nodes: HashMap<usize, NodeChannels> = HashMap::new();
    let mut reserved = 0;
    for animation in document.animations() {
        for channel in animation.channels() {
            let at = format!(
                "animations[{}].channels[{}]",
                animation.index(),
                channel.index()
            );
            let interpolation = channel.sampler().interpolation();
            if interpolation == Interpolation::CubicSpline {
                warnings.push(format!(
                    "{}: {at}: CUBICSPLINE interpolation is not read; the channel is left out",
                    file.display()
                ));
                continue;
            }
            reserved += reserve_channel(file, &at, &channel, budget)?;
            let reader = channel.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
            let no_data = |what: &str| error(file, format!("{at}.sampler.{what}"), "has no data");
            let times: Vec<f64> = (reader.read_inputs().ok_or_else(|| no_data("input"))?)
                .map(f64::from)
                .collect();
            let increasing = times.windows(2).all(|w| w[0] < w[1]);
            if times.is_empty() || !times.iter().all(|t| t.is_finite()) || !increasing {
                return Err(error(
                    file,
                    format!("{at}.sampler.input"),
                    "key times must be finite and strictly increasing, and there must be one",
                ));
            }
            let step = interpolation == Interpolation::Step;
            let counted = |n: usize| {
                (n == times.len()).then_some(()).ok_or_else(|| {
                    let message = format!("has {n} values for {} key times", times.len());
                    error(file, format!("{at}.sampler.output"), message)
                })
            };
            let bad_value = |what: &str| error(file, format!("{at}.sampler.output"), what);
            let node = nodes.entry(channel.target().node().index()).or_default();
            match reader.read_outputs().ok_or_else(|| no_data("output"))? {
                ReadOutputs::Translations(values) => {
                    let values: Vec<DVec3> =
                        values.map(|v| DVec3::from(v.map(f64::from))).collect();
                    counted(values.len())?;
                    if !values.iter().all(|v| v.is_finite()) {
                        return Err(bad_value("holds a translation that is not finite"));
                    }
                    node.translation = Some(Sampler {
                        times,
                        values,
                        step,
                    });
                }
                ReadOutputs::Rotations(values) => {
                    let values = values.into_f32();
                    let mut rotations = Vec::with_capacity(values.len());
                    for q in values {
                        let q = Quaternion::from_xyzw(q.map(f64::from)).normalized();
                        rotations.push(
                            q.ok_or_else(|| bad_value("holds a zero or non-finite rotation"))?,
                        );
                    }
                    counted(rotations.len())?;
                    node.rotation = Some(Sampler {
                        times,
                        values: rotations,
                        step,
                    });
                }
                ReadOutputs::MorphTargetWeights(values) => {
                    let target = channel.target().node();
                    let weights = MorphWeights::read(file, &at, &target, times, step, values)?;
                    node.weights = Some(weights);
                }
                _ => warnings.push(format!(
                    "{}: {at}: only translation, rotation and weights are animated; this channel \
                     is left out",
                    file.display()
                )),
            }
        }
    }
    Ok((nodes, reserved))
}

/// Reserves what reading `channel` (at `at`) takes, from its accessors' counts: its key times
/// and, for a translation, a rotation or morph target weights, its values. Returns the bytes
/// reserved.
pub(super) fn reserve_channel(
    file: &Path,
    at: &str,
    channel: &gltf::animation::Channel,
    budget: &mut LoadBudget,
) -> Result<u64, SceneError> {
    use gltf::animation::Property;
    use std::mem::size_of;
    let value = match channel.target().property() {
        Property::Translation => size_of::<DVec3>(),
        Property::Rotation => size_of::<Quaternion>(),
        // Each weight, and (at most one a value) which keys hold ([`MorphWeights`]).
        Property::MorphTargetWeights => MorphWeights::BYTES_PER_VALUE,
        _ => 0,
    };
    let sampler = channel.sampler();
    let (keys, values) = (sampler.input().count(), sampler.output().count());
    let bytes = (keys.saturating_mul(size_of::<f64>()) as u64)
        .saturating_add(values.saturating_mul(value) as u64);
    let what = format!("reading its {keys} key times and {values} values");
    budget.reserve(file, at, &what, bytes)?;
    Ok(bytes)
}

/// The most keys one track may have (a STEP channel is sampled at every frame).
pub(super) const MAX_KEYS: usize = 1_000_000;

/// Turns the animated nodes above a mesh or camera into its track.
pub(super) struct Animator<'a> {
    pub(super) file: &'a Path,
    /// The document's nodes, by index.
    pub(super) nodes: Vec<gltf::Node<'a>>,
    /// Each node's parent in the scene walked.
    pub(super) parents: Vec<Option<usize>>,
    pub(super) channels: &'a HashMap<usize, NodeChannels>,
    pub(super) fps: f64,
}

impl Animator<'_> {
    /// The track of the object at `node`: a key at every key time of the animated nodes from the
    /// scene's root down to it, and at every frame where one of them steps, each the world pose
    /// composed there; `None` if none of them moves. At those times the pose is exactly the
    /// file's; between them the track interpolates the composed poses, which is the file's too
    /// when one node moves and nothing below it is offset.
    pub(super) fn track(
        &self,
        node: usize,
        budget: &mut LoadBudget,
    ) -> Result<Option<Track>, SceneError> {
        let path = self.path_to(node);
        let path = &path[..];
        let animated: Vec<&NodeChannels> =
            path.iter().filter_map(|n| self.channels.get(n)).collect();
        if animated.is_empty() {
            return Ok(None);
        }
        let samplers: Vec<(&[f64], bool)> = (animated.iter())
            .flat_map(|c| {
                let t = c.translation.as_ref().map(|s| (&s.times[..], s.step));
                let r = c.rotation.as_ref().map(|s| (&s.times[..], s.step));
                t.into_iter().chain(r)
            })
            .collect();
        let frames = self.step_frames(&samplers)?;
        let count = samplers.iter().map(|(times, _)| times.len()).sum::<usize>()
            + frames.clone().map_or(0, Iterator::count);
        // The key times gathered, then a key for each distinct one.
        let bytes = (count * (std::mem::size_of::<f64>() + std::mem::size_of::<Key>())) as u64;
        let what = format!("its animation track of up to {count} keys");
        budget.reserve(self.file, node_path(&self.nodes[node]), &what, bytes)?;
        let mut times = Vec::with_capacity(count);
        for (key_times, _) in &samplers {
            times.extend_from_slice(key_times);
        }
        times.extend(frames.into_iter().flatten().map(|f| f as f64 / self.fps));
        times.sort_by(f64::total_cmp);
        times.dedup();
        if times.len() > MAX_KEYS {
            return Err(error(
                self.file,
                "animations",
                format!("more than {MAX_KEYS} keys for one object"),
            ));
        }
        let mut keys = Vec::with_capacity(times.len());
        for &time in &times {
            let placement = self.placement_at(path, time)?;
            keys.push(Key {
                frame: time * self.fps,
                position: placement.translation,
                rotation: placement.rotation,
            });
        }
        budget.release(bytes - bytes_of(&keys, keys.len() as u64));
        Ok(Track::new(keys))
    }

    /// The nodes from the scene's root down to `node`.
    fn path_to(&self, node: usize) -> Vec<usize> {
        let mut path: Vec<usize> =
            std::iter::successors(Some(node), |&n| self.parents[n]).collect();
        path.reverse();
        path
    }

    /// The whole frames from the first key time of `samplers` (key times, each strictly
    /// increasing, and whether it steps) to the last, at which a STEP sampler among them is
    /// keyed; `None` if none steps.
    fn step_frames(
        &self,
        samplers: &[(&[f64], bool)],
    ) -> Result<Option<std::ops::RangeInclusive<i64>>, SceneError> {
        if !samplers.iter().any(|&(_, step)| step) {
            return Ok(None);
        }
        let (first, last) = (samplers.iter())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (times, _)| {
                (a.min(times[0]), b.max(times[times.len() - 1]))
            });
        let frames = ((first * self.fps).ceil() as i64)..=((last * self.fps).floor() as i64);
        if frames.clone().count() > MAX_KEYS {
            return Err(error(
                self.file,
                "animations",
                format!("a STEP animation over more than {MAX_KEYS} frames"),
            ));
        }
        Ok(Some(frames))
    }

    /// The world placement of the end of `path` at `time` seconds.
    fn placement_at(&self, path: &[usize], time: f64) -> Result<Placement, SceneError> {
        let mut placement = Placement::IDENTITY;
        for &n in path {
            let node = &self.nodes[n];
            let mut local = local_placement(self.file, node)?;
            if let Some(channels) = self.channels.get(&n) {
                if let Some(t) = &channels.translation {
                    local.translation = t.at(time, |a, b, u| a.lerp(b, u));
                }
                if let Some(r) = &channels.rotation {
                    local.rotation = r.at(time, |a, b, u| a.slerp(b, u));
                }
            }
            placement = placement.then(&local).ok_or_else(|| {
                let message = "an ancestor's non-uniform scale and this node's animated rotation \
                               make a shear";
                error(self.file, node_path(node), message)
            })?;
        }
        Ok(placement)
    }
}
