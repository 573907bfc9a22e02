//! Instance transforms: an optional mirror (the reflection sandwich), an optional inner rotation,
//! per-axis scale, the rotation sandwich and translation (docs/math.md §5, "Instances").
//!
//! World = `T + q (S ⊙ (q_v (M local M) q_v*)) q*`, the reflection `M p M` (Theorem 2) applied
//! first when the instance is mirrored, then the inner rotation `q_v` when it has one (an affine
//! instance as two rotations around a scale: [`svd`]). A ray enters instance space by the inverse,
//! origin `M (q_v* (S⁻¹ ⊙ (q*(E − T)q)) q_v) M` and direction `M (q_v* (S⁻¹ ⊙ (q* D q)) q_v) M`,
//! never renormalised, so the ray parameter `t` is the same in both spaces. Without a mirror or an
//! inner rotation, those steps are skipped, not computed as identities, so such an instance's
//! numbers are bit for bit those of `T + q (S ⊙ local) q*`.

use crate::quat::Quaternion;
use glam::{DMat3, DQuat, DVec3};

/// Where an instance sits: `world_from_local(p) = T + q (S ⊙ (q_v (M p M) q_v*)) q*`.
#[derive(Clone, Copy, PartialEq)]
pub struct InstanceTransform {
    /// Translation `T`.
    pub translation: DVec3,
    /// Unit rotation quaternion `q`.
    pub rotation: Quaternion,
    /// Per-axis scale `S` (no component zero; negative components mirror).
    pub scale: DVec3,
    /// The unit normal `M` of the plane the instance is first mirrored in, if it is.
    pub mirror: Option<DVec3>,
    /// The unit rotation quaternion `q_v` turning the (mirrored) point before it is scaled, if
    /// any: `Vᵀ` of the linear part's singular value decomposition `U Σ Vᵀ` ([`svd`]). `None`
    /// for a TRS or TOML instance.
    pub inner: Option<Quaternion>,
}

impl Default for InstanceTransform {
    fn default() -> Self {
        Self {
            translation: DVec3::ZERO,
            rotation: Quaternion::IDENTITY,
            scale: DVec3::ONE,
            mirror: None,
            inner: None,
        }
    }
}

/// As derived, but naming `inner` only when there is one: a glTF scene's image hash is of its
/// placements' text (`farm::hash_content`), which stays that of before for every TRS instance.
impl std::fmt::Debug for InstanceTransform {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut fields = f.debug_struct("InstanceTransform");
        fields
            .field("translation", &self.translation)
            .field("rotation", &self.rotation)
            .field("scale", &self.scale)
            .field("mirror", &self.mirror);
        if let Some(inner) = &self.inner {
            fields.field("inner", inner);
        }
        fields.finish()
    }
}

impl InstanceTransform {
    /// `M p M` (Theorem 2: `p` mirrored in the plane ⊥ M), or `p` for an unmirrored instance. It
    /// is its own inverse.
    #[inline(always)]
    pub fn mirrored(&self, p: DVec3) -> DVec3 {
        self.mirror.map_or(p, |m| Quaternion::reflect(m, p))
    }

    /// `q_v p q_v*` (Theorem 1), or `p` for an instance without an inner rotation.
    #[inline(always)]
    fn inner_rotated(&self, p: DVec3) -> DVec3 {
        self.inner.map_or(p, |v| v.rotate(p))
    }

    /// `q_v* p q_v`, the inverse of [`Self::inner_rotated`].
    #[inline(always)]
    fn inner_unrotated(&self, p: DVec3) -> DVec3 {
        self.inner.map_or(p, |v| v.rotate_inverse(p))
    }

    /// `T + q (S ⊙ (q_v (M p M) q_v*)) q*` (Theorems 2 and 1 applied to the scaled point).
    pub fn world_from_local_point(&self, p: DVec3) -> DVec3 {
        self.translation
            + self
                .rotation
                .rotate(self.scale * self.inner_rotated(self.mirrored(p)))
    }

    /// `M (q_v* (S⁻¹ ⊙ (q* (P − T) q)) q_v) M`, the inverse of [`Self::world_from_local_point`].
    #[inline(always)]
    pub fn local_from_world_point(&self, p: DVec3) -> DVec3 {
        self.mirrored(
            self.inner_unrotated(self.rotation.rotate_inverse(p - self.translation) / self.scale),
        )
    }

