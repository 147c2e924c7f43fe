//! From curves to physics: pure functions on FDR data (fits, regimes). Nothing here runs a
//! simulation or touches the database.

pub mod fdr_fit;
