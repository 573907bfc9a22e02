//! glTF animation: the translation, rotation, scale and weights channels of nodes, read and
//! sampled, and the tracks of the meshes and cameras below the animated nodes.

use super::error;
use super::morphs::MorphWeights;
use super::nodes::{local_pose, node_path, Pose, SMALLEST_SCALE};
use crate::quat::Quaternion;
use crate::scene::budget::bytes_of;
use crate::scene::{Key, LoadBudget, SceneError, Shape, Track, MAX_COORDINATE};
use glam::DVec3;
use std::collections::HashMap;
use std::path::Path;

/// A node's animated translation, rotation, scale or morph target weights: key times in seconds
/// and values, LINEAR (lerp, slerp) or STEP, and the channel it is read from
/// (`animations[a].channels[c]`).
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Sampler<T> {
    pub(super) channel: String,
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
    pub(super) scale: Option<Sampler<DVec3>>,
    /// The weights of its mesh's morph targets ([`MorphWeights`]).
    pub(super) weights: Option<MorphWeights>,
}

/// An accessor's `VEC3` values in `f64`.
fn vectors(values: impl Iterator<Item = [f32; 3]>) -> Vec<DVec3> {
    values.map(|v| DVec3::from(v.map(f64::from))).collect()
}

/// Every node's translation, rotation, scale and morph target weights channels, by node index
/// (scale channels with a zero key and CUBICSPLINE interpolation are warned about and left out),
/// and the bytes reserved for them (each channel's key times and values, before they are read).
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
                    let values = vectors(values);
                    counted(values.len())?;
                    if !values.iter().all(|v| v.is_finite()) {
                        return Err(bad_value("holds a translation that is not finite"));
                    }
                    node.translation = Some(Sampler {
                        channel: at,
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
                        channel: at,
                        times,
                        values: rotations,
                        step,
                    });
                }
                ReadOutputs::Scales(values) => {
                    let values = vectors(values);
                    counted(values.len())?;
                    if !values.iter().all(|v| v.is_finite()) {
                        return Err(bad_value("holds a scale that is not finite"));
                    }
                    if values
                        .iter()
                        .any(|v| !(v.abs().min_element() >= SMALLEST_SCALE))
                    {
                        warnings.push(format!(
                            "{}: {at}: a scale key is zero (an instance cannot be singular); this \
                             channel is left out",
                            file.display()
                        ));
                        continue;
                    }
                    node.scale = Some(Sampler {
                        channel: at,
                        times,
                        values,
                        step,
                    });
                }
                ReadOutputs::MorphTargetWeights(values) => {
                    let target = channel.target().node();
                    let weights = MorphWeights::read(file, &at, &target, times, step, values)?;
                    node.weights = Some(weights);
                }
            }
        }
    }
    Ok((nodes, reserved))
}

