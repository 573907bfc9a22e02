//! glTF morph targets: each primitive's position and normal displacements, read beside its
//! vertices, the weights that blend them (the mesh's, a node's, or a node's `weights` channel),
//! and the morphed vertices `base + Σₖ wₖ·Δₖ` (docs/math.md, skinning and morph targets).

use super::accessors::read_floats;
use super::animation::Sampler;
use super::error;
use crate::scene::SceneError;
use glam::{DVec3, Vec3};
use std::path::Path;

/// One morph target's displacements of a mesh's vertices (zero where its primitive has none).
#[derive(Clone, Debug, Default, PartialEq)]
pub(super) struct Target {
    pub(super) positions: Vec<Vec3>,
    /// Empty when no primitive of the mesh displaces its normals.
    pub(super) normals: Vec<Vec3>,
}

/// Reads one primitive's morph targets onto the end of `targets` (one per target of the mesh;
/// none yet for its first primitive), for its `count` vertices. A primitive with another number of
/// targets than the mesh's first is an error (glTF: every primitive of a mesh has the same
/// targets); a displacement that is not finite too.
pub(super) fn read_targets(
    path: &Path,
    at: &str,
    primitive: &gltf::Primitive,
    buffers: &[Vec<u8>],
    count: usize,
    targets: &mut Vec<Target>,
    first_primitive: bool,
) -> Result<(), SceneError> {
    let read = primitive.morph_targets();
    if first_primitive {
        targets.resize(read.len(), Target::default());
    } else if read.len() != targets.len() {
        let message = format!(
            "has {} morph targets where the mesh's first primitive has {}: every primitive of a \
             mesh has the same targets",
            read.len(),
            targets.len()
        );
        return Err(error(path, format!("{at}.targets"), message));
    }
    for (k, (source, target)) in read.zip(targets.iter_mut()).enumerate() {
        let displacements =
            |a: Option<gltf::Accessor>| a.map(|a| read_floats::<3>(&a, buffers).into_iter());
        let (positions, normals) = (
            displacements(source.positions()),
            displacements(source.normals()),
        );
        let start = target.positions.len();
        append(
            path,
            &format!("{at}.targets[{k}].POSITION"),
            &mut target.positions,
            positions,
            count,
        )?;
        // The normals' displacements, once a primitive has some (zeros for the ones before).
        if normals.is_some() || !target.normals.is_empty() {
            target.normals.resize(start, Vec3::ZERO);
            let normals_at = format!("{at}.targets[{k}].NORMAL");
            append(path, &normals_at, &mut target.normals, normals, count)?;
        }
    }
    Ok(())
}

/// Appends `count` displacements read from `values` (zeros without them) to `to`.
fn append(
    path: &Path,
    at: &str,
    to: &mut Vec<Vec3>,
    values: Option<impl Iterator<Item = [f32; 3]>>,
    count: usize,
) -> Result<(), SceneError> {
    let start = to.len();
    match values {
        Some(values) => to.extend(values.take(count).map(Vec3::from)),
        None => to.resize(start + count, Vec3::ZERO),
    }
    if to.len() != start + count {
        let message = format!(
            "has {} displacements for {count} vertices",
            to.len() - start
        );
        return Err(error(path, at, message));
    }
    if let Some(bad) = to[start..].iter().find(|d| !d.is_finite()) {
        return Err(error(path, at, format!("holds {bad}, not finite")));
    }
    Ok(())
}

/// The displaced values `base + Σₖ wₖ·Δₖ` in `f64` (`base` the rest positions or normals, `Δ`
/// each target's displacements of them, `w` the weights; a target without displacements, or a
/// zero weight, adds nothing).
pub(super) fn morphed<'t>(
    base: Vec3,
    vertex: usize,
    deltas: impl Iterator<Item = &'t [Vec3]>,
    weights: &[f64],
) -> DVec3 {
    (deltas.zip(weights))
        .filter(|(d, &w)| !d.is_empty() && w != 0.0)
        .fold(base.as_dvec3(), |p, (d, &w)| p + w * d[vertex].as_dvec3())
}

/// Which keys of a weights channel hold at a time: key `from` alone (`u = 0`, at or outside the
/// keys, or stepping), or `from` and `to` blended as `(1 − u)·from + u·to` (LINEAR).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Blend {
    from: usize,
    to: usize,
    u: f64,
}

/// A node's animated morph target weights (a `weights` channel, LINEAR or STEP): a [`Sampler`]
/// of which keys hold, and each key's weights.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct MorphWeights {
    keys: Sampler<Blend>,
    /// Key `k`'s weights are `values[k·targets ..][.. targets]`.
    values: Vec<f64>,
    targets: usize,
}

impl MorphWeights {
    /// What a channel takes for each of its values at most: the weight, and a key's [`Blend`]
    /// (a key has one value for each morph target, one at least).
    pub(super) const BYTES_PER_VALUE: usize =
        std::mem::size_of::<f64>() + std::mem::size_of::<(f64, Blend)>();

    /// What the channel takes.
    pub(super) fn bytes(&self) -> u64 {
        (self.values.len() * Self::BYTES_PER_VALUE) as u64
    }

