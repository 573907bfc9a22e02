//! Mass-points and Goldman's three quaternion sandwiches (rotation, reflection, perspective) and the
//! inverse perspective sandwich, written on glam types (docs/math.md, "Mass-points", "The three sandwiches").
//!
//! All algebra here is in `f64`: the camera and the instance transforms are computed once per ray (or
//! per vertex) in double precision and only the results are rounded to `f32` for traversal.

use glam::{DQuat, DVec3};
use std::ops::{Add, Mul, Neg, Sub};

/// A quaternion `aO + v`, read as a mass-point: mass `a` at the origin `O` plus the vector `v`.
///
/// `O` is the multiplicative identity and `i² = j² = k² = −O`, `ij = k`, `jk = i`, `ki = j`
/// (docs/math.md, "Mass-points").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quaternion {
    /// The coefficient of `O`: the mass of a mass-point, the scalar part of a quaternion.
    pub mass: f64,
    /// The vector part `v`.
    pub vector: DVec3,
}

/// A mass-point is a quaternion; the alias names the reading used by the perspective sandwich.
pub type MassPoint = Quaternion;

impl Quaternion {
    /// The identity `O`.
    pub const IDENTITY: Self = Self::new(1.0, DVec3::ZERO);

    /// `mass·O + vector`.
    pub const fn new(mass: f64, vector: DVec3) -> Self {
        Self { mass, vector }
    }

    /// The pure vector `v` (mass 0).
    pub const fn pure(vector: DVec3) -> Self {
        Self::new(0.0, vector)
    }

    /// `q(N, θ) = cos θ O + sin θ N`, the unit quaternion in the plane of `O` and the unit vector `N`
    /// (docs/math.md; the analogue of `e^{iθ}`).
    pub fn in_plane(unit_normal: DVec3, angle: f64) -> Self {
        let (sin, cos) = angle.sin_cos();
        Self::new(cos, sin * unit_normal)
    }

    /// The rotation by `angle` about the unit `axis`: `q(axis, angle/2)` (Theorem 1).
    pub fn from_axis_angle(unit_axis: DVec3, angle: f64) -> Self {
        Self::in_plane(unit_axis, angle / 2.0)
    }

    /// From file order `[x, y, z, w]` (glTF and `glam::Quat::from_xyzw` order).
    pub fn from_xyzw(xyzw: [f64; 4]) -> Self {
        Self::new(xyzw[3], DVec3::new(xyzw[0], xyzw[1], xyzw[2]))
    }

    /// To file order `[x, y, z, w]`.
    pub fn to_xyzw(self) -> [f64; 4] {
        [self.vector.x, self.vector.y, self.vector.z, self.mass]
    }

    /// The same quaternion as a glam `DQuat`.
    pub fn to_dquat(self) -> DQuat {
        DQuat::from_xyzw(self.vector.x, self.vector.y, self.vector.z, self.mass)
    }

    /// From a glam `DQuat`.
    pub fn from_dquat(q: DQuat) -> Self {
        Self::new(q.w, DVec3::new(q.x, q.y, q.z))
    }

    /// The conjugate `q* = aO − v`; `(pq)* = q*p*`.
    pub fn conjugate(self) -> Self {
        Self::new(self.mass, -self.vector)
    }

    /// `‖q‖²`, where `q q* = ‖q‖² O`.
    pub fn norm_squared(self) -> f64 {
        self.mass * self.mass + self.vector.length_squared()
    }

    /// `‖q‖`; multiplicative: `‖pq‖ = ‖p‖‖q‖`.
    pub fn norm(self) -> f64 {
        self.norm_squared().sqrt()
    }

    /// `q⁻¹ = q*/‖q‖²`, or `None` for the zero quaternion (or a non-finite one).
    pub fn inverse(self) -> Option<Self> {
        let n2 = self.norm_squared();
        (n2 > 0.0 && n2.is_finite()).then(|| self.conjugate() * (1.0 / n2))
    }

