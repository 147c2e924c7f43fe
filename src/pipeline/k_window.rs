//! K_φ of every job of a convergence report over one common window, instead of each job's own
//! automatic window: of h̃ (the intruder's travel, in R), which compares every job in the same
//! regime of its penetration (regimes A and B are set by the travel), or of h_s (the depth of the
//! intruder bottom below the settled surface, in R), which compares them at the same depth when
//! they started at the same immersion.
//! The automatic fit starts where it finds h̃_B, which on single `reduced` seeds can land late
//! and leave half a radius of noisy curve (one such job read K_φ 9.3 beside 24–28 for its
//! siblings); on convex curves the slope also depends on where the window sits. A common window
//! compares every job at the same depth below the surface, so a knob's paired difference carries
//! neither effect. Recomputed from the stored curves, in a database or an export, without a
//! re-run; an analysis setting, in no key.

use crate::analysis::slope_profile::fit_window;
use crate::db::ConvergenceRow;

/// Which depth a common window is in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KWindow {
    /// h̃ = travel / R.
    Travel(f64, f64),
    /// h_s = depth of the intruder bottom below the settled surface / R.
    BelowSurface(f64, f64),
}

impl KWindow {
    pub fn bounds(&self) -> (f64, f64) {
        match *self {
            KWindow::Travel(a, b) | KWindow::BelowSurface(a, b) => (a, b),
        }
    }
    /// "h̃ 0.8–1.6" or "h_s 1–2".
    pub fn label(&self) -> String {
        match *self {
            KWindow::Travel(a, b) => format!("h̃ {a}–{b}"),
            KWindow::BelowSurface(a, b) => format!("h_s {a}–{b}"),
        }
    }
}

/// One job's curve: the window's depth (h̃ or h_s) and p̃ per sample.
pub struct Curve {
    pub h_s: Vec<f64>,
    pub p: Vec<f64>,
}

/// K_φ ± its correlation-aware error over [lo, hi] of the curve's depth, if the curve covers the window (its
/// first sample at most one spacing after `lo`, its last at most one before `hi`) with at least
/// five samples.
pub fn k_in_window(curve: &Curve, (lo, hi): (f64, f64)) -> Option<(f64, f64)> {
    let (first, last) = (*curve.h_s.first()?, *curve.h_s.last()?);
    let spacing = if curve.h_s.len() > 1 {
        (last - first) / (curve.h_s.len() - 1) as f64
    } else {
        return None;
    };
    if first > lo + spacing || last < hi - spacing {
        return None;
    }
    let line = fit_window(&curve.h_s, &curve.p, lo, hi)?;
    (line.n >= 5).then_some((line.slope, line.slope_stderr))
}

/// Replaces each row's K_φ by its fit over `window`; `curve_of` gives a job's curve. Rows whose
/// curve is missing or does not cover the window lose their K_φ, and are named in the returned
/// notes.
pub fn refit_rows(
    rows: &mut [ConvergenceRow],
    window: KWindow,
    mut curve_of: impl FnMut(&ConvergenceRow) -> Option<Curve>,
) -> Vec<String> {
    let mut notes = Vec::new();
    for row in rows.iter_mut() {
        let fit = curve_of(row).and_then(|c| k_in_window(&c, window.bounds()));
        if fit.is_none() {
            notes.push(format!(
                "job {}: its curve does not cover {}; no K_φ",
                &row.job_key[..12.min(row.job_key.len())],
                window.label()
            ));
        }
        row.k_phi = fit.map(|f| f.0);
        row.k_phi_stderr = fit.map(|f| f.1);
    }
    notes
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(offset: f64, slope: f64) -> Curve {
        let h_s: Vec<f64> = (0..160).map(|i| offset + i as f64 / 75.0).collect();
        // Convex: the local slope grows with depth, p̃ = slope·h + 5h².
        let p = h_s.iter().map(|x| slope * x + 5.0 * x * x).collect();
        Curve { h_s, p }
    }

    #[test]
    fn a_common_window_reads_the_local_slope_there_whatever_the_start() {
        // Two jobs that started at different immersions: over h_s 1.0–2.0 both read the
        // slope of p̃ = 30h + 5h² at the window's centre, 30 + 10·1.5 = 45 (to the half
        // spacing by which the samples inside miss the centre).
        for offset in [0.3, 0.5] {
            let (k, error) = k_in_window(&curve(offset, 30.0), (1.0, 2.0)).unwrap();
            assert!((k - 45.0).abs() < 0.1, "{k}");
            assert!(error.is_finite());
        }
    }

    #[test]
    fn a_window_the_curve_does_not_cover_gives_no_k() {
        // The curve spans h_s 0.5–2.62: a window to 2.8 is refused, not fitted on a part.
        assert!(k_in_window(&curve(0.5, 30.0), (1.0, 2.8)).is_none());
        assert!(k_in_window(&curve(1.2, 30.0), (1.0, 2.0)).is_none());
        let mut rows = vec![ConvergenceRow {
            parameter: String::new(),
            value: None,
            replica: 0,
            job_key: "0123456789abcdef".into(),
            params_json: String::new(),
            k_phi: Some(1.0),
            k_phi_stderr: Some(1.0),
            phi_deg: None,
            phi_error_deg: None,
            wall_seconds: None,
            energy_residual: None,
        }];
        let notes = refit_rows(&mut rows, KWindow::BelowSurface(1.0, 2.8), |_| {
            Some(curve(0.5, 30.0))
        });
        assert_eq!(rows[0].k_phi, None);
        assert!(notes[0].contains("0123456789ab"), "{notes:?}");
    }
}
