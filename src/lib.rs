//! kphi: sweeps of DEM penetration experiments (Feng, Blumenfeld & Liu, Soft Matter 2019) on an
//! embedded kernel, with every job and result in one SQLite database.

// Comparisons are written as negations on purpose where NaN must take the failing branch:
// `!(x > 0.0)` is true for NaN, `x <= 0.0` is not.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Tuple rows of small read queries and the run-control callbacks are clearer spelled out than
// behind one-use aliases.
#![allow(clippy::type_complexity)]

pub mod analysis;
pub mod cli;
pub mod db;
pub mod dem;
pub mod failpoints;
pub mod pipeline;
pub mod plots;
pub mod sched;
pub mod slurm;
pub mod sweep;
pub mod vtk;
