//! Instance transforms: an optional mirror (the reflection sandwich), per-axis scale, the rotation
//! sandwich and translation (docs/math.md, "Instances").
//!
//! World = `T + q (S ⊙ (M local M)) q*`, the reflection `M p M` (Theorem 2) applied first when the
//! instance is mirrored. A ray enters instance space by the inverse, origin
//! `M (S⁻¹ ⊙ (q*(E − T)q)) M` and direction `M (S⁻¹ ⊙ (q* D q)) M`, never renormalised, so the
//! ray parameter `t` is the same in both spaces.

use crate::quat::Quaternion;
use glam::{DMat3, DVec3};

/// Where an instance sits: `world_from_local(p) = T + q (S ⊙ (M p M)) q*`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InstanceTransform {
    /// Translation `T`.
    pub translation: DVec3,
    /// Unit rotation quaternion `q`.
    pub rotation: Quaternion,
    /// Per-axis scale `S` (no component zero; negative components mirror).
    pub scale: DVec3,
    /// The unit normal `M` of the plane the instance is first mirrored in, if it is.
    pub mirror: Option<DVec3>,
}

impl Default for InstanceTransform {
    fn default() -> Self {
        Self {
            translation: DVec3::ZERO,
            rotation: Quaternion::IDENTITY,
            scale: DVec3::ONE,
            mirror: None,
        }
    }
}

impl InstanceTransform {
    /// `M p M` (Theorem 2: `p` mirrored in the plane ⊥ M), or `p` for an unmirrored instance. It
    /// is its own inverse.
    #[inline(always)]
    pub fn mirrored(&self, p: DVec3) -> DVec3 {
        self.mirror.map_or(p, |m| Quaternion::reflect(m, p))
    }

    /// `T + q (S ⊙ (M p M)) q*` (Theorems 2 and 1 applied to the scaled point).
    pub fn world_from_local_point(&self, p: DVec3) -> DVec3 {
        self.translation + self.rotation.rotate(self.scale * self.mirrored(p))
    }

    /// `M (S⁻¹ ⊙ (q* (P − T) q)) M`, the inverse of [`Self::world_from_local_point`].
    #[inline(always)]
    pub fn local_from_world_point(&self, p: DVec3) -> DVec3 {
        self.mirrored(self.rotation.rotate_inverse(p - self.translation) / self.scale)
    }

    /// `M (S⁻¹ ⊙ (q* D q)) M`: a ray direction into instance space, not renormalised, so t is
    /// unchanged.
    #[inline(always)]
    pub fn local_from_world_vector(&self, d: DVec3) -> DVec3 {
        self.mirrored(self.rotation.rotate_inverse(d) / self.scale)
    }

    /// `(M (S ⊙ q* n q) M)`: the instance-space coefficients of a world-space linear form `n·x`,
    /// i.e. `n·(world linear part of x) = (this)·x` (the transpose of the linear part).
    #[inline(always)]
    pub fn local_from_world_covector(&self, n: DVec3) -> DVec3 {
        self.mirrored(self.scale * self.rotation.rotate_inverse(n))
    }

    /// The world box `(min, max)` holding a local box: the bounds of its 8 transformed corners
    /// (the image of a box is a parallelepiped, whose extreme points are those corners).
    pub fn world_from_local_box(&self, lo: DVec3, hi: DVec3) -> (DVec3, DVec3) {
        box_corners(lo, hi).into_iter().fold(
            (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
            |(min, max), corner| {
                let world = self.world_from_local_point(corner);
                (min.min(world), max.max(world))
            },
        )
    }

    /// The map of surface normals out of instance space, `n ↦ q (S⁻¹ ⊙ (M n M)) q*` (the inverse
    /// transpose, not normalised; a reflection is its own inverse transpose), as a matrix: its
    /// columns are the images of the axes.
    pub fn normal_matrix(&self) -> DMat3 {
        let column = |k: usize| {
            self.rotation
                .rotate(self.mirrored(DVec3::AXES[k]) / self.scale)
        };
        DMat3::from_cols(column(0), column(1), column(2))
    }
}

/// The eight corners of the box `[lo, hi]` (bit k of the index picks `hi` on axis k).
pub fn box_corners(lo: DVec3, hi: DVec3) -> [DVec3; 8] {
    std::array::from_fn(|k| {
        DVec3::select(glam::BVec3::new(k & 1 != 0, k & 2 != 0, k & 4 != 0), hi, lo)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn local_and_world_are_inverse(
            t in (-1e3..1e3f64, -1e3..1e3f64, -1e3..1e3f64),
            q in (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64),
            s in (0.1..10.0f64, -10.0..-0.1f64, 0.1..10.0f64),
            p in (-10.0..10.0f64, -10.0..10.0f64, -10.0..10.0f64),
            m in proptest::option::of((-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64)),
        ) {
            let mirror = m.and_then(|m| DVec3::new(m.0, m.1, m.2).try_normalize());
            let rotation = Quaternion::new(q.0, DVec3::new(q.1, q.2, q.3)).normalized();
            prop_assume!(rotation.is_some());
            let xf = InstanceTransform {
                translation: DVec3::new(t.0, t.1, t.2),
                rotation: rotation.unwrap(),
                scale: DVec3::new(s.0, s.1, s.2),
                mirror,
            };
            let p = DVec3::new(p.0, p.1, p.2);
            let world = xf.world_from_local_point(p);
            prop_assert!((xf.local_from_world_point(world) - p).length() <= 1e-9 * (1.0 + world.length()));
            // A world ray E + tD reaches world(p) at t = 1 exactly when the local ray reaches p at t = 1.
            let eye = DVec3::new(3.0, -2.0, 7.0);
            let d = world - eye;
            let local_hit = xf.local_from_world_point(eye) + xf.local_from_world_vector(d);
            prop_assert!((local_hit - p).length() <= 1e-9 * (1.0 + world.length() + eye.length()));
        }
    }

    /// A mirror in the plane ⊥ X is the scale (−1, 1, 1): the same points, bit for bit, and the
    /// same (outward) normal map.
    #[test]
    fn a_mirror_in_an_axis_plane_is_a_negative_scale() {
        let rotation = Quaternion::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 0.8);
        let mirrored = InstanceTransform {
            translation: DVec3::new(1.0, -2.0, 0.5),
            rotation,
            scale: DVec3::new(0.5, 2.0, 1.5),
            mirror: Some(DVec3::X),
        };
        let scaled = InstanceTransform {
            scale: DVec3::new(-0.5, 2.0, 1.5),
            mirror: None,
            ..mirrored
        };
        for p in [DVec3::new(0.3, -1.7, 2.2), DVec3::new(-4.0, 0.1, 0.0)] {
            assert_eq!(
                mirrored.world_from_local_point(p),
                scaled.world_from_local_point(p)
            );
            assert_eq!(
                mirrored.local_from_world_vector(p),
                scaled.local_from_world_vector(p)
            );
        }
        assert_eq!(mirrored.normal_matrix(), scaled.normal_matrix());
        // The linear forms agree with the points: n·world(x) = local(n)·x + n·T.
        let n = DVec3::new(0.2, -0.4, 0.9);
        let x = DVec3::new(1.0, 2.0, -3.0);
        let lhs = n.dot(mirrored.world_from_local_point(x));
        let rhs = mirrored.local_from_world_covector(n).dot(x) + n.dot(mirrored.translation);
        assert!((lhs - rhs).abs() < 1e-12);
    }
}
