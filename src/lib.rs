//! quatrace: an offline ray tracer whose cameras and instances are oriented by quaternions and whose
//! perspective is Ron Goldman's quaternion sandwich (docs/math.md: every formula, its theorem and its test).
//!
//! Layout, each module depending only on those before it (docs/architecture.md): [`quat`]
//! (mass-points and sandwiches) → [`camera`] (rays and projection) → [`transform`] (instances) →
//! [`scene`] (TOML, OBJ/MTL and glTF loading; meshes, materials, lights, key frames) → [`outputs`]
//! (no output replaces an input) → [`film`] (tiles, EXR/PNG output) → [`accel`] (two-level obvhs
//! BVH, with [`cpu`] choosing its kernel) → [`render`] (the ray tracer: primary rays, headlight
//! shading, the lit integrator) → [`raster`] (the forward sandwich) → [`depth_check`] (the two
//! compared) → [`farm`] (windows, merge, Slurm), [`memory`] (the budget checked before work) and
//! [`bench`](mod@bench) → [`cli`] (the command line).

// `!(x > 0.0)` rather than `x <= 0.0` is deliberate throughout: NaN must fail the test.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
#![warn(missing_docs)]

pub mod accel;
pub mod bench;
pub mod camera;
pub mod cli;
pub mod cpu;
pub mod depth_check;
pub mod farm;
pub mod film;
pub mod memory;
pub mod outputs;
pub mod quat;
pub mod raster;
pub mod render;
pub mod scene;
pub mod transform;
