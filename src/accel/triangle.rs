//! Woop, Benthin and Wald's watertight ray/triangle test (JCGT 2(1), 2013) and the per-space ray
//! set-up it needs.

use crate::scene::plane_hit;
use glam::{DVec3, Vec2, Vec3A};
use obvhs::ray::Ray;

/// Smallest direction component magnitude used for the reciprocal, so that box tests never form
/// `0 · ∞` (NaN) for axis-parallel rays.
const MIN_DIRECTION: f32 = 1e-20;

/// The coordinates a BLAS's `f32` tests run in: its vertices are stored as `v − shift`, which is
/// exact ([`Frame::of`]), and its centre (the middle of its bounds) is given in them.
#[derive(Clone, Copy, Debug, Default)]
pub struct Frame {
    /// The frame's origin in instance space.
    pub shift: DVec3,
    /// The middle of the mesh's bounds, in the frame's coordinates.
    pub centre: DVec3,
}

impl Frame {
    /// The frame of a mesh whose vertex coordinates span `(lo, hi)` (`f32` values, in `f64`) and
    /// lie on the grids `grid` (per axis, a power of two dividing every coordinate). Per axis, the
    /// shift is the middle of the span rounded to a multiple of both the grid and the `f32` ulp
    /// there (so that it is an `f32`), when every coordinate minus it is at most 2²⁴ grid steps
    /// (then `v − shift` is exact in `f32` arithmetic: a multiple of the grid with at most 24
    /// significant bits), else 0. A mesh far from the origin then keeps the `f32` precision of its
    /// own size for any ray, not that of its distance from the origin.
    pub fn of((lo, hi): (DVec3, DVec3), grid: DVec3) -> Self {
        let middle = (lo + hi) / 2.0;
        let shift = DVec3::from_array(std::array::from_fn(|k| {
            let step = grid[k].max(f32_ulp(middle[k] as f32));
            let shift = (middle[k] / step).round() * step;
            let reach = (hi[k] - shift).max(shift - lo[k]);
            if reach <= grid[k] * f64::from(1u32 << 24) {
                shift
            } else {
                0.0
            }
        }));
        Self {
            shift,
            centre: middle - shift,
        }
    }
}

/// The distance from `|x|` to the next larger `f32` (a power of two; `x` finite).
pub(super) fn f32_ulp(x: f32) -> f64 {
    f64::from(x.abs().next_up()) - f64::from(x.abs())
}

/// A ray prepared for one space: obvhs's box-test form plus Woop's shear, as dot-product rows.
#[derive(Clone, Copy, Debug)]
pub struct PreparedRay {
    /// The `f32` ray for box tests, from an origin moved along the ray by `PreparedRay::offset`
    /// (its `tmin` and `tmax` are parameters from there: see [`PreparedRay::relative_t`]).
    pub ray: Ray,
    /// The ray parameter of the `f32` ray's origin, so that `f32` differences of vertices and
    /// origin are small when the geometry is small and far.
    offset: f64,
    /// The near limit, as a parameter from the true origin.
    pub near: f32,
    /// `e_kx − Sx·e_kz`: `A·shear_x = A[kx] − Sx·A[kz]` exactly (the other products are 0 or exact).
    shear_x: Vec3A,
    /// `e_ky − Sy·e_kz`.
    shear_y: Vec3A,
    /// `Sz·e_kz`.
    scale_z: Vec3A,
    /// The ray in double precision, for the hit distance of [`PreparedRay::precise_t`] (its origin
    /// in the frame's coordinates).
    origin: DVec3,
    direction: DVec3,
}

/// `1/d` per component, with each magnitude clamped below by `MIN_DIRECTION`. A zero component of
/// either sign gets the positive reciprocal: the box test picks near and far planes by `d < 0`,
/// which is false for `−0.0`, so a negative reciprocal there would swap them and cull every box
/// (obvhs's own `safe_inverse` has this flaw).
#[inline(always)]
fn safe_reciprocal(d: Vec3A) -> Vec3A {
    let magnitude = d.abs().max(Vec3A::splat(MIN_DIRECTION));
    Vec3A::select(d.cmplt(Vec3A::ZERO), -magnitude, magnitude).recip()
}

/// The unit vector along axis `k`.
#[inline(always)]
fn axis(k: usize) -> Vec3A {
    Vec3A::AXES[k]
}

impl PreparedRay {
    /// The ray from `origin64` along `direction64`, whose hits nearer than `near` are ignored.
    pub fn new(origin64: DVec3, direction64: DVec3, near: f32) -> Self {
        let frame = Frame {
            shift: DVec3::ZERO,
            centre: origin64,
        };
        Self::towards(origin64, direction64, near, &frame)
    }

