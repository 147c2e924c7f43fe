//! Re-fitting stored force–depth curves without re-running them (`kphi analyse`): the automatic
//! linear fit, an optional user range in h̃ (method `manual`), an optional campaign window in
//! h_s (method `window-hs`), the automatic fit with the averaged-field φ (`auto-mc`) and the
//! unified fits. Every linear fit states its window in h_s and whether it is steady.

use crate::analysis::slope_profile::{fit_window, steady_in};
use crate::db::{FitRow, StoredPhi};

/// Everything stored about one job that its fits need.
pub struct RefitInputs<'a> {
    pub h: &'a [f64],
    pub p: &'a [f64],
    /// (settled surface − intruder start)/R, when known: h_s = h̃ + offset.
    pub hs_offset: Option<f64>,
    pub psi: Option<f64>,
    /// The single-frame φ recorded when the job finished.
    pub phi: StoredPhi,
    /// The averaged-field φ (chosen reading) and its error, when the job has one.
    pub phi_mc: Option<(f64, Option<f64>)>,
}

/// The fits of one stored curve, and what could not be fitted (for the caller to report).
pub struct Refit {
    pub rows: Vec<FitRow>,
    pub notes: Vec<String>,
}

/// Fits one curve. `range` is a user's fixed h̃ range; `window_hs` a campaign's window in h_s.
pub fn refit_curve(
    inputs: &RefitInputs,
    range: Option<(f64, f64)>,
    window_hs: Option<(f64, f64)>,
) -> Refit {
    use crate::analysis::fdr_fit::fit_steady_state;
    let (h, p) = (inputs.h, inputs.p);
    let dh = if h.len() > 1 { h[1] - h[0] } else { 0.0 };
    let h_s: Option<Vec<f64>> = inputs.hs_offset.map(|o| h.iter().map(|x| x + o).collect());
    let with_window = |mut row: FitRow| {
        if let (Some(o), Some(h_s), Some(lo), Some(hi)) =
            (inputs.hs_offset, &h_s, row.fit_h_min, row.fit_h_max)
        {
            row.fit_hs_min = Some(lo + o);
            row.fit_hs_max = Some(hi + o);
            row.steady = steady_in(h_s, p, lo + o, hi + o);
        }
        row
    };
    let with_phi = |mut row: FitRow| {
        row.phi_deg = inputs.phi.phi_deg;
        row.phi_spread_deg = inputs.phi.spread_deg;
        row.k_theory = inputs.phi.k_theory;
        with_window(row)
    };
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    let linear = fit_steady_state(h, p, None);
    if let Some(fit) = &linear {
        let auto = with_phi(super::linear_fit_row(fit, inputs.psi, dh));
        if let Some((phi, error)) = inputs.phi_mc {
            let mut mc = auto.clone();
            mc.method = "auto-mc".into();
            mc.phi_deg = Some(phi);
            mc.phi_spread_deg = error;
            mc.k_theory = crate::analysis::malt::k_of_phi_deg(phi).ok();
            rows.push(auto);
            rows.push(mc);
        } else {
            rows.push(auto);
        }
    }
    if let Some(r) = range {
        let points = h.iter().filter(|x| **x >= r.0 && **x <= r.1).count();
        match fit_steady_state(h, p, Some(r)) {
            Some(fit) if points >= 5 => {
                let mut row = super::linear_fit_row(&fit, inputs.psi, dh);
                row.method = "manual".into();
                rows.push(with_phi(row));
            }
            _ => notes.push(format!(
                "fewer than 5 FDR samples in h̃ ∈ [{}, {}]; no manual fit",
                r.0, r.1
            )),
        }
    }
    if let Some((lo, hi)) = window_hs {
        match (&h_s, inputs.hs_offset) {
            (Some(h_s), Some(offset)) => match fit_window(h_s, p, lo, hi) {
                Some(line) if line.n >= 5 => {
                    let row = FitRow {
                        method: "window-hs".into(),
                        k_phi: Some(line.slope),
                        k_phi_stderr: Some(line.slope_stderr),
                        k_phi_stderr_naive: Some(line.slope_stderr_naive),
                        p0: Some(line.intercept),
                        r2: Some(line.r2),
                        fit_h_min: Some(lo - offset),
                        fit_h_max: Some(hi - offset),
                        n_points: Some(line.n as i64),
                        correlation_length: Some(line.tau_int * dh),
                        psi_used: inputs.psi,
                        ..Default::default()
                    };
                    // A campaign window carries the averaged-field φ only (never the single frame).
                    let mut row = with_window(row);
                    if let Some((phi, error)) = inputs.phi_mc {
                        row.phi_deg = Some(phi);
                        row.phi_spread_deg = error;
                        row.k_theory = crate::analysis::malt::k_of_phi_deg(phi).ok();
                    }
                    rows.push(row);
                }
                _ => notes.push(format!(
                    "fewer than 5 FDR samples in h_s ∈ [{lo}, {hi}]; no window-hs fit"
                )),
            },
            _ => notes.push("no settled-surface height stored; no window-hs fit".into()),
        }
    }
    rows.extend(super::unified_fits(
        h,
        p,
        linear.as_ref().map(|f| f.line.slope),
        inputs.phi.phi_deg,
    ));
    Refit { rows, notes }
}
