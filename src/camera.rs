//! The quaternion camera: primary rays by the inverse perspective sandwich, projection by the forward
//! one, and the pixel convention that maps between them (docs/math.md, "Camera convention").
//!
//! A camera is an eye `E` and a unit quaternion `q_c` mapping camera-local directions to world:
//! right `R = q_c X q_c*`, up `U = q_c Y q_c*`, view normal `N = q_c (−Z) q_c*`.

use crate::quat::{MassPoint, PerspectiveSandwich, Quaternion};
use glam::{DMat3, DVec3};

/// The near plane of both paths as a planar depth `(P − E)·N`: nearer surfaces are not drawn. In
/// mass it is `NEAR_DEPTH · sinθ` ([`Camera::near_mass`]), so it does not move with θ.
pub const NEAR_DEPTH: f64 = 1e-4;

/// A pinhole camera oriented by a unit quaternion, projecting with Goldman's sandwich.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// The eye `E`.
    pub position: DVec3,
    /// Unit quaternion `q_c` mapping camera-local directions to world.
    pub orientation: Quaternion,
    /// Vertical field of view φ in radians, in (0, π).
    pub fov_y: f64,
    /// Sandwich angle θ in radians, in (0, π).
    pub theta: f64,
    /// Image width W in pixels.
    pub width: u32,
    /// Image height H in pixels.
    pub height: u32,
    right: DVec3,
    up: DVec3,
    sandwich: PerspectiveSandwich,
    /// `cscθ · tan(φ/2)`: the half-height of the image on the plane S at distance `cscθ`.
    image_half_height: f64,
    sin_theta: f64,
    /// The inverse sandwich applied to the image point of raster position (0, 0) …
    corner_direction: DVec3,
    /// … and to the image-plane steps of one pixel right and one pixel down (it is linear).
    step_x: DVec3,
    step_y: DVec3,
}

impl Camera {
    /// A camera at `position` with unit `orientation`, vertical fov and θ in radians.
    pub fn new(
        position: DVec3,
        orientation: Quaternion,
        fov_y: f64,
        theta: f64,
        width: u32,
        height: u32,
    ) -> Self {
        let normal = orientation.rotate(DVec3::NEG_Z);
        let sandwich = PerspectiveSandwich::new(position, normal, theta);
        let sin_theta = sandwich.sin_theta();
        let mut camera = Self {
            position,
            orientation,
            fov_y,
            theta,
            width,
            height,
            right: orientation.rotate(DVec3::X),
            up: orientation.rotate(DVec3::Y),
            sandwich,
            image_half_height: (fov_y / 2.0).tan() / sin_theta,
            sin_theta,
            corner_direction: DVec3::ZERO,
            step_x: DVec3::ZERO,
            step_y: DVec3::ZERO,
        };
        // The inverse sandwich is linear: apply it once to the image point of raster (0, 0) and to
        // the two one-pixel steps of w; a pixel's ray is then their affine combination.
        let unproject_step = |w: DVec3| camera.sandwich.unproject(Quaternion::pure(w)).vector;
        camera.corner_direction = camera
            .sandwich
            .ray_direction(camera.image_offset_from_ndc(-1.0, 1.0));
        camera.step_x = unproject_step(camera.image_offset_from_ndc(2.0 / f64::from(width), 0.0));
        camera.step_y = unproject_step(camera.image_offset_from_ndc(0.0, -2.0 / f64::from(height)));
        camera
    }

    /// The same camera at another resolution.
    pub fn with_resolution(&self, width: u32, height: u32) -> Self {
        Self::new(
            self.position,
            self.orientation,
            self.fov_y,
            self.theta,
            width,
            height,
        )
    }

    /// The unit view normal `N = q_c (−Z) q_c*`.
    pub fn view_normal(&self) -> DVec3 {
        self.sandwich.normal
    }

    /// The unit right vector `R = q_c X q_c*`.
    pub fn right(&self) -> DVec3 {
        self.right
    }

