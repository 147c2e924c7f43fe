//! Convergence tables of a one-knob-at-a-time campaign (`kphi report convergence`): per knob and
//! value the seed mean of K_φ and of the averaged-field φ, and their differences Δ from the knob's
//! finest studied value. Where the same replicas ran at both values (same seeds, and for
//! penetration-only knobs the same beds), Δ is the mean of the paired differences and σ_Δ their
//! standard error; otherwise σ_Δ combines the two seed standard errors. A difference counts as
//! resolved only when |Δ| > 2σ_Δ.

use crate::db::ConvergenceRow;
use crate::sweep::params::{params_from_json, penetration_dt_of, spec, Kind, Value};
use std::collections::BTreeMap;

/// Which end of a knob's range is the most accurate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Finest {
    Smallest,
    Largest,
}

/// The finest end of the knobs this table knows; any other knob is compared with the baseline.
pub fn finest_end(knob: &str) -> Option<Finest> {
    Some(match knob {
        "numerics.dt_fraction"
        | "numerics.penetration_dt_fraction"
        | "grain.diameter"
        | "preparation.settle_energy_ratio"
        | "intruder.speed" => Finest::Smallest,
        "container.diameter" | "bed.height" | "preparation.settle_time_cap" => Finest::Largest,
        _ => return None,
    })
}

/// A mean with its standard error (None below two values) and count.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Mean {
    pub mean: f64,
    pub stderr: Option<f64>,
    pub n: usize,
}

fn mean_of(values: &[f64]) -> Option<Mean> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let stderr = (n >= 2).then(|| {
        let var = values.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        (var / n as f64).sqrt()
    });
    Some(Mean { mean, stderr, n })
}

/// Δ from the finest value, its error and whether it was paired.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Difference {
    pub delta: f64,
    pub sigma: Option<f64>,
    pub paired: bool,
    /// A side ran one seed, so its error is that run's own σ̂ (the single-run error bar, which
    /// the baseline's σ̂/s check validates), not a seed standard error.
    pub single_run: bool,
}