    /// The channel at `at` of the node `target`, keyed at `times` (checked): its values, one per
    /// morph target of the node's mesh at each key, finite.
    pub(super) fn read(
        file: &Path,
        at: &str,
        target: &gltf::Node,
        times: Vec<f64>,
        step: bool,
        values: gltf::animation::util::MorphTargetWeights,
    ) -> Result<MorphWeights, SceneError> {
        let output = format!("{at}.sampler.output");
        let targets = (target.mesh())
            .and_then(|m| m.primitives().next())
            .map_or(0, |p| p.morph_targets().len());
        if targets == 0 {
            let message = "animates the weights of a node without a mesh with morph targets";
            return Err(error(file, format!("{at}.target.node"), message));
        }
        let values: Vec<f64> = values.into_f32().map(f64::from).collect();
        if values.len() != times.len() * targets {
            let message = format!(
                "has {} values for {} key times of {targets} morph targets",
                values.len(),
                times.len()
            );
            return Err(error(file, output, message));
        }
        if let Some(bad) = values.iter().find(|w| !w.is_finite()) {
            return Err(error(
                file,
                output,
                format!("holds the weight {bad}, not finite"),
            ));
        }
        let keys = Sampler {
            channel: at.to_string(),
            values: (0..times.len())
                .map(|k| Blend {
                    from: k,
                    to: k,
                    u: 0.0,
                })
                .collect(),
            times,
            step,
        };
        Ok(MorphWeights {
            keys,
            values,
            targets,
        })
    }

    /// The weights at `time` seconds, as the channel's sampler interpolates them.
    pub(super) fn at(&self, time: f64) -> Vec<f64> {
        let blend = self.keys.at(time, |a, b, u| Blend {
            from: a.from,
            to: b.from,
            u,
        });
        let key = |k: usize| &self.values[k * self.targets..][..self.targets];
        if blend.u == 0.0 {
            return key(blend.from).to_vec();
        }
        (key(blend.from).iter().zip(key(blend.to)))
            .map(|(a, b)| (1.0 - blend.u) * a + blend.u * b)
            .collect()
    }

    /// Each target's largest weight in magnitude over the keys (which bounds it between them).
    pub(super) fn largest(&self) -> Vec<f64> {
        (0..self.targets)
            .map(|k| {
                (self.values[k..].iter().step_by(self.targets)).fold(0.0, |m, w| w.abs().max(m))
            })
            .collect()
    }

    /// The channel's first and last key times.
    pub(super) fn times(&self) -> (f64, f64) {
        let times = &self.keys.times;
        (times[0], times[times.len() - 1])
    }
}

/// The weights of a mesh's `targets` morph targets as `node` places it, or as the mesh is without
/// a node (glTF: the node's `weights`, else the mesh's, else zeros), checked: as many as there
/// are targets, finite.
pub(super) fn static_weights(
    file: &Path,
    node: Option<&gltf::Node>,
    mesh: &gltf::Mesh,
    targets: usize,
) -> Result<Vec<f64>, SceneError> {
    let (at, given) = match node.and_then(|n| n.weights().map(|w| (n, w))) {
        Some((node, w)) => (
            format!("{}.weights", super::nodes::node_path(node)),
            Some(w),
        ),
        None => (format!("meshes[{}].weights", mesh.index()), mesh.weights()),
    };
    let Some(given) = given else {
        return Ok(vec![0.0; targets]);
    };
    if given.len() != targets {
        let message = format!("has {} weights for {targets} morph targets", given.len());
        return Err(error(file, at, message));
    }
    if let Some(bad) = given.iter().find(|w| !w.is_finite()) {
        return Err(error(
            file,
            at,
            format!("holds the weight {bad}, not finite"),
        ));
    }
    Ok(given.iter().map(|&w| f64::from(w)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn channel(step: bool) -> MorphWeights {
        MorphWeights {
            keys: Sampler {
                channel: "animations[0].channels[0]".to_string(),
                times: vec![0.0, 1.0, 3.0],
                values: (0..3)
                    .map(|k| Blend {
                        from: k,
                        to: k,
                        u: 0.0,
                    })
                    .collect(),
                step,
            },
            values: vec![0.0, 1.0, 1.0, 0.0, 0.5, 0.25],
            targets: 2,
        }
    }

    #[test]
    fn weights_hold_at_keys_and_interpolate_between_them() {
        let linear = channel(false);
        assert_eq!(linear.at(-1.0), [0.0, 1.0]);
        assert_eq!(linear.at(1.0), [1.0, 0.0]);
        assert_eq!(linear.at(0.25), [0.25, 0.75]);
        assert_eq!(linear.at(2.0), [0.75, 0.125]);
        assert_eq!(linear.at(9.0), [0.5, 0.25]);
        let step = channel(true);
        assert_eq!(step.at(0.999), [0.0, 1.0]);
        assert_eq!(step.at(2.5), [1.0, 0.0]);
        assert_eq!(linear.times(), (0.0, 3.0));
    }

    #[test]
    fn morphing_adds_each_targets_weighted_displacement() {
        let up = [Vec3::Y, Vec3::new(0.0, 2.0, 0.0)];
        let out = [Vec3::X, Vec3::ZERO];
        let none: [Vec3; 0] = [];
        let deltas = || [&up[..], &out[..], &none[..]].into_iter();
        let base = Vec3::new(1.0, 1.0, 1.0);
        // No weight: the base itself; one target at weight 1: base + Δ; weights blend linearly.
        assert_eq!(
            morphed(base, 0, deltas(), &[0.0, 0.0, 0.0]),
            base.as_dvec3()
        );
        assert_eq!(
            morphed(base, 0, deltas(), &[1.0, 0.0, 7.0]),
            DVec3::new(1.0, 2.0, 1.0)
        );
        assert_eq!(
            morphed(base, 0, deltas(), &[0.5, -2.0, 0.0]),
            DVec3::new(-1.0, 1.5, 1.0)
        );
        assert_eq!(
            morphed(base, 1, deltas(), &[0.25, 1.0, 0.0]),
            DVec3::new(1.0, 1.5, 1.0)
        );
    }
}