    /// The unit up vector `U = q_c Y q_c*`.
    pub fn up(&self) -> DVec3 {
        self.up
    }

    /// The aspect ratio `a = W/H`.
    pub fn aspect(&self) -> f64 {
        f64::from(self.width) / f64::from(self.height)
    }

    /// `sinθ`, the factor between mass (= ray parameter) and planar depth.
    pub fn sin_theta(&self) -> f64 {
        self.sin_theta
    }

    /// The near plane of both paths in mass (= ray parameter): `m = d sinθ` at the planar depth
    /// [`NEAR_DEPTH`], so that the same geometry is cut at every θ. Rounded to `f32`, the
    /// traversal's type, and used as such by the rasterizer too.
    pub fn near_mass(&self) -> f32 {
        (NEAR_DEPTH * self.sin_theta) as f32
    }

    /// Planar view depth from a mass or ray parameter: `d = m / sinθ = t / sinθ` (docs/math.md).
    pub fn depth_from_mass(&self, mass: f64) -> f64 {
        mass / self.sin_theta()
    }

    /// NDC of a raster position (pixel centre of (i, j) is (i + ½, j + ½)):
    /// `x = 2·px/W − 1`, `y = 1 − 2·py/H`.
    pub fn ndc_from_raster(&self, px: f64, py: f64) -> (f64, f64) {
        (
            2.0 * px / f64::from(self.width) - 1.0,
            1.0 - 2.0 * py / f64::from(self.height),
        )
    }

    /// The exact inverse of [`Camera::ndc_from_raster`].
    pub fn raster_from_ndc(&self, x: f64, y: f64) -> (f64, f64) {
        (
            (x + 1.0) * f64::from(self.width) / 2.0,
            (1.0 - y) * f64::from(self.height) / 2.0,
        )
    }

    /// The image-plane offset `w = cscθ · tan(φ/2) · (x·a·R + y·U)` of an NDC position.
    pub fn image_offset_from_ndc(&self, x: f64, y: f64) -> DVec3 {
        self.image_half_height * (x * self.aspect() * self.right + y * self.up)
    }

    /// The primary ray direction through a raster position, by the inverse perspective sandwich:
    /// `q(N, θ/2)(O + cotθ N + w)q(N, θ/2) = cscθ N + w`. It is deliberately not normalised, so the
    /// ray parameter of a hit is its mass. Since `w` is affine in the raster position and the
    /// sandwich is linear, this is the sandwiched corner plus `px` and `py` sandwiched pixel steps.
    #[inline(always)]
    pub fn ray_direction(&self, px: f64, py: f64) -> DVec3 {
        self.corner_direction + px * self.step_x + py * self.step_y
    }

    /// The ray direction through the centre of pixel (i, j).
    #[inline(always)]
    pub fn pixel_ray_direction(&self, i: u32, j: u32) -> DVec3 {
        self.ray_direction(f64::from(i) + 0.5, f64::from(j) + 0.5)
    }

    /// The forward perspective sandwich `q(N,−θ/2)(P − E)q(N,−θ/2)` (Theorem 5): a mass-point whose
    /// mass `d sinθ` is the clip-space w.
    pub fn project(&self, p: DVec3) -> MassPoint {
        self.sandwich.project(p)
    }

    /// Raster position of a mass-point with non-zero mass: its point is `O + cotθ N + w`, and `w`
    /// maps back through the inverse of the pixel mapping.
    pub fn raster_from_mass_point(&self, mass_point: MassPoint) -> Option<(f64, f64)> {
        let point = mass_point.point()?;
        let x = point.dot(self.right) / (self.image_half_height * self.aspect());
        let y = point.dot(self.up) / self.image_half_height;
        Some(self.raster_from_ndc(x, y))
    }
}

/// Why an orientation given as `look_at` + `up` cannot be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LookAtError {
    /// `look_at` equals the position.
    TargetAtEye,
    /// `up` is zero or parallel to the view direction.
    UpParallelToView,
}