impl Difference {
    pub fn resolved(&self) -> Option<bool> {
        self.sigma.map(|s| self.delta.abs() > 2.0 * s)
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct KnobValue {
    pub value: f64,
    pub k_phi: Option<Mean>,
    pub phi: Option<Mean>,
    pub k_delta: Option<Difference>,
    pub phi_delta: Option<Difference>,
    pub wall_seconds: Option<Mean>,
    /// Mean |R| / W_int of the energy balance (jobs that kept the books).
    pub energy_residual: Option<Mean>,
    pub is_reference: bool,
}

#[derive(Clone, Debug, PartialEq)]
pub struct KnobTable {
    pub knob: String,
    pub reference: f64,
    pub values: Vec<KnobValue>,
}

/// The knob's effective value in a job (the penetration's step defaults to the preparation's);
/// a choice (text) knob is the index of its value among the choices.
pub(crate) fn knob_value(knob: &str, params_json: &str) -> Option<f64> {
    let params = params_from_json(params_json).ok()?;
    if knob == "numerics.penetration_dt_fraction" {
        return Some(
            penetration_dt_of(&params).unwrap_or(params.get("numerics.dt_fraction")?.as_f64()),
        );
    }
    match params.get(knob)? {
        Value::Text(text) => choice_index(knob, text).map(|i| i as f64),
        other => Some(other.as_f64()),
    }
}

pub(crate) fn choice_index(knob: &str, text: &str) -> Option<usize> {
    match spec(knob)?.kind {
        Kind::Choice(options) => options.iter().position(|o| *o == text),
        _ => None,
    }
}

/// How a knob's value reads in a table: the number, or the choice's name.
pub fn knob_label(knob: &str, value: f64) -> String {
    match spec(knob).map(|s| s.kind) {
        Some(Kind::Choice(options)) if value >= 0.0 && (value as usize) < options.len() => {
            options[value as usize].to_string()
        }
        _ => format!("{value}"),
    }
}

/// Replica → value, and replica → that run's own σ̂.
type Column = (BTreeMap<i64, f64>, BTreeMap<i64, f64>);

/// The mean of one side, its standard error (the one run's σ̂ when there is one seed) and
/// whether it is a single run's.
fn side_mean((values, sigmas): &Column) -> Option<(f64, Option<f64>, bool)> {
    let m = mean_of(&values.values().copied().collect::<Vec<_>>())?;
    Some(match m.stderr {
        Some(se) => (m.mean, Some(se), false),
        None => {
            let only = values.keys().next().and_then(|r| sigmas.get(r)).copied();
            (m.mean, only, true)
        }
    })
}

fn difference(at: &Column, reference: &Column) -> Option<Difference> {
    let paired: Vec<f64> =
        at.0.iter()
            .filter_map(|(r, x)| reference.0.get(r).map(|y| x - y))
            .collect();
    if paired.len() >= 2 {
        let m = mean_of(&paired)?;
        return Some(Difference {
            delta: m.mean,
            sigma: m.stderr,
            paired: true,
            single_run: false,
        });
    }
    let (a, a_se, a_single) = side_mean(at)?;
    let (b, b_se, b_single) = side_mean(reference)?;
    Some(Difference {
        delta: a - b,
        sigma: match (a_se, b_se) {
            (Some(x), Some(y)) => Some((x * x + y * y).sqrt()),
            _ => None,
        },
        paired: false,
        single_run: a_single || b_single,
    })
}

/// Per replica: K_φ, φ, wall seconds, |R| / W_int, σ̂ of K_φ, σ̂ of φ.
type Columns = (
    Option<f64>,
    Option<f64>,
    Option<f64>,
    Option<f64>,
    Option<f64>,
    Option<f64>,
);

/// One table per varied knob of the campaign (baseline jobs join every knob at their value).
pub fn knob_tables(rows: &[ConvergenceRow]) -> Vec<KnobTable> {
    let mut knobs: Vec<String> = rows
        .iter()
        .filter(|r| !r.parameter.is_empty() && !r.parameter.contains(','))
        .map(|r| r.parameter.clone())
        .collect();
    knobs.sort();
    knobs.dedup();
    let mut tables = Vec::new();
    for knob in knobs {
        // value (as bits, for grouping) → replica → (K, φ, wall, |R|/W_int)
        let mut by_value: BTreeMap<u64, BTreeMap<i64, Columns>> = BTreeMap::new();
        for r in rows
            .iter()
            .filter(|r| r.parameter.is_empty() || r.parameter == knob)
        {
            let Some(v) = knob_value(&knob, &r.params_json) else {
                continue;
            };
            by_value.entry(v.to_bits()).or_default().insert(
                r.replica,
                (
                    r.k_phi,
                    r.phi_deg,
                    r.wall_seconds,
                    r.energy_residual,
                    r.k_phi_stderr,
                    r.phi_error_deg,
                ),
            );
        }
        let values: Vec<f64> = by_value.keys().map(|b| f64::from_bits(*b)).collect();
        let mut sorted = values.clone();
        sorted.sort_by(f64::total_cmp);
        let baseline = rows
            .iter()
            .find(|r| r.parameter.is_empty())
            .and_then(|r| knob_value(&knob, &r.params_json));
        let reference = match finest_end(&knob) {
            Some(Finest::Smallest) => sorted.first().copied(),
            Some(Finest::Largest) => sorted.last().copied(),
            None => baseline.or(sorted.first().copied()),
        };
        let Some(reference) = reference else {
            continue;
        };
        let column = |v: f64, pick: fn(&Columns) -> Option<f64>| {
            by_value
                .get(&v.to_bits())
                .map(|m| {
                    m.iter()
                        .filter_map(|(r, t)| pick(t).map(|x| (*r, x)))
                        .collect::<BTreeMap<i64, f64>>()
                })
                .unwrap_or_default()
        };
        let mut table = KnobTable {
            knob: knob.clone(),
            reference,
            values: Vec::new(),
        };
        for v in sorted {
            let k = column(v, |t| t.0);
            let phi = column(v, |t| t.1);
            let wall = column(v, |t| t.2);
            let residual = column(v, |t| t.3);
            let is_reference = v == reference;
            table.values.push(KnobValue {
                value: v,
                k_phi: mean_of(&k.values().copied().collect::<Vec<_>>()),
                phi: mean_of(&phi.values().copied().collect::<Vec<_>>()),
                k_delta: (!is_reference)
                    .then(|| {
                        difference(
                            &(k.clone(), column(v, |t| t.4)),
                            &(column(reference, |t| t.0), column(reference, |t| t.4)),
                        )
                    })
                    .flatten(),
                phi_delta: (!is_reference)
                    .then(|| {
                        difference(
                            &(phi.clone(), column(v, |t| t.5)),
                            &(column(reference, |t| t.1), column(reference, |t| t.5)),
                        )
                    })
                    .flatten(),
                wall_seconds: mean_of(&wall.values().copied().collect::<Vec<_>>()),
                energy_residual: mean_of(&residual.values().copied().collect::<Vec<_>>()),
                is_reference,
            });
        }
        tables.push(table);
    }
    tables
}

/// Whether the single-run error bar σ̂ (the fit's correlation-aware standard error) describes
/// the seed-to-seed scatter: with n seeds of one point and their sample standard deviation s, the
/// true σ lies in [s √((n−1)/χ²₀.₉₅), s √((n−1)/χ²₀.₀₅)] at 90 % (×[0.65, 2.37] for five seeds);
/// the error model stands if the mean σ̂ does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorBarCheck {
    pub n: usize,
    pub mean: f64,
    pub sample_sd: f64,
    pub mean_sigma_hat: f64,
    /// σ̂ / s and the 90 % interval it must fall in.
    pub ratio: f64,
    pub interval: (f64, f64),
}

impl ErrorBarCheck {
    pub fn consistent(&self) -> bool {
        self.ratio >= self.interval.0 && self.ratio <= self.interval.1
    }
}

/// The check over (value, σ̂) of the seeds; None below three seeds or without scatter.
pub fn error_bar_check(seeds: &[(f64, f64)]) -> Option<ErrorBarCheck> {
    let n = seeds.len();
    if n < 3 {
        return None;
    }
    let mean = seeds.iter().map(|s| s.0).sum::<f64>() / n as f64;
    let sample_sd =
        (seeds.iter().map(|s| (s.0 - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    if sample_sd == 0.0 {
        return None;
    }
    let mean_sigma_hat = seeds.iter().map(|s| s.1).sum::<f64>() / n as f64;
    let dof = (n - 1) as f64;
    Some(ErrorBarCheck {
        n,
        mean,
        sample_sd,
        mean_sigma_hat,
        ratio: mean_sigma_hat / sample_sd,
        interval: (
            (dof / chi_squared_quantile(0.95, dof)).sqrt(),
            (dof / chi_squared_quantile(0.05, dof)).sqrt(),
        ),
    })
}

/// P(dof/2, x/2), the χ² distribution function, by the series of the lower incomplete gamma
/// function (converges for every x; the χ² quantiles needed here are below 60).
fn chi_squared_cdf(x: f64, dof: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let (a, y) = (0.5 * dof, 0.5 * x);
    let mut term = 1.0 / a;
    let mut sum = term;
    for n in 1..2000 {
        term *= y / (a + n as f64);
        sum += term;
        if term < sum * 1e-16 {
            break;
        }
    }
    (sum.ln() + a * y.ln() - y - libm::lgamma(a)).exp().min(1.0)
}

/// The p-quantile of the χ² distribution with `dof` degrees of freedom (bisection).
pub fn chi_squared_quantile(p: f64, dof: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 10.0 * dof + 100.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi_squared_cdf(mid, dof) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(parameter: &str, replica: i64, json: &str, k: f64, phi: f64) -> ConvergenceRow {
        ConvergenceRow {
            parameter: parameter.into(),
            value: None,
            replica,
            job_key: format!("{parameter}{replica}"),
            params_json: json.into(),
            k_phi: Some(k),
            k_phi_stderr: Some(1.0),
            phi_deg: Some(phi),
            phi_error_deg: Some(0.1),
            wall_seconds: Some(10.0),
            energy_residual: None,
        }
    }

    #[test]
    fn paired_differences_resolve_a_planted_shift_and_not_noise() {
        let sweep = crate::sweep::parse(
            "c.toml",
            "name = \"c\"\nreplicas = 3\n[base]\npreset = \"smoke\"\nseed = 1\n[[study]]\nname = \"dt\"\nmode = \"one-at-a-time\"\n[study.vary]\n\"numerics.penetration_dt_fraction\" = [0.1, 0.3]\n",
            crate::sweep::ExpandOptions::default(),
        )
        .unwrap();
        let json_of = |value: Option<&str>| {
            sweep
                .jobs
                .iter()
                .find(|j| j.value.as_deref() == value)
                .unwrap()
                .canonical_json
                .clone()
        };
        let base = json_of(None);
        let fine = json_of(Some("0.1"));
        let coarse = json_of(Some("0.3"));
        // Seeds differ by a lot (10 units) but each seed's shift between values is small and
        // steady: +0.1 at 0.2 (noise-sized), −6 ± 0.1 at 0.3 (planted).
        let mut rows = Vec::new();
        for (r, seed_level) in [(0, 30.0), (1, 40.0), (2, 35.0)] {
            rows.push(row(
                "numerics.penetration_dt_fraction",
                r,
                &fine,
                seed_level,
                24.0,
            ));
            rows.push(row("", r, &base, seed_level + 0.1 * (r as f64 - 1.0), 24.0));
            rows.push(row(
                "numerics.penetration_dt_fraction",
                r,
                &coarse,
                seed_level - 6.0 + 0.1 * r as f64,
                24.0,
            ));
        }
        let tables = knob_tables(&rows);
        assert_eq!(tables.len(), 1);
        let t = &tables[0];
        assert_eq!(t.reference, 0.1, "the smallest step is the finest");
        let at = |v: f64| {
            t.values
                .iter()
                .find(|x| (x.value - v).abs() < 1e-12)
                .unwrap()
        };
        assert!(at(0.1).is_reference && at(0.1).k_delta.is_none());
        let base_delta = at(0.2).k_delta.unwrap();
        assert!(base_delta.paired);
        assert_eq!(base_delta.resolved(), Some(false), "{base_delta:?}");
        let coarse_delta = at(0.3).k_delta.unwrap();
        assert!((coarse_delta.delta + 5.9).abs() < 1e-9, "{coarse_delta:?}");
        assert_eq!(coarse_delta.resolved(), Some(true), "{coarse_delta:?}");
        // Unpaired, the 10-unit seed spread would hide the same shift.
        let mut unpaired = rows.clone();
        for r in unpaired.iter_mut().filter(|r| r.parameter.is_empty()) {
            r.replica += 10;
        }
        let t = &knob_tables(&unpaired)[0];
        let d = t
            .values
            .iter()
            .find(|x| (x.value - 0.2).abs() < 1e-12)
            .unwrap()
            .k_delta
            .unwrap();
        assert!(!d.paired);
        assert!(!d.single_run);

        // One seed at the finest value (the resolution knob's R/d = 7.5): its σ_Δ holds that
        // run's own σ̂ (1.0 here) beside the other side's seed standard error, never 0.
        let one_seed: Vec<ConvergenceRow> = rows
            .iter()
            .filter(|r| !(r.parameter == "numerics.penetration_dt_fraction" && r.replica > 0))
            .cloned()
            .map(|mut r| {
                if r.parameter.is_empty() {
                    r.replica += 10;
                }
                r
            })
            .collect();
        let t = &knob_tables(&one_seed)[0];
        let base = t
            .values
            .iter()
            .find(|x| (x.value - 0.2).abs() < 1e-12)
            .unwrap();
        let d = base.k_delta.unwrap();
        let seeds_se = base.k_phi.unwrap().stderr.unwrap();
        assert!(d.single_run && !d.paired, "{d:?}");
        assert!((d.sigma.unwrap() - (seeds_se * seeds_se + 1.0).sqrt()).abs() < 1e-12);
        let phi = base.phi_delta.unwrap();
        assert!((phi.sigma.unwrap() - 0.1).abs() < 1e-12, "{phi:?}");
    }

    #[test]
    fn chi_squared_quantiles_match_the_tables() {
        // (p, dof, tabulated quantile)
        for (p, dof, expected) in [
            (0.05, 4.0, 0.710723),
            (0.95, 4.0, 9.487729),
            (0.05, 2.0, 0.102587),
            (0.95, 2.0, 5.991465),
            (0.95, 1.0, 3.841459),
            (0.05, 9.0, 3.325113),
        ] {
            let q = chi_squared_quantile(p, dof);
            assert!(
                (q / expected - 1.0).abs() < 1e-5,
                "χ²({p}, {dof}) = {q}, table {expected}"
            );
        }
    }

    #[test]
    fn the_error_bar_check_accepts_honest_bars_and_rejects_a_factor_three() {
        // Five seeds with sample sd exactly 2.
        let values = [10.0, 12.0, 14.0, 16.0, 18.0];
        let sd = (values.iter().map(|v: &f64| (v - 14.0).powi(2)).sum::<f64>() / 4.0).sqrt();
        let with = |sigma: f64| values.map(|v| (v, sigma * sd));
        let honest = error_bar_check(&with(1.0)).unwrap();
        assert!(honest.consistent());
        assert!(
            (honest.interval.0 - 0.649).abs() < 0.002 && (honest.interval.1 - 2.372).abs() < 0.002
        );
        assert!(
            !error_bar_check(&with(3.0)).unwrap().consistent(),
            "σ̂ three times too large"
        );
        assert!(
            !error_bar_check(&with(0.5)).unwrap().consistent(),
            "σ̂ half the scatter"
        );
        assert!(
            error_bar_check(&with(1.0)[..2]).is_none(),
            "two seeds say nothing"
        );
    }

    #[test]
    fn a_choice_knob_groups_by_its_value_and_reads_as_its_name() {
        assert_eq!(
            choice_index("preparation.settle_energy", "translational"),
            Some(1)
        );
        assert_eq!(
            knob_label("preparation.settle_energy", 1.0),
            "translational"
        );
        assert_eq!(knob_label("preparation.settle_energy", 0.0), "total");
        assert_eq!(knob_label("intruder.speed", 0.01), "0.01");
    }
}
