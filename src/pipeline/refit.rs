//! Re-fitting stored force–depth curves without re-running them (`kphi analyse`): the automatic
//! linear fit, an optional user range (method `manual`) and the unified fits, each carrying the
//! stress φ recorded when the job finished.

use crate::db::{FitRow, StoredPhi};

/// The fits of one stored curve, and what could not be fitted (for the caller to report).
pub struct Refit {
    pub rows: Vec<FitRow>,
    pub notes: Vec<String>,
}

/// Fits one curve (h̃, p̃). `psi` is the packing fraction used for the stored automatic fit;
/// `range` a user's fixed h̃ range.
pub fn refit_curve(
    h: &[f64],
    p: &[f64],
    psi: Option<f64>,
    phi: StoredPhi,
    range: Option<(f64, f64)>,
) -> Refit {
    use crate::analysis::fdr_fit::fit_steady_state;
    let dh = if h.len() > 1 { h[1] - h[0] } else { 0.0 };
    let with_phi = |mut row: FitRow| {
        row.phi_deg = phi.phi_deg;
        row.phi_spread_deg = phi.spread_deg;
        row.k_theory = phi.k_theory;
        row
    };
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    let linear = fit_steady_state(h, p, None);
    if let Some(fit) = &linear {
        rows.push(with_phi(super::linear_fit_row(fit, psi, dh)));
    }
    if let Some(r) = range {
        let points = h.iter().filter(|x| **x >= r.0 && **x <= r.1).count();
        match fit_steady_state(h, p, Some(r)) {
            Some(fit) if points >= 5 => {
                let mut row = super::linear_fit_row(&fit, psi, dh);
                row.method = "manual".into();
                rows.push(with_phi(row));
            }
            _ => notes.push(format!(
                "fewer than 5 FDR samples in h̃ ∈ [{}, {}]; no manual fit",
                r.0, r.1
            )),
        }
    }
    rows.extend(super::unified_fits(
        h,
        p,
        linear.as_ref().map(|f| f.line.slope),
        phi.phi_deg,
    ));
    Refit { rows, notes }
}
