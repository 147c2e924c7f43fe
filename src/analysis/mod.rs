//! From curves and fields to physics: pure functions on FDR data (fits, regimes), coarse-grained
//! stress and velocity fields of contact snapshots, the friction angle φ, and the MALT theory
//! curve. Nothing here runs a simulation or touches the database.

pub mod bond_order;
pub mod coarse_grain;
pub mod comoving;
pub mod element_test;
pub mod fdr_fit;
pub mod field_frame;
pub mod friction_angle;
pub mod malt;
pub mod phi_readings;
pub mod quadrature;
pub mod slope_profile;
pub mod unified_fit;