    /// Renormalisation `q / ‖q‖`, which removes floating-point drift from a rotation quaternion
    /// (docs/math.md: a rotation matrix cannot be repaired so simply). `None` for zero or non-finite input.
    pub fn normalized(self) -> Option<Self> {
        let n = self.norm();
        (n > 0.0 && n.is_finite()).then(|| self * (1.0 / n))
    }

    /// Four-dimensional dot product `q₁·q₂` (used by slerp: `cos φ = q₁·q₂`).
    pub fn dot(self, other: Self) -> f64 {
        self.mass * other.mass + self.vector.dot(other.vector)
    }

    /// **Slerp** (docs/math.md, key-frame animation): `sin((1−t)φ)/sinφ · q₁ + sin(tφ)/sinφ · q₂` with
    /// `cos φ = q₁·q₂`, along the short arc (`q₂` negated when `q₁·q₂ < 0`, the same rotation), and
    /// normalised lerp where `φ` is too small for the quotient. For unit `q₁, q₂` and `t ∈ [0, 1]`
    /// the result is a unit quaternion turning at constant angular velocity from `q₁` to `q₂`.
    pub fn slerp(self, other: Self, t: f64) -> Self {
        let cos_phi = self.dot(other);
        let (other, cos_phi) = if cos_phi < 0.0 {
            (-other, -cos_phi)
        } else {
            (other, cos_phi)
        };
        let blend = if cos_phi > 1.0 - 1e-12 {
            self * (1.0 - t) + other * t
        } else {
            let phi = cos_phi.min(1.0).acos();
            let sin_phi = phi.sin();
            self * (((1.0 - t) * phi).sin() / sin_phi) + other * ((t * phi).sin() / sin_phi)
        };
        blend.normalized().unwrap_or(self)
    }

    /// The point `O + v/m` that a mass-point with mass `m ≠ 0` stands for.
    pub fn point(self) -> Option<DVec3> {
        (self.mass != 0.0).then(|| self.vector / self.mass)
    }

    /// **Theorem 1 (rotation sandwich)**: `v ↦ q v q*` rotates `v` by θ about `N` for
    /// `q = q(N, θ/2)`. Literal Hamilton products; `q` must be a unit quaternion.
    #[inline(always)]
    pub fn rotate(self, v: DVec3) -> DVec3 {
        (self * Self::pure(v) * self.conjugate()).vector
    }

    /// The inverse rotation `v ↦ q* v q` of a unit quaternion.
    #[inline(always)]
    pub fn rotate_inverse(self, v: DVec3) -> DVec3 {
        self.conjugate().rotate(v)
    }

    /// **Theorem 2 (reflection sandwich)**: `v ↦ N v N` is the mirror image of `v` in the plane
    /// through the origin perpendicular to the unit vector `N`; equal to `v − 2(v·N)N`.
    pub fn reflect(unit_normal: DVec3, v: DVec3) -> DVec3 {
        let n = Self::pure(unit_normal);
        (n * Self::pure(v) * n).vector
    }

    /// The same (two-sided) sandwich `q p q` used by the perspective maps.
    fn two_sided(self, p: Self) -> Self {
        self * p * self
    }
}

impl Mul for Quaternion {
    type Output = Self;
    /// Hamilton product `(aO + v)(αO + w) = (aα − v·w)O + (αv + aw + v×w)`.
    #[inline(always)]
    fn mul(self, rhs: Self) -> Self {
        Self::new(
            self.mass * rhs.mass - self.vector.dot(rhs.vector),
            rhs.mass * self.vector + self.mass * rhs.vector + self.vector.cross(rhs.vector),
        )
    }
}

impl Mul<f64> for Quaternion {
    type Output = Self;
    fn mul(self, s: f64) -> Self {
        Self::new(self.mass * s, self.vector * s)
    }
}

impl Add for Quaternion {
    type Output = Self;
    fn add(self, rhs: Self) -> Self {
        Self::new(self.mass + rhs.mass, self.vector + rhs.vector)
    }
}

impl Sub for Quaternion {
    type Output = Self;
    fn sub(self, rhs: Self) -> Self {
        Self::new(self.mass - rhs.mass, self.vector - rhs.vector)
    }
}

