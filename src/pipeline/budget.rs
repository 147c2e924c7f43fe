//! The error budget of a preset (`kphi report budget`): how far one run of a preset is from the
//! finest settings studied, in K_φ and in φ, from the knob tables of one-at-a-time campaigns.
//!
//! Each knob k measured Δ_k(s) ± σ_Δ at its values s relative to its finest studied value. A
//! preset sits at a value of every knob; on a knob's scale (d/R for the grain size at fixed
//! intruder, i.e. 1/(R/d); D₁/D_c for the container; R/H for the bed; the value itself for the
//! rest) Δ and σ_Δ are linearly interpolated between the studied values bracketing it, never
//! extrapolated. The bias to first order is b(P) = Σ_k Δ_k(s_k(P)) and the error of one run
//! E(P) = √(b² + Σ σ_Δ² + σ_stat²), σ_stat being the seed-to-seed scatter where it was measured
//! (at the campaigns' baseline, so only for a preset that sits at the baseline on every knob).
//! A knob the campaigns did not study, a preset outside a studied range and an unmeasured
//! σ_stat each make E(P) a lower bound, and say so. The Pareto front over (predicted wall time,
//! E) and the cheapest preset within an error budget follow.

use super::convergence::{choice_index, Difference, KnobTable};
use crate::dem::scene::SceneDescription;

/// The knobs the Numerics issue's convergence study varies; a budget without one of them is a
/// lower bound.
pub const STUDIED_KNOBS: [&str; 9] = [
    "numerics.penetration_dt_fraction",
    "numerics.dt_fraction",
    "preparation.settle_energy_ratio",
    "grain.diameter",
    "container.diameter",
    "friction.grain_wall",
    "bed.height",
    "preparation.protocol",
    "intruder.speed",
];

/// Which quantity a budget is of.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    KPhi,
    Phi,
}

/// A knob's measured effect: (scale x, Δ, σ_Δ) per studied value, sorted by x; the reference
/// has Δ = σ = 0.
#[derive(Clone, Debug, PartialEq)]
pub struct KnobEffect {
    pub knob: String,
    pub points: Vec<(f64, f64, f64)>,
    /// Values measured with a single seed: σ_Δ then holds that run's own σ̂ (0 where it has
    /// none), and the effect is named.
    pub single_seed: bool,
}

/// A knob value on the scale interpolation is done in; `intruder_diameter` is the campaign's.
pub fn knob_scale(knob: &str, value: f64, intruder_diameter: f64) -> f64 {
    match knob {
        "grain.diameter" => value / (0.5 * intruder_diameter),
        "container.diameter" => intruder_diameter / value,
        "bed.height" => 0.5 * intruder_diameter / value,
        _ => value,
    }
}

/// Where a preset's scene sits on a knob's scale (None: a knob this budget does not know).
pub fn scene_scale(knob: &str, scene: &SceneDescription) -> Option<f64> {
    let d1 = scene.intruder_diameter;
    Some(match knob {
        "numerics.penetration_dt_fraction" => {
            scene.penetration_dt_fraction.unwrap_or(scene.dt_fraction)
        }
        "numerics.dt_fraction" => scene.dt_fraction,
        "preparation.settle_energy_ratio" => scene.settle_energy_ratio,
        "preparation.settle_time_cap" => scene.settle_time_cap,
        // Choice knobs sit at their value's index among the choices, as in the knob tables.
        "preparation.settle_energy" => choice_index(knob, scene.settle_energy.name())? as f64,
        "preparation.protocol" => choice_index(knob, scene.protocol.name())? as f64,
        "friction.grain_wall" => scene.friction_grain_wall,
        "intruder.speed" => scene.intruder_speed,
        knob @ ("grain.diameter" | "container.diameter" | "bed.height") => knob_scale(
            knob,
            match knob {
                "grain.diameter" => scene.grain_diameter,
                "container.diameter" => scene.container_diameter,
                _ => scene.bed_height,
            },
            d1,
        ),
        _ => return None,
    })
}

/// The effect of one knob table on `quantity`, on the knob's scale.
pub fn knob_effect(table: &KnobTable, quantity: Quantity, intruder_diameter: f64) -> KnobEffect {
    let mut single_seed = false;
    let mut points: Vec<(f64, f64, f64)> = table
        .values
        .iter()
        .filter_map(|v| {
            let x = knob_scale(&table.knob, v.value, intruder_diameter);
            if v.is_reference {
                return Some((x, 0.0, 0.0));
            }
            let d: Difference = match quantity {
                Quantity::KPhi => v.k_delta?,
                Quantity::Phi => v.phi_delta?,
            };
            single_seed |= d.sigma.is_none() || d.single_run;
            Some((x, d.delta, d.sigma.unwrap_or(0.0)))
        })
        .collect();
    points.sort_by(|a, b| a.0.total_cmp(&b.0));
    KnobEffect {
        knob: table.knob.clone(),
        points,
        single_seed,
    }
}