    /// [`PreparedRay::new`] in the coordinates of `frame`, with the `f32` tests done from the point
    /// of the ray nearest the frame's centre (the middle of the geometry to be tested): a mesh
    /// 10⁻⁴ across seen from 10³ away keeps the `f32` precision of its own size, not that of its
    /// distance, and so does one 10² across at 10⁶ from the origin (the `f32` origin is rounded
    /// at the size of the mesh, near the frame's origin, so it stays on the ray's line).
    #[inline(always)]
    pub fn towards(origin64: DVec3, direction64: DVec3, near: f32, frame: &Frame) -> Self {
        let origin64 = origin64 - frame.shift;
        let along = (frame.centre - origin64).dot(direction64) / direction64.length_squared();
        // Rounded to f32 first, so that the offset the f32 parameters are shifted by is exact.
        let offset = if along.is_finite() {
            f64::from(along as f32)
        } else {
            0.0
        };
        let origin = (origin64 + offset * direction64).as_vec3a();
        let direction = direction64.as_vec3a();
        let inv_direction = safe_reciprocal(direction);
        let ray = Ray {
            origin,
            direction,
            inv_direction,
            tmin: ((f64::from(near) - offset) as f32).next_down(),
            tmax: f32::INFINITY,
        };
        // Woop et al.: kz is the dominant axis; kx, ky follow cyclically, swapped for a negative
        // dz so that the winding of the sheared triangle is preserved.
        let kz = direction.abs().max_position();
        let (mut kx, mut ky) = ((kz + 1) % 3, (kz + 2) % 3);
        if direction[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        let inv_dz = 1.0 / direction[kz];
        Self {
            ray,
            offset,
            near,
            shear_x: axis(kx) - (direction[kx] * inv_dz) * axis(kz),
            shear_y: axis(ky) - (direction[ky] * inv_dz) * axis(kz),
            scale_z: inv_dz * axis(kz),
            origin: origin64,
            direction: direction64,
        }
    }

    /// A ray parameter from the true origin as one from the `f32` ray's origin, rounded up (for
    /// the upper ends of intervals).
    pub fn relative_t(&self, t: f32) -> f32 {
        if self.offset == 0.0 || t == f32::INFINITY {
            t
        } else {
            ((f64::from(t) - self.offset) as f32).next_up()
        }
    }

    /// The ray parameter of the hit on the plane through `vertex` (in the frame's coordinates)
    /// with normal `normal`, `n·(v₀ − o) / n·d`, in `f64` from the `f64` ray: the watertight test decides *whether* and
    /// *which* triangle is hit, this gives *where* to ~1e-15 rather than to the ~1e-7/cos(incidence)
    /// of its `f32` arithmetic.
    #[inline(always)]
    pub(super) fn precise_t(&self, vertex: DVec3, normal: DVec3) -> f64 {
        plane_hit(vertex, normal, self.origin, self.direction)
    }

    /// Woop–Benthin–Wald watertight intersection (JCGT 2(1), 2013, Fig. 1): the triangle is sheared
    /// into ray space, the 2D edge functions decide coverage, and an edge function that rounds to
    /// exactly zero is recomputed in `f64`. Returns `(t, b1, b2)` for `t` in `[near, t_max]`, `t`
    /// from the true origin (the shifted origin's parameter added in `f64`, then rounded).
    #[inline(always)]
    pub fn intersect(&self, tri: &[Vec3A; 3], t_max: f32) -> Option<(f32, Vec2)> {
        let o = self.ray.origin;
        let (a, b, c) = (tri[0] - o, tri[1] - o, tri[2] - o);
        let (ax, ay) = (a.dot(self.shear_x), a.dot(self.shear_y));
        let (bx, by) = (b.dot(self.shear_x), b.dot(self.shear_y));
        let (cx, cy) = (c.dot(self.shear_x), c.dot(self.shear_y));
        let mut u = cx * by - cy * bx;
        let mut v = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        if u == 0.0 || v == 0.0 || w == 0.0 {
            let edge = |px: f32, py: f32, qx: f32, qy: f32| {
                (f64::from(px) * f64::from(qy) - f64::from(py) * f64::from(qx)) as f32
            };
            u = edge(cx, cy, bx, by);
            v = edge(ax, ay, cx, cy);
            w = edge(bx, by, ax, ay);
        }
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v + w;
        if det == 0.0 {
            return None;
        }
        let (az, bz, cz) = (
            a.dot(self.scale_z),
            b.dot(self.scale_z),
            c.dot(self.scale_z),
        );
        let t = (f64::from((u * az + v * bz + w * cz) / det) + self.offset) as f32;
        if !(t >= self.near && t <= t_max && t.is_finite()) {
            return None;
        }
        Some((t, Vec2::new(v, w) / det))
    }
}
