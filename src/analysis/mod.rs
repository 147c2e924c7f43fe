//! From curves to physics: pure functions on FDR data (fits, regimes) and the MALT theory curve.
//! Nothing here runs a simulation or touches the database.

pub mod fdr_fit;
pub mod malt;
pub mod quadrature;
pub mod unified_fit;