/// Δ and σ_Δ at `x`, linear between the bracketing studied values; None outside them.
pub fn interpolate(effect: &KnobEffect, x: f64) -> Option<(f64, f64)> {
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-300);
    if let Some(p) = effect.points.iter().find(|p| close(p.0, x)) {
        return Some((p.1, p.2));
    }
    let pair = effect
        .points
        .windows(2)
        .find(|w| w[0].0 < x && x < w[1].0)?;
    let t = (x - pair[0].0) / (pair[1].0 - pair[0].0);
    Some((
        pair[0].1 + t * (pair[1].1 - pair[0].1),
        pair[0].2 + t * (pair[1].2 - pair[0].2),
    ))
}

/// One knob's contribution to a preset's budget.
#[derive(Clone, Debug, PartialEq)]
pub struct Term {
    pub knob: String,
    pub x: f64,
    pub delta: f64,
    pub sigma: f64,
}

/// A preset's error budget for one quantity.
#[derive(Clone, Debug, PartialEq)]
pub struct PresetBudget {
    pub preset: String,
    pub terms: Vec<Term>,
    /// Knobs studied, but not over the preset's value: (knob, the preset's x, studied range).
    pub outside: Vec<(String, f64, (f64, f64))>,
    /// Knobs of [`STUDIED_KNOBS`] no campaign given varied.
    pub missing: Vec<String>,
    pub bias: f64,
    pub sigma_squared: f64,
    /// The seed-to-seed scatter of one run, where measured.
    pub stat: Option<f64>,
    pub error: f64,
}

impl PresetBudget {
    /// True when E(P) holds every term: no knob missing or outside its range, σ_stat known.
    pub fn complete(&self) -> bool {
        self.outside.is_empty() && self.missing.is_empty() && self.stat.is_some()
    }
}

/// The budget of one preset from the knob effects; `stat` is σ_stat when the preset sits at the
/// baseline the scatter was measured at (the caller decides, see [`at_baseline`]).
pub fn preset_budget(
    preset: &str,
    scene: &SceneDescription,
    effects: &[KnobEffect],
    stat: Option<f64>,
) -> PresetBudget {
    let mut terms = Vec::new();
    let mut outside = Vec::new();
    for e in effects {
        let Some(x) = scene_scale(&e.knob, scene) else {
            continue;
        };
        match interpolate(e, x) {
            Some((delta, sigma)) => terms.push(Term {
                knob: e.knob.clone(),
                x,
                delta,
                sigma,
            }),
            None => {
                let lo = e.points.first().map_or(f64::NAN, |p| p.0);
                let hi = e.points.last().map_or(f64::NAN, |p| p.0);
                outside.push((e.knob.clone(), x, (lo, hi)));
            }
        }
    }
    let missing = STUDIED_KNOBS
        .iter()
        .filter(|k| !effects.iter().any(|e| e.knob == **k))
        .map(|k| k.to_string())
        .collect();
    let bias: f64 = terms.iter().map(|t| t.delta).sum();
    let sigma_squared: f64 = terms.iter().map(|t| t.sigma * t.sigma).sum();
    let error = (bias * bias + sigma_squared + stat.map_or(0.0, |s| s * s)).sqrt();
    PresetBudget {
        preset: preset.to_string(),
        terms,
        outside,
        missing,
        bias,
        sigma_squared,
        stat,
        error,
    }
}

/// Whether `scene` sits where `baseline` (the scene the seed-to-seed scatter was measured on)
/// does on the scale of every knob of [`STUDIED_KNOBS`] — the condition for that scatter to be
/// the preset's own.
pub fn at_baseline(scene: &SceneDescription, baseline: &SceneDescription) -> bool {
    STUDIED_KNOBS.iter().all(
        |knob| match (scene_scale(knob, scene), scene_scale(knob, baseline)) {
            (Some(a), Some(b)) => (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-300),
            _ => false,
        },
    )
}

/// Indices of the Pareto front over (cost, error), cheapest first: no other point is both
/// cheaper (or equal) and more accurate.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| {
        points[a]
            .0
            .total_cmp(&points[b].0)
            .then(points[a].1.total_cmp(&points[b].1))
    });
    let mut front = Vec::new();
    let mut best = f64::INFINITY;
    for i in order {
        if points[i].1 < best {
            best = points[i].1;
            front.push(i);
        }
    }
    front
}

