//! kphi: sweeps of DEM penetration experiments (Feng, Blumenfeld & Liu, Soft Matter 2019) on an
//! embedded kernel, with every job and result in one SQLite database.

pub mod analysis;
pub mod cli;
pub mod db;
pub mod dem;
pub mod pipeline;
pub mod plots;
pub mod sched;
pub mod sweep;
pub mod vtk;
