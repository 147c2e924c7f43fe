//! K_φ that states its window: the local slope dp̃/dh̃_s of the FDR in sliding windows, where
//! h_s is the depth of the intruder bottom below the settled surface in units of R (the surface
//! as `dem::measure` defines it: the mean over 2d columns of the highest grain top, in the
//! annulus between the intruder + 2d and the wall − 2d), so windows of jobs that started at
//! different immersions compare.
//!
//! * The profile: slopes over windows of [`PROFILE_WINDOW`] R every [`PROFILE_STEP`] R, each with
//!   the correlation-aware error of `fdr_fit::fit_line`.
//! * Regime C starts at the first window from which the local slope stops changing: the later
//!   windows (at least [`MIN_STEADY_SPAN`] R of them) agree with their weighted mean within two
//!   errors, and a straight-line trend of slope against depth over them is within two of its
//!   errors of zero. A convex curve whose slope keeps rising never qualifies: "not reached".
//! * A fit range is `steady` when its two halves' slopes agree within two combined errors.

use super::fdr_fit::{fit_line, within, LineFit};

pub const PROFILE_WINDOW: f64 = 0.4;
pub const PROFILE_STEP: f64 = 0.1;
/// The steady part must span at least this much depth (R) of window centres.
pub const MIN_STEADY_SPAN: f64 = 0.8;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalSlope {
    /// Window centre in h_s \[R\].
    pub h_s: f64,
    pub slope: f64,
    pub stderr: f64,
    pub points: usize,
}

fn fit_between(h_s: &[f64], p: &[f64], lo: f64, hi: f64) -> Option<LineFit> {
    let (x, y): (Vec<f64>, Vec<f64>) = h_s
        .iter()
        .zip(p)
        .filter(|(h, _)| within(**h, lo, hi))
        .map(|(a, b)| (*a, *b))
        .unzip();
    fit_line(&x, &y)
}

/// Local slopes of p̃ against h_s over sliding windows.
pub fn local_slopes(h_s: &[f64], p: &[f64], window: f64, step: f64) -> Vec<LocalSlope> {
    let (Some(&first), Some(&last)) = (h_s.first(), h_s.last()) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    let mut k = 0usize;
    loop {
        let lo = first + k as f64 * step;
        let hi = lo + window;
        if hi > last + 1e-9 {
            break;
        }
        if let Some(fit) = fit_between(h_s, p, lo, hi) {
            out.push(LocalSlope {
                h_s: 0.5 * (lo + hi),
                slope: fit.slope,
                stderr: fit.slope_stderr,
                points: fit.n,
            });
        }
        k += 1;
    }
    out
}

/// Whether the slopes of `profile` agree among themselves: each within two errors of their
/// weighted mean, and no significant trend with depth.
fn flat(profile: &[LocalSlope]) -> bool {
    if profile.len() < 3 {
        return false;
    }
    let weights: Vec<f64> = profile
        .iter()
        .map(|s| 1.0 / s.stderr.max(1e-12).powi(2))
        .collect();
    let w_sum: f64 = weights.iter().sum();
    let mean = profile
        .iter()
        .zip(&weights)
        .map(|(s, w)| s.slope * w)
        .sum::<f64>()
        / w_sum;
    if profile
        .iter()
        .any(|s| (s.slope - mean).abs() > 2.0 * s.stderr)
    {
        return false;
    }
    // Weighted trend of slope against depth, with its (independent-window) error inflated by
    // the windows' overlap (a window spans PROFILE_WINDOW / PROFILE_STEP steps).
    let x_mean = profile
        .iter()
        .zip(&weights)
        .map(|(s, w)| s.h_s * w)
        .sum::<f64>()
        / w_sum;
    let sxx: f64 = profile
        .iter()
        .zip(&weights)
        .map(|(s, w)| w * (s.h_s - x_mean).powi(2))
        .sum();
    if sxx <= 0.0 {
        return false;
    }
    let trend = profile
        .iter()
        .zip(&weights)
        .map(|(s, w)| w * (s.h_s - x_mean) * (s.slope - mean))
        .sum::<f64>()
        / sxx;
    let overlap = (PROFILE_WINDOW / PROFILE_STEP).max(1.0);
    let trend_err = (overlap / sxx).sqrt();
    trend.abs() <= 2.0 * trend_err
}