    /// `M (q_v* (S⁻¹ ⊙ (q* D q)) q_v) M`: a ray direction into instance space, not renormalised,
    /// so t is unchanged.
    #[inline(always)]
    pub fn local_from_world_vector(&self, d: DVec3) -> DVec3 {
        self.mirrored(self.inner_unrotated(self.rotation.rotate_inverse(d) / self.scale))
    }

    /// `M (q_v* (S ⊙ q* n q) q_v) M`: the instance-space coefficients of a world-space linear form
    /// `n·x`, i.e. `n·(world linear part of x) = (this)·x` (the transpose of the linear part).
    #[inline(always)]
    pub fn local_from_world_covector(&self, n: DVec3) -> DVec3 {
        self.mirrored(self.inner_unrotated(self.scale * self.rotation.rotate_inverse(n)))
    }

    /// The instance `x ↦ translation + linear x` as two rotations around a scale ([`svd`]:
    /// `q = U`, `S = Σ`, `q_v = Vᵀ`), or `None` if `linear` is singular or not finite.
    pub fn from_affine(linear: DMat3, translation: DVec3) -> Option<Self> {
        let Svd {
            outer,
            scale,
            inner,
        } = svd(linear)?;
        Some(Self {
            translation,
            rotation: outer,
            scale,
            mirror: None,
            inner: Some(inner),
        })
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

    /// The map of surface normals out of instance space, `n ↦ q (S⁻¹ ⊙ (q_v (M n M) q_v*)) q*`
    /// (the inverse transpose, not normalised; a reflection and a rotation are their own inverse
    /// transposes), as a matrix: its columns are the images of the axes.
    pub fn normal_matrix(&self) -> DMat3 {
        let column = |k: usize| {
            self.rotation
                .rotate(self.inner_rotated(self.mirrored(DVec3::AXES[k])) / self.scale)
        };
        DMat3::from_cols(column(0), column(1), column(2))
    }
}

/// An invertible linear map as two rotations around a scale: `M = U Σ Vᵀ` with `U ↔ outer`,
/// `Vᵀ ↔ inner` unit quaternions and `Σ = scale` the singular values, one of them negative when
/// `det M < 0` (the mirror), so that `M x = outer (Σ ⊙ (inner x inner*)) outer*`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Svd {
    /// `U`, applied last.
    pub outer: Quaternion,
    /// `Σ`, signed.
    pub scale: DVec3,
    /// `Vᵀ`, applied first.
    pub inner: Quaternion,
}

/// The sweeps of [`svd`]'s Jacobi rotations after which it stops even if a pair of columns is
/// still off orthogonal by rounding (3×3 converges quadratically, in about 4 sweeps).
const MAX_JACOBI_SWEEPS: usize = 32;