/// The unit quaternion whose camera looks from `eye` towards `target` with `up` as near to its up
/// vector as the view allows: `q_c` maps (X, Y, −Z) to (R, U, N).
pub fn look_at_orientation(
    eye: DVec3,
    target: DVec3,
    up: DVec3,
) -> Result<Quaternion, LookAtError> {
    let view = target - eye;
    if !(view.length() > 0.0) {
        return Err(LookAtError::TargetAtEye);
    }
    let normal = view.normalize();
    let side = normal.cross(up);
    if !(side.length() > 1e-9 * up.length()) || !(up.length() > 0.0) {
        return Err(LookAtError::UpParallelToView);
    }
    let right = side.normalize();
    let true_up = right.cross(normal);
    let basis = DMat3::from_cols(right, true_up, -normal);
    Ok(Quaternion::from_dquat(glam::DQuat::from_mat3(&basis)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{dcamera::rh, DVec4};
    use proptest::prelude::*;

    fn unit_quaternion() -> impl Strategy<Value = Quaternion> {
        (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64).prop_filter_map(
            "too short",
            |(w, x, y, z)| {
                let q = Quaternion::new(w, DVec3::new(x, y, z));
                (q.norm() > 1e-2).then(|| q.normalized()).flatten()
            },
        )
    }

    fn camera() -> impl Strategy<Value = Camera> {
        (
            (-20.0..20.0f64, -20.0..20.0f64, -20.0..20.0f64),
            unit_quaternion(),
            0.1..3.0f64,
            0.05..3.09f64,
            1u32..4000,
            1u32..4000,
        )
            .prop_map(|((x, y, z), q, fov, theta, w, h)| {
                Camera::new(DVec3::new(x, y, z), q, fov, theta, w, h)
            })
    }

    /// The textbook pinhole ray of docs/math.md's convention, through the plane at unit distance.
    fn pinhole_direction(camera: &Camera, px: f64, py: f64) -> DVec3 {
        let (x, y) = camera.ndc_from_raster(px, py);
        let t = (camera.fov_y / 2.0).tan();
        camera.view_normal() + t * (x * camera.aspect() * camera.right() + y * camera.up())
    }

    #[test]
    fn identity_camera_looks_down_minus_z() {
        let c = Camera::new(DVec3::ZERO, Quaternion::IDENTITY, 1.0, 1.0, 4, 2);
        assert_eq!(c.view_normal(), DVec3::NEG_Z);
        assert_eq!(c.right(), DVec3::X);
        assert_eq!(c.up(), DVec3::Y);
    }

    #[test]
    fn look_at_rejects_degenerate_input() {
        let e = DVec3::new(1.0, 2.0, 3.0);
        assert_eq!(
            look_at_orientation(e, e, DVec3::Y),
            Err(LookAtError::TargetAtEye)
        );
        assert_eq!(
            look_at_orientation(e, e + DVec3::Y, DVec3::Y),
            Err(LookAtError::UpParallelToView)
        );
        assert_eq!(
            look_at_orientation(e, e + DVec3::X, DVec3::ZERO),
            Err(LookAtError::UpParallelToView)
        );
    }

    proptest! {
        /// Primary rays from the inverse sandwich equal the textbook pinhole rays to 1e-6.
        #[test]
        fn sandwich_rays_equal_pinhole_rays(c in camera(), u in 0.0..1.0f64, v in 0.0..1.0f64) {
            let (px, py) = (u * f64::from(c.width), v * f64::from(c.height));
            let sandwich = c.ray_direction(px, py).normalize();
            let pinhole = pinhole_direction(&c, px, py).normalize();
            prop_assert!((sandwich - pinhole).length() <= 1e-6, "{sandwich} vs {pinhole}");
        }

        /// The mass is the clip-space w of glam's standard OpenGL perspective for the same camera
        /// (times sinθ), and the raster mapping agrees with its NDC.
        #[test]
        fn mass_is_clip_w_of_standard_perspective(
            c in camera(), p in (-30.0..30.0f64, -30.0..30.0f64, -30.0..30.0f64)
        ) {
            let p = DVec3::new(p.0, p.1, p.2);
            let view = rh::view::look_to_mat4(c.position, c.view_normal(), c.up());
            let proj = rh::proj::opengl::perspective(c.fov_y, c.aspect(), 0.1, 100.0);
            let clip = proj * view * DVec4::new(p.x, p.y, p.z, 1.0);
            let mp = c.project(p);
            let scale = (p - c.position).length().max(1.0);
            prop_assert!((mp.mass - clip.w * c.sin_theta()).abs() <= 1e-9 * scale);
            prop_assume!(clip.w > 0.1);
            let (rx, ry) = c.raster_from_mass_point(mp).unwrap();
            let (x, y) = c.ndc_from_raster(rx, ry);
            let tol = 1e-7 * (1.0 + scale / clip.w);
            prop_assert!((x - clip.x / clip.w).abs() <= tol, "{x} vs {}", clip.x / clip.w);
            prop_assert!((y - clip.y / clip.w).abs() <= tol, "{y} vs {}", clip.y / clip.w);
        }

        /// Rolling the camera about its view normal changes no mass.
        #[test]
        fn roll_leaves_mass_unchanged(
            c in camera(), roll in -3.2..3.2f64, p in (-30.0..30.0f64, -30.0..30.0f64, -30.0..30.0f64)
        ) {
            let p = DVec3::new(p.0, p.1, p.2);
            let rolled_q = Quaternion::from_axis_angle(c.view_normal(), roll) * c.orientation;
            let rolled = Camera::new(c.position, rolled_q, c.fov_y, c.theta, c.width, c.height);
            prop_assert!((rolled.view_normal() - c.view_normal()).length() <= 1e-12);
            let scale = (p - c.position).length().max(1.0);
            prop_assert!((rolled.project(p).mass - c.project(p).mass).abs() <= 1e-12 * scale);
        }

        /// The raster mapping is the exact inverse of the ray mapping: the point at ray parameter t
        /// through (px, py) projects back to (px, py) with mass t.
        #[test]
        fn raster_mapping_inverts_ray_mapping(
            c in camera(), u in 0.0..1.0f64, v in 0.0..1.0f64, t in 0.01..50.0f64
        ) {
            let (px, py) = (u * f64::from(c.width), v * f64::from(c.height));
            let hit = c.position + t * c.ray_direction(px, py);
            let mp = c.project(hit);
            prop_assert!((mp.mass - t).abs() <= 1e-9 * t.max(1.0));
            let (rx, ry) = c.raster_from_mass_point(mp).unwrap();
            prop_assert!((rx - px).abs() <= 1e-6 && (ry - py).abs() <= 1e-6, "({rx},{ry}) vs ({px},{py})");
        }

        /// look_at + up builds a unit quaternion whose view normal points at the target.
        #[test]
        fn look_at_points_the_view_normal(
            e in (-9.0..9.0f64, -9.0..9.0f64, -9.0..9.0f64), t in (-9.0..9.0f64, -9.0..9.0f64, -9.0..9.0f64)
        ) {
            let (e, t) = (DVec3::new(e.0, e.1, e.2), DVec3::new(t.0, t.1, t.2));
            prop_assume!((t - e).length() > 1e-3 && (t - e).normalize().cross(DVec3::Y).length() > 1e-3);
            let q = look_at_orientation(e, t, DVec3::Y).unwrap();
            prop_assert!((q.norm() - 1.0).abs() <= 1e-12);
            let c = Camera::new(e, q, 1.0, 1.0, 8, 8);
            prop_assert!((c.view_normal() - (t - e).normalize()).length() <= 1e-9);
            prop_assert!(c.right().dot(DVec3::Y).abs() <= 1e-9, "no roll: right stays horizontal");
            prop_assert!(c.up().dot(DVec3::Y) > 0.0);
        }
    }
}
