//! quatrace: an offline ray tracer whose cameras and instances are oriented by quaternions and whose
//! perspective is Ron Goldman's quaternion sandwich (docs/math.md: every formula, its theorem and its test).
//!
//! Layout: [`quat`] (mass-points and sandwiches) → [`camera`] (rays and projection) →
//! [`scene`] (TOML/OBJ loading) → [`transform`] (instances) → [`accel`] (two-level obvhs BVH) →
//! [`render`] (tiles, shading, depth) with
//! [`lighting`] (lights, shadows, mirrors, pixel samples) → [`film`] (EXR/PNG output) → [`farm`]
//! (windows, merge, Slurm) → [`cli`] (the command line, which
//! checks the [`memory`] budget and, with [`outputs`], that no output replaces an input, before the
//! work starts).

// `!(x > 0.0)` rather than `x <= 0.0` is deliberate throughout: NaN must fail the test.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod accel;
pub mod bench;
pub mod camera;
pub mod cli;
pub mod cpu;
pub mod depth_check;
pub mod farm;
pub mod film;
pub mod lighting;
pub mod memory;
pub mod outputs;
pub mod quat;
pub mod raster;
pub mod render;
pub mod scene;
pub mod transform;