/// The start of regime C in h_s (see the module text), or None when the slope never settles.
pub fn steady_start(profile: &[LocalSlope]) -> Option<f64> {
    let last = profile.last()?.h_s;
    (0..profile.len())
        .take_while(|&i| last - profile[i].h_s >= MIN_STEADY_SPAN - 1e-9)
        .find(|&i| flat(&profile[i..]))
        .map(|i| profile[i].h_s - 0.5 * PROFILE_WINDOW)
}

/// Whether the two halves of [lo, hi] give slopes that agree within two combined errors.
pub fn steady_in(h_s: &[f64], p: &[f64], lo: f64, hi: f64) -> Option<bool> {
    let mid = 0.5 * (lo + hi);
    let a = fit_between(h_s, p, lo, mid)?;
    let b = fit_between(h_s, p, mid, hi)?;
    Some(
        (a.slope - b.slope).abs() <= 2.0 * (a.slope_stderr.powi(2) + b.slope_stderr.powi(2)).sqrt(),
    )
}

/// A K_φ fit over a fixed window of h_s.
pub fn fit_window(h_s: &[f64], p: &[f64], lo: f64, hi: f64) -> Option<LineFit> {
    fit_between(h_s, p, lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn noisy(h: &[f64], f: impl Fn(f64) -> f64, seed: u64) -> Vec<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        h.iter()
            .map(|&x| f(x) + 0.3 * (rng.gen::<f64>() - 0.5))
            .collect()
    }

    #[test]
    fn a_straight_steady_curve_is_found_steady_and_a_convex_one_is_not() {
        let h: Vec<f64> = (0..300).map(|i| 0.3 + i as f64 * 0.008).collect();
        // Linear after a transient: p̃ = 30 h̃ beyond 0.9, softer before.
        let kinked = noisy(
            &h,
            |x| {
                if x < 0.9 {
                    10.0 * x
                } else {
                    9.0 + 30.0 * (x - 0.9)
                }
            },
            1,
        );
        let profile = local_slopes(&h, &kinked, PROFILE_WINDOW, PROFILE_STEP);
        let start = steady_start(&profile).expect("steady");
        assert!((0.85..=1.4).contains(&start), "start {start}");
        let fit = fit_window(&h, &kinked, start, 2.7).unwrap();
        assert!(
            (fit.slope - 30.0).abs() < 3.0 * fit.slope_stderr + 0.2,
            "{fit:?}"
        );
        assert_eq!(steady_in(&h, &kinked, start, 2.7), Some(true));
        // Convex: the slope 20 + 10 h̃ keeps rising.
        let convex = noisy(&h, |x| 20.0 * x + 5.0 * x * x, 2);
        let profile = local_slopes(&h, &convex, PROFILE_WINDOW, PROFILE_STEP);
        assert_eq!(steady_start(&profile), None);
        assert_eq!(steady_in(&h, &convex, 0.3, 2.7), Some(false));
    }

    #[test]
    fn a_sample_on_a_window_edge_counts_whatever_its_last_bit() {
        // The `reduced` sampling: 0.2 mm steps of a 15 mm radius, so every other 0.1 R window
        // edge falls on a sample. Nudging each h_s by one ulp, up or down, must not change
        // which samples a window holds (it once moved a job's regime C from h_s 0.98 to none).
        let h: Vec<f64> = (0..126).map(|i| 0.4632 + i as f64 / 75.0).collect();
        let p = noisy(&h, |x| 20.0 + 35.0 * x, 3);
        let nudged: Vec<f64> = h
            .iter()
            .enumerate()
            .map(|(i, x)| {
                let bits = x.to_bits();
                f64::from_bits(if i % 2 == 0 { bits + 1 } else { bits - 1 })
            })
            .collect();
        let exact = local_slopes(&h, &p, PROFILE_WINDOW, PROFILE_STEP);
        let moved = local_slopes(&nudged, &p, PROFILE_WINDOW, PROFILE_STEP);
        let points = |v: &[LocalSlope]| v.iter().map(|s| s.points).collect::<Vec<_>>();
        assert_eq!(points(&exact), points(&moved));
        // A window whose edges both fall on samples holds 0.4 × 75 + 1 of them.
        assert_eq!(exact[0].points, 31);
        assert_eq!(exact[2].points, 31);
        assert_eq!(steady_start(&exact), steady_start(&moved));
    }
}