/// Reserves what reading `channel` (at `at`) takes, from its accessors' counts: its key times
/// and, for a translation, a rotation, a scale or morph target weights, its values. Returns the
/// bytes reserved.
pub(super) fn reserve_channel(
    file: &Path,
    at: &str,
    channel: &gltf::animation::Channel,
    budget: &mut LoadBudget,
) -> Result<u64, SceneError> {
    use gltf::animation::Property;
    use std::mem::size_of;
    let value = match channel.target().property() {
        Property::Translation | Property::Scale => size_of::<DVec3>(),
        Property::Rotation => size_of::<Quaternion>(),
        // Each weight, and (at most one a value) which keys hold ([`MorphWeights`]).
        Property::MorphTargetWeights => MorphWeights::BYTES_PER_VALUE,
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

/// What a track moves: an instance (its whole world transform) or a camera (its rigid part).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Tracked {
    Instance,
    Camera,
}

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
    /// composed there (an instance's whole, with its scale and inner rotation when a pose is
    /// affine; a camera's rigid part); `None` if none of them moves. At those times the pose is
    /// exactly the file's; between them the track interpolates the composed poses, which is the
    /// file's too when one node moves and nothing below it is offset.
    pub(super) fn track(
        &self,
        node: usize,
        tracked: Tracked,
        budget: &mut LoadBudget,
    ) -> Result<Option<Track>, SceneError> {
        let path = self.path_to(node);
        let path = &path[..];
        let animated: Vec<&NodeChannels> =
            path.iter().filter_map(|n| self.channels.get(n)).collect();
        if animated.is_empty() {
            return Ok(None);
        }
        let samplers: Vec<SamplerTimes> = (animated.iter())
            .flat_map(|c| {
                let t = c.translation.as_ref().map(Sampler::key_times);
                let r = c.rotation.as_ref().map(Sampler::key_times);
                let s = c.scale.as_ref().map(Sampler::key_times);
                t.into_iter().chain(r).chain(s)
            })
            .collect();
        let frames = self.step_frames(&samplers)?;
        let count = samplers.iter().map(|s| s.times.len()).sum::<usize>()
            + frames.as_ref().map_or(0, |f| f.count);
        // The key times gathered, then a key for each distinct one.
        let bytes = (count * (std::mem::size_of::<f64>() + std::mem::size_of::<Key>())) as u64;
        let at = node_path(&self.nodes[node]);
        let what = format!("its animation track of up to {count} keys");
        budget.reserve(self.file, &at, &what, bytes)?;
        let mut times = Vec::with_capacity(count);
        for sampler in &samplers {
            times.extend_from_slice(sampler.times);
        }
        times.extend(
            frames
                .iter()
                .flat_map(StepFrames::frames)
                .map(|f| f / self.fps),
        );
        times.sort_by(f64::total_cmp);
        times.dedup();
        if times.len() > MAX_KEYS {
            return Err(error(
                self.file,
                "animations",
                format!("more than {MAX_KEYS} keys for one object"),
            ));
        }
        // Each key with its shape, kept only if some pose is affine or a scale moves (a rigid
        // track's keys are as they were: translation and rotation).
        let mut affine = animated.iter().any(|c| c.scale.is_some());
        let mut keys = Vec::with_capacity(times.len());
        for &time in &times {
            let pose = self.pose_at(path, time)?;
            affine |= matches!(pose, Pose::Affine(_));
            let key = key_of(&pose, time * self.fps, tracked).ok_or_else(|| {
                let message = format!(
                    "at {time} s of its animation its world transform is singular or places it \
                     beyond the supported coordinate magnitude {MAX_COORDINATE:e}"
                );
                error(self.file, &at, message)
            })?;
            keys.push(key);
        }
        if !affine {
            keys.iter_mut().for_each(|k| k.shape = None);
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

    /// The whole frames from the first key time of `samplers` to the last, at which a STEP sampler
    /// among them is keyed; `None` if none steps. Counted in `f64` (key times may be ±1e30): an
    /// error naming the channels keyed first and last when they are more than [`MAX_KEYS`].
    fn step_frames(&self, samplers: &[SamplerTimes]) -> Result<Option<StepFrames>, SceneError> {
        if !samplers.iter().any(|s| s.step) {
            return Ok(None);
        }
        let first = (samplers.iter())
            .min_by(|a, b| a.times[0].total_cmp(&b.times[0]))
            .expect("a sampler steps");
        let last = (samplers.iter())
            .max_by(|a, b| a.times[a.times.len() - 1].total_cmp(&b.times[b.times.len() - 1]))
            .expect("a sampler steps");
        let from = (first.times[0] * self.fps).ceil();
        let to = (last.times[last.times.len() - 1] * self.fps).floor();
        let count = (to - from + 1.0).max(0.0);
        if !(count <= MAX_KEYS as f64) {
            let channels = if first.channel == last.channel {
                first.channel.to_string()
            } else {
                format!("{} and {}", first.channel, last.channel)
            };
            return Err(error(
                self.file,
                format!("{}.sampler.input", first.channel),
                format!(
                    "a STEP animation over {count:e} frames at {} frames a second (key times of \
                     {channels}), more than {MAX_KEYS}",
                    self.fps
                ),
            ));
        }
        Ok(Some(StepFrames {
            from,
            count: count as usize,
        }))
    }

    /// The local transform of node `n` at `time` seconds: its own, with its animated translation,
    /// rotation and scale (lerped, slerped, lerped) in place of its TRS's.
    pub(super) fn local_at(&self, n: usize, time: f64) -> Result<Pose, SceneError> {
        let local = local_pose(self.file, &self.nodes[n])?;
        let Some(channels) = self.channels.get(&n) else {
            return Ok(local);
        };
        let Pose::Placed(mut local) = local else {
            // A node with a matrix is not animated (glTF 2.0 §5.25: a targeted node has TRS).
            return Ok(local);
        };
        if let Some(t) = &channels.translation {
            local.translation = t.at(time, |a, b, u| a.lerp(b, u));
        }
        if let Some(r) = &channels.rotation {
            local.rotation = r.at(time, |a, b, u| a.slerp(b, u));
        }
        if let Some(s) = &channels.scale {
            local.scale = s.at(time, |a, b, u| a.lerp(b, u));
        }
        Ok(Pose::Placed(local))
    }

    /// The world transform of the end of `path` at `time` seconds.
    fn pose_at(&self, path: &[usize], time: f64) -> Result<Pose, SceneError> {
        let mut pose = Pose::IDENTITY;
        for &n in path {
            pose = pose.then(&self.local_at(n, time)?);
        }
        Ok(pose)
    }
}

/// A sampler's key times, whether it steps, and its channel.
struct SamplerTimes<'a> {
    times: &'a [f64],
    step: bool,
    channel: &'a str,
}

impl<T> Sampler<T> {
    fn key_times(&self) -> SamplerTimes<'_> {
        SamplerTimes {
            times: &self.times,
            step: self.step,
            channel: &self.channel,
        }
    }
}

/// `count` whole frames from frame `from` on.
struct StepFrames {
    from: f64,
    count: usize,
}

impl StepFrames {
    fn frames(&self) -> impl Iterator<Item = f64> + '_ {
        (0..self.count).map(|k| self.from + k as f64)
    }
}

/// The key at `frame` of a pose: an instance's translation, rotation, scale and inner rotation
/// (the identity for a placement); a camera's rigid part. `None` when the pose is singular or its
/// translation beyond [`MAX_COORDINATE`].
fn key_of(pose: &Pose, frame: f64, tracked: Tracked) -> Option<Key> {
    let (translation, rotation, shape) = match tracked {
        Tracked::Instance => {
            let instance = pose.instance()?;
            let shape = Shape {
                scale: instance.scale,
                inner: instance.inner.unwrap_or(Quaternion::IDENTITY),
            };
            (instance.translation, instance.rotation, Some(shape))
        }
        Tracked::Camera => {
            let (rigid, _) = pose.rigid()?;
            (rigid.translation, rigid.rotation, None)
        }
    };
    (translation.abs().max_element() <= MAX_COORDINATE).then_some(Key {
        frame,
        position: translation,
        rotation,
        shape,
    })
}