/// The cheapest of `points` (cost, error) whose error is within `budget`.
pub fn cheapest_within(points: &[(f64, f64)], budget: f64) -> Option<usize> {
    (0..points.len())
        .filter(|&i| points[i].1 <= budget)
        .min_by(|&a, &b| points[a].0.total_cmp(&points[b].0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::scene::preset;

    fn effect(knob: &str, points: &[(f64, f64, f64)]) -> KnobEffect {
        KnobEffect {
            knob: knob.into(),
            points: points.to_vec(),
            single_seed: false,
        }
    }

    /// Hand-computed: `quick` has R/d = 10/3 (d/R = 0.3) between the studied 0.2 (reference,
    /// Δ = 0) and 1/3 (Δ = −6 ± 3), so Δ = −6 · 0.75 = −4.5 and σ = 2.25; its dt 0.2 T_R reads
    /// Δ = 2 ± 1 exactly. b = −2.5, Σσ² = 2.25² + 1², σ_stat = 1: E = √(6.25 + 5.0625 + 1 + 1) = 3.6486.
    #[test]
    fn a_preset_between_studied_values_is_interpolated_by_hand() {
        let quick = preset("quick").unwrap();
        let effects = [
            effect("grain.diameter", &[(0.2, 0.0, 0.0), (1.0 / 3.0, -6.0, 3.0)]),
            effect(
                "numerics.penetration_dt_fraction",
                &[(0.1, 0.0, 0.0), (0.2, 2.0, 1.0), (0.3, 5.0, 1.5)],
            ),
        ];
        let b = preset_budget("quick", &quick, &effects, Some(1.0));
        assert_eq!(b.terms.len(), 2);
        let size = &b.terms[0];
        assert!((size.x - 0.3).abs() < 1e-12);
        assert!((size.delta + 4.5).abs() < 1e-12, "{size:?}");
        assert!((size.sigma - 2.25).abs() < 1e-12);
        assert!((b.bias + 2.5).abs() < 1e-12);
        assert!(
            (b.error - 3.648_629_879_831_606).abs() < 1e-12,
            "{}",
            b.error
        );
        assert!(b.missing.contains(&"bed.height".to_string()));
        assert!(!b.complete());
    }

    /// "Nothing there": knobs whose every value reads Δ = 0 with no error give b = 0 and E =
    /// σ_stat alone; a preset outside the studied range is reported outside, never extrapolated.
    #[test]
    fn no_effect_gives_the_scatter_alone_and_no_extrapolation() {
        let reduced = preset("reduced").unwrap();
        let effects = [effect(
            "numerics.penetration_dt_fraction",
            &[(0.1, 0.0, 0.0), (0.2, 0.0, 0.0)],
        )];
        let b = preset_budget("reduced", &reduced, &effects, Some(3.4));
        assert_eq!(b.bias, 0.0);
        assert!((b.error - 3.4).abs() < 1e-12);
        // paper-fig2: R/d = 15, d/R = 0.0667, outside a size study over d/R 0.2–0.333.
        let paper = preset("paper-fig2").unwrap();
        let size = [effect(
            "grain.diameter",
            &[(0.2, 0.0, 0.0), (1.0 / 3.0, -6.0, 3.0)],
        )];
        let b = preset_budget("paper-fig2", &paper, &size, None);
        assert!(b.terms.is_empty());
        assert_eq!(b.outside.len(), 1);
        assert!((b.outside[0].1 - 1.0 / 15.0).abs() < 1e-12);
    }

    #[test]
    fn the_pareto_front_and_the_cheapest_preset_within_a_budget() {
        // (minutes, error): b is dominated by a (cheaper and more accurate).
        let points = [(10.0, 5.0), (20.0, 6.0), (60.0, 2.0), (5.0, 9.0)];
        assert_eq!(pareto_front(&points), vec![3, 0, 2]);
        assert_eq!(cheapest_within(&points, 5.5), Some(0));
        assert_eq!(cheapest_within(&points, 2.5), Some(2));
        assert_eq!(cheapest_within(&points, 1.0), None);
    }

    #[test]
    fn scales_follow_the_issue_definitions() {
        // d = 3 mm at R = 15 mm → d/R = 0.2; D_c = 120 mm at D₁ = 30 → 0.25; H = 80 → R/H.
        assert!((knob_scale("grain.diameter", 0.003, 0.03) - 0.2).abs() < 1e-12);
        assert!((knob_scale("container.diameter", 0.12, 0.03) - 0.25).abs() < 1e-12);
        assert!((knob_scale("bed.height", 0.08, 0.03) - 0.1875).abs() < 1e-12);
        let reduced = preset("reduced").unwrap();
        assert!((scene_scale("grain.diameter", &reduced).unwrap() - 0.2).abs() < 1e-12);
        assert!(at_baseline(&reduced, &reduced.clone()));
        // The scatter measured on `reduced` is not `quick`'s (R/d, container, bed differ), nor
        // that of `reduced` at another step.
        let quick = preset("quick").unwrap();
        assert!(!at_baseline(&quick, &reduced));
        let finer = SceneDescription {
            dt_fraction: 0.1,
            ..reduced.clone()
        };
        assert!(!at_baseline(&finer, &reduced));
    }
}
