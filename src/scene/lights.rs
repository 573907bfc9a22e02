//! What lights a scene: its `[[light]]`s (or glTF punctual lights), its `[environment]` and its
//! pixel samples (`[render] spp`) — data the scene files give, which `render` integrates.

use glam::{DVec3, Vec3};

/// A light source of the scene file's `[[light]]`.
#[derive(Clone, Debug, PartialEq)]
pub enum Light {
    /// Parallel light travelling along the unit `direction`; a surface facing it receives
    /// `radiance · cos`.
    Directional {
        /// Where the light travels (unit length).
        direction: DVec3,
        /// What a surface facing it receives.
        radiance: Vec3,
    },
    /// A point of `intensity`, received as `intensity · cos / r²`.
    Point {
        /// Where the light is.
        position: DVec3,
        /// Its intensity (colour × strength).
        intensity: Vec3,
    },
    /// A sphere of `radius` about `position` of total `intensity` (as a point light's), sampled
    /// at a point of its surface per pixel sample: its shadows are soft.
    Sphere {
        /// The sphere's centre.
        position: DVec3,
        /// The sphere's radius.
        radius: f64,
        /// Its total intensity, as a point light's.
        intensity: Vec3,
    },
}

/// The light arriving from every direction that hits nothing: `bottom` straight down, `top`
/// straight up, blended linearly in the direction's height.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Environment {
    /// The light straight up.
    pub top: Vec3,
    /// The light straight down.
    pub bottom: Vec3,
}

impl Environment {
    /// The light arriving along `direction`.
    pub fn along(&self, direction: DVec3) -> Vec3 {
        let up = (direction.normalize_or_zero().y as f32 + 1.0) / 2.0;
        self.bottom.lerp(self.top, up)
    }
}

/// A scene's lighting (`[[light]]`, `[environment]`) and its pixel samples (`[render] spp`).
#[derive(Clone, Debug, PartialEq)]
pub struct Lighting {
    /// The scene's lights.
    pub lights: Vec<Light>,
    /// The light from every direction that hits nothing, if any.
    pub environment: Option<Environment>,
    /// Camera rays per pixel for the colour channels (the depth, normal and ids always come from
    /// the pixel-centre ray).
    pub samples_per_pixel: u32,
}

impl Default for Lighting {
    fn default() -> Self {
        Self {
            lights: Vec::new(),
            environment: None,
            samples_per_pixel: 1,
        }
    }
}

impl Lighting {
    /// Whether the scene is lit by its own lights or environment (else: the headlight).
    pub fn is_lit(&self) -> bool {
        !self.lights.is_empty() || self.environment.is_some()
    }

    /// Whether colour needs rays beyond the pixel-centre camera rays that are traced as packets
    /// (shadow rays, bounces, more samples per pixel): those are traced one by one.
    pub fn traces_single_rays(&self) -> bool {
        self.is_lit() || self.samples_per_pixel > 1
    }
}
