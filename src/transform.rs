//! Instance transforms: translation, the rotation sandwich and per-axis scale (MATH.md, "Instances").
//!
//! World = `T + q (S ⊙ local) q*`. A ray enters instance space by the inverse, origin
//! `S⁻¹ ⊙ (q*(E − T)q)` and direction `S⁻¹ ⊙ (q* D q)`, never renormalised, so the ray parameter
//! `t` is the same in both spaces.

use crate::quat::Quaternion;
use glam::{DMat3, DVec3};

/// Where an instance sits: `world_from_local(p) = T + q (S ⊙ p) q*`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InstanceTransform {
    /// Translation `T`.
    pub translation: DVec3,
    /// Unit rotation quaternion `q`.
    pub rotation: Quaternion,
    /// Per-axis scale `S` (no component zero; negative components mirror).
    pub scale: DVec3,
}

impl Default for InstanceTransform {
    fn default() -> Self {
        Self {
            translation: DVec3::ZERO,
            rotation: Quaternion::IDENTITY,
            scale: DVec3::ONE,
        }
    }
}

impl InstanceTransform {
    /// `T + q (S ⊙ p) q*` (Theorem 1 applied to the scaled point).
    pub fn world_from_local_point(&self, p: DVec3) -> DVec3 {
        self.translation + self.rotation.rotate(self.scale * p)
    }

    /// `S⁻¹ ⊙ (q* (P − T) q)`, the inverse of [`Self::world_from_local_point`].
    pub fn local_from_world_point(&self, p: DVec3) -> DVec3 {
        self.rotation.rotate_inverse(p - self.translation) / self.scale
    }

    /// `S⁻¹ ⊙ (q* D q)`: a ray direction into instance space, not renormalised, so t is unchanged.
    pub fn local_from_world_vector(&self, d: DVec3) -> DVec3 {
        self.rotation.rotate_inverse(d) / self.scale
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

    /// The map of surface normals out of instance space, `n ↦ q (S⁻¹ ⊙ n) q*` (the inverse
    /// transpose, not normalised), as a matrix: its columns are the sandwiched, unscaled axes.
    pub fn normal_matrix(&self) -> DMat3 {
        let column = |k: usize| self.rotation.rotate(DVec3::AXES[k] / self.scale[k]);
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
        ) {
            let rotation = Quaternion::new(q.0, DVec3::new(q.1, q.2, q.3)).normalized();
            prop_assume!(rotation.is_some());
            let xf = InstanceTransform {
                translation: DVec3::new(t.0, t.1, t.2),
                rotation: rotation.unwrap(),
                scale: DVec3::new(s.0, s.1, s.2),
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
}