/// The singular value decomposition of `m` (docs/math.md §5), or `None` if `m` is singular or not
/// finite: one-sided Jacobi (Hestenes 1958; accurate to the rounding of `m`'s columns, Demmel &
/// Veselić 1992). Plane rotations `J` on the right, `A ← A J`, `V ← V J`, each making a pair of
/// columns orthogonal (`tan θ` the smaller root of `t² + 2ζt − 1 = 0`, `ζ = (‖a_j‖² − ‖a_i‖²) /
/// (2 a_i·a_j)`), until every pair is orthogonal to `f64::EPSILON` relative; then `A = M V = U Σ`:
/// `Σ` the column lengths, `U` the unit columns. `V` is a product of rotations; when `det U < 0`
/// the column of `U` with the most negative diagonal entry and its singular value are negated (a
/// sign-diagonal `M` gives `U = I`), so both are rotations and become quaternions.
pub fn svd(m: DMat3) -> Option<Svd> {
    let mut a = [m.x_axis, m.y_axis, m.z_axis];
    let mut v = [DVec3::X, DVec3::Y, DVec3::Z];
    for _ in 0..MAX_JACOBI_SWEEPS {
        let mut rotated = false;
        for (i, j) in [(0, 1), (0, 2), (1, 2)] {
            let (alpha, beta, gamma) = (a[i].dot(a[i]), a[j].dot(a[j]), a[i].dot(a[j]));
            if !(gamma.abs() > f64::EPSILON * (alpha.sqrt() * beta.sqrt())) {
                continue;
            }
            rotated = true;
            let zeta = (beta - alpha) / (2.0 * gamma);
            let t = zeta.signum() / (zeta.abs() + zeta.hypot(1.0));
            let c = 1.0 / t.hypot(1.0);
            let s = c * t;
            for columns in [&mut a, &mut v] {
                let (ci, cj) = (columns[i], columns[j]);
                columns[i] = c * ci - s * cj;
                columns[j] = s * ci + c * cj;
            }
        }
        if !rotated {
            break;
        }
    }
    let mut scale = DVec3::new(a[0].length(), a[1].length(), a[2].length());
    if !(scale.min_element() > 0.0 && scale.is_finite()) {
        return None;
    }
    let mut u = DMat3::from_cols(a[0] / scale.x, a[1] / scale.y, a[2] / scale.z);
    if u.determinant() < 0.0 {
        let k = (0..3)
            .min_by(|&x, &y| u.col(x)[x].total_cmp(&u.col(y)[y]))
            .expect("three columns");
        *u.col_mut(k) = -u.col(k);
        scale[k] = -scale[k];
    }
    let quaternion = |r: DMat3| Quaternion::from_dquat(DQuat::from_mat3(&r)).normalized();
    Some(Svd {
        outer: quaternion(u)?,
        scale,
        inner: quaternion(DMat3::from_cols(v[0], v[1], v[2]).transpose())?,
    })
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
                inner: None,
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
            inner: None,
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

    /// `U Σ Vᵀ` of an [`Svd`], by glam's matrices (an independent product).
    fn product(svd: &Svd) -> DMat3 {
        DMat3::from_quat(svd.outer.to_dquat())
            * DMat3::from_diagonal(svd.scale)
            * DMat3::from_quat(svd.inner.to_dquat())
    }

    /// The largest entry of `a − b` over the largest of `b`.
    fn relative_difference(a: DMat3, b: DMat3) -> f64 {
        let largest = |m: DMat3| m.to_cols_array().iter().fold(0.0f64, |w, x| w.max(x.abs()));
        largest(a - b) / largest(b)
    }

    /// A matrix from 9 entries, a mirror flag and a squeeze of its last column towards the span of
    /// the first two (`squeeze` → 0: near-degenerate).
    fn matrix(entries: [f64; 9], mirrored: bool, squeeze: f64) -> DMat3 {
        let mut m = DMat3::from_cols_array(&entries);
        m.z_axis = m.x_axis * 0.3 - m.y_axis * 0.7 + m.z_axis * squeeze;
        if mirrored {
            m.x_axis = -m.x_axis;
        }
        m
    }

    proptest! {
        /// `U Σ Vᵀ` is `M` to 2e-15 of its largest entry, `U` and `V` rotations (unit quaternions)
        /// and `det Σ` of the sign of `det M`, for random, mirrored and near-degenerate matrices
        /// (condition numbers to 1e12).
        #[test]
        fn svd_reconstructs_the_matrix(
            entries in proptest::array::uniform9(-10.0..10.0f64),
            mirrored in proptest::bool::ANY,
            squeeze_exponent in -12.0..0.0f64,
        ) {
            let m = matrix(entries, mirrored, 10f64.powf(squeeze_exponent));
            prop_assume!(m.determinant().abs() > 1e-300);
            let svd = svd(m).unwrap();
            prop_assert!(relative_difference(product(&svd), m) <= 2e-15, "{svd:?} {m}");
            prop_assert!((svd.outer.norm() - 1.0).abs() <= 1e-15);
            prop_assert!((svd.inner.norm() - 1.0).abs() <= 1e-15);
            prop_assert_eq!(svd.scale.element_product() < 0.0, m.determinant() < 0.0);
        }

        /// world → local → world is the identity to rounding for an affine instance, and a ray
        /// keeps its parameter `t`.
        #[test]
        fn affine_local_and_world_are_inverse(
            entries in proptest::array::uniform9(-10.0..10.0f64),
            t in proptest::array::uniform3(-1e3..1e3f64),
            p in proptest::array::uniform3(-10.0..10.0f64),
        ) {
            let m = DMat3::from_cols_array(&entries);
            prop_assume!(m.determinant().abs() > 1e-3);
            let xf = InstanceTransform::from_affine(m, DVec3::from(t)).unwrap();
            let p = DVec3::from(p);
            let world = xf.world_from_local_point(p);
            let expected = m * p + DVec3::from(t);
            let size = 1.0 + expected.length() + m.to_cols_array().iter().fold(0.0f64, |w, x| w.max(x.abs())) * p.length();
            prop_assert!((world - expected).length() <= 1e-14 * size);
            let local = xf.local_from_world_point(world);
            prop_assert!((xf.world_from_local_point(local) - world).length() <= 1e-13 * size);
            let eye = DVec3::new(3.0, -2.0, 7.0);
            let local_hit = xf.local_from_world_point(eye) + xf.local_from_world_vector(world - eye);
            prop_assert!((xf.world_from_local_point(local_hit) - world).length() <= 1e-12 * size);
        }
    }

    /// A diagonal matrix, repeated singular values included, decomposes exactly: no rotation
    /// (`U = V = I`), `Σ` its diagonal (the mirror in its own entry).
    #[test]
    fn a_diagonal_matrix_is_its_own_scale() {
        for diagonal in [
            DVec3::new(2.0, 3.0, 4.0),
            DVec3::new(-2.0, 3.0, 4.0),
            DVec3::new(1.0, -5.0, 1.0),
            DVec3::splat(7.0),
            DVec3::new(0.5, 0.5, -1e-9),
        ] {
            let svd = svd(DMat3::from_diagonal(diagonal)).unwrap();
            assert_eq!(svd.scale, diagonal);
            assert_eq!(svd.outer, Quaternion::IDENTITY);
            assert_eq!(svd.inner, Quaternion::IDENTITY);
        }
        assert_eq!(svd(DMat3::from_diagonal(DVec3::new(1.0, 0.0, 1.0))), None);
        assert_eq!(
            svd(DMat3::from_diagonal(DVec3::new(1.0, f64::NAN, 1.0))),
            None
        );
    }

    /// Repeated singular values with rotations on both sides (a uniform scale's `U`, `V` are any
    /// pair with the right product) still reconstruct.
    #[test]
    fn repeated_singular_values_reconstruct() {
        let r = DMat3::from_quat(DQuat::from_axis_angle(
            DVec3::new(1.0, 2.0, 3.0).normalize(),
            0.7,
        ));
        let w = DMat3::from_quat(DQuat::from_axis_angle(
            DVec3::new(-3.0, 1.0, 0.5).normalize(),
            2.1,
        ));
        for diagonal in [
            DVec3::splat(3.0),
            DVec3::new(2.0, 2.0, 5.0),
            DVec3::new(-1.0, 4.0, 4.0),
        ] {
            let m = r * DMat3::from_diagonal(diagonal) * w;
            let svd = svd(m).unwrap();
            assert!(relative_difference(product(&svd), m) <= 2e-15, "{diagonal}");
            let mut found = svd.scale.abs().to_array();
            found.sort_by(f64::total_cmp);
            let mut expected = diagonal.abs().to_array();
            expected.sort_by(f64::total_cmp);
            for (f, e) in found.iter().zip(expected) {
                assert!((f - e).abs() <= 1e-14 * e, "{found:?} {expected:?}");
            }
        }
    }

    /// A TRS instance prints as it did before the inner rotation (the image hashes of glTF
    /// scenes are of this text); an affine one names its inner rotation.
    #[test]
    fn only_an_affine_instance_prints_its_inner_rotation() {
        let rigid = InstanceTransform::default();
        assert_eq!(
            format!("{rigid:?}"),
            format!(
                "InstanceTransform {{ translation: {:?}, rotation: {:?}, scale: {:?}, mirror: None }}",
                DVec3::ZERO,
                Quaternion::IDENTITY,
                DVec3::ONE
            )
        );
        let affine = InstanceTransform {
            inner: Some(Quaternion::IDENTITY),
            ..rigid
        };
        assert!(format!("{affine:?}").ends_with(&format!("inner: {:?} }}", Quaternion::IDENTITY)));
    }

    /// An affine instance's normals are the inverse transpose and its covectors the transpose of
    /// its linear part.
    #[test]
    fn an_affine_instance_maps_normals_and_forms_by_its_matrix() {
        let m = DMat3::from_cols_array(&[1.0, 0.2, 0.0, 0.5, 2.0, 0.1, -0.3, 0.0, 0.7]);
        let xf = InstanceTransform::from_affine(m, DVec3::new(1.0, 2.0, 3.0)).unwrap();
        let n = DVec3::new(0.2, -0.4, 0.9);
        assert!(relative_difference(xf.normal_matrix(), m.inverse().transpose()) < 1e-15);
        assert!((xf.local_from_world_covector(n) - m.transpose() * n).length() < 1e-15);
    }
}
