//! The embedded DEM kernel: Hertz–Mindlin spheres with rolling resistance in a cylindrical
//! container, pushed by a rigid flat-bottomed cylinder, plus the penetration scene built on it.
//!
//! This module imports nothing from the rest of the crate (no tokio, SQLite, clap or sweep-file
//! types), so it can become its own crate. All quantities are SI.

pub mod boundaries;
pub mod checkpoint;
pub mod clumps;
pub mod hertz_mindlin;
pub mod measure;
pub mod neighbours;
pub mod parallel;
pub mod params;
pub mod particles;
pub mod penetration;
pub mod rigid_body;
pub mod scene;
pub mod shapes;
pub mod simulation;
pub mod size_distribution;
pub mod timestep;
pub mod triaxial;
pub mod vec3;

pub use boundaries::{Intruder, IntruderLoad, IntruderPart, Wall, WallMaterial, WallShape};
pub use params::{ContactParams, GrainMaterial, NumericsParams, RollingModel, SurfaceFriction};
pub use particles::Particles;
pub use simulation::{
    Diagnostics, EnergyAccount, EnergyBalance, EnergySnapshot, EnergyTerms, KernelAbort, Simulation,
};

/// Version of the physics model; part of every job key and checkpoint. Bump it whenever a change
/// can alter any result bit.
pub const MODEL_VERSION: &str = "kphi-dem-2";