impl Neg for Quaternion {
    type Output = Self;
    fn neg(self) -> Self {
        Self::new(-self.mass, -self.vector)
    }
}

/// Goldman's perspective sandwich for an eye `E`, a unit view normal `N` and an angle θ ∈ (0, π).
///
/// **Theorems 3–5**: writing `P − E = dN + v` with `v ⊥ N`,
/// `q(N, −θ/2)(P − E)q(N, −θ/2) = d sinθ O + d cosθ N + v`, a mass-point of mass `m = d sinθ`
/// located at the perspective projection of `P` onto the plane `S` at distance `cscθ` from the eye.
/// Its inverse, `p ↦ q(N, θ/2) p q(N, θ/2)`, turns an image-plane point of mass 1 into the ray
/// direction `cscθ N + w` (docs/math.md, "Primary rays from the inverse sandwich").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PerspectiveSandwich {
    /// The eye point `E`.
    pub eye: DVec3,
    /// The unit view normal `N`.
    pub normal: DVec3,
    /// The sandwich angle θ in radians, in (0, π).
    pub theta: f64,
    forward: Quaternion,
    inverse: Quaternion,
    /// `sinθ = 2 cos(θ/2) sin(θ/2)` and `cotθ`, from the half-angle parts of the quaternions
    /// themselves, so that every use of θ agrees with the sandwich's own arithmetic (near θ = π,
    /// `theta.sin()` and the quaternion's `2cs` differ by percent, which shrank the image).
    sin_theta: f64,
    cot_theta: f64,
}

impl PerspectiveSandwich {
    /// The sandwich for eye `E`, unit normal `N` and angle θ ∈ (0, π).
    pub fn new(eye: DVec3, unit_normal: DVec3, theta: f64) -> Self {
        let (sin_half, cos_half) = (theta / 2.0).sin_cos();
        let sin_theta = 2.0 * cos_half * sin_half;
        let cos_theta = (cos_half - sin_half) * (cos_half + sin_half);
        Self {
            eye,
            normal: unit_normal,
            theta,
            forward: Quaternion::in_plane(unit_normal, -theta / 2.0),
            inverse: Quaternion::in_plane(unit_normal, theta / 2.0),
            sin_theta,
            cot_theta: cos_theta / sin_theta,
        }
    }

    /// `sinθ` as the sandwich computes it (`2 cos(θ/2) sin(θ/2)` of its quaternion): the factor
    /// between mass and planar depth.
    pub fn sin_theta(&self) -> f64 {
        self.sin_theta
    }

    /// **Theorem 5**: `q(N, −θ/2)(P − E)q(N, −θ/2)`, the mass-point of `P`; its mass is
    /// `d sinθ` with `d = (P − E)·N` the view depth, and it is the clip-space `w`.
    pub fn project(&self, p: DVec3) -> MassPoint {
        self.forward.two_sided(Quaternion::pure(p - self.eye))
    }

    /// The inverse sandwich `p ↦ q(N, θ/2) p q(N, θ/2)` applied to any mass-point.
    pub fn unproject(&self, mass_point: MassPoint) -> Quaternion {
        self.inverse.two_sided(mass_point)
    }

    /// The point of world space that a mass-point with non-zero mass stands for: the inverse
    /// sandwich gives back the vector `P − E`, so `unproject_point(project(P)) = P`.
    pub fn unproject_point(&self, mass_point: MassPoint) -> DVec3 {
        self.eye + self.unproject(mass_point).vector
    }

    /// The ray direction through the image-plane point `O + cotθ N + w` (mass 1, `w ⊥ N`):
    /// the inverse sandwich gives the pure vector `cscθ N + w`. Along it, the ray parameter of a hit
    /// equals the rasterizer's mass (docs/math.md).
    pub fn ray_direction(&self, image_offset: DVec3) -> DVec3 {
        let image_point = Quaternion::new(1.0, self.cot_theta * self.normal + image_offset);
        self.unproject(image_point).vector
    }
}

#[cfg(test)]
mod tests;
