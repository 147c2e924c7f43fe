//! Job cost: the planning estimate stored at submission (grains × steps), the cost record of
//! every attempt (per phase and kernel section), and the cost model fitted to those records that
//! predicts wall time for `kphi submit --dry-run` and `kphi status`.
//!
//! The model: each phase's wall time is proportional to a regressor computed from the job's
//! parameters — grains × estimated preparation steps for pouring and settling, grains ×
//! penetration steps for lowering and penetrating, grains × field frames for the frames and
//! the analysis, grains × steps for an element test. The seconds per unit are fitted as
//! Σ wall / Σ regressor over this machine's recent finished attempts that ran from scratch
//! (a resumed attempt did only part of its job). Thread counts and concurrency are not
//! modelled: the rates are those the recorded attempts ran at.

use crate::db::{AttemptCost, CostItem, CostObservation, JobEstimate, OverlapRow, StiffnessRow};
use crate::dem::params::HERTZ_STRETCHED_FRACTION;
use crate::dem::penetration::{Phase, PhaseTiming};
use crate::dem::simulation::SectionSeconds;
use crate::dem::simulation::{OverlapHistogram, StiffnessHistograms, CONTACT_CLASSES};
use crate::sweep;
use crate::sweep::params::{bed_params_from_json, params_from_json, scene_from_params, Params};
use std::collections::BTreeMap;

/// Phase names of the cost records, beside the kernel's phases.
pub const FIELD_FRAMES: &str = "field-frames";
pub const FIELD_FRAMES_SENSITIVITY: &str = "field-frames+sensitivity";
pub const ANALYSIS: &str = "analysis";
pub const LOAD: &str = "load";
pub const TRIAXIAL: &str = "triaxial";

/// Cost (grains × steps) of a job and of its bed, and its memory estimate.
pub fn estimate_job(job: &sweep::ExpandedJob) -> JobEstimate {
    if sweep::params::is_triaxial(&job.params) {
        let grains = job.params["triaxial.grains"].as_f64();
        let steps = sweep::triaxial_shear_steps(&job.params)
            + crate::pipeline::element::ESTIMATED_PREPARATION_STEPS;
        return JobEstimate {
            cost: grains * steps,
            bed_cost: 0.0,
            // Per grain: state, neighbour list and contact history, about 2 kB.
            memory: (grains * 2048.0) as i64 + (16 << 20),
        };
    }
    let scene = scene_from_params(&job.params);
    let grains = scene.estimated_grains() as f64;
    JobEstimate {
        cost: grains * scene.penetration_steps() as f64,
        bed_cost: grains * scene.preparation_steps() as f64,
        memory: scene.estimated_memory() as i64,
    }
}

/// What a phase's time is proportional to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Regressor {
    Preparation,
    Penetration,
    Frames,
    ElementTest,
}

fn regressor_of(phase: &str) -> Option<Regressor> {
    Some(match phase {
        "pour" | "settle" => Regressor::Preparation,
        "lower" | "penetrate" => Regressor::Penetration,
        FIELD_FRAMES | ANALYSIS => Regressor::Frames,
        TRIAXIAL => Regressor::ElementTest,
        _ => return None,
    })
}

/// The regressors of a job, from its stored kind and parameters.
fn regressors(kind: &str, params_json: &str) -> Option<BTreeMap<Regressor, f64>> {
    let params: Params = if kind == "bed" {
        bed_params_from_json(params_json).ok()?
    } else {
        params_from_json(params_json).ok()?
    };
    let mut out = BTreeMap::new();
    if kind == "triaxial" {
        let grains = params.get("triaxial.grains")?.as_f64();
        let steps = sweep::triaxial_shear_steps(&params)
            + crate::pipeline::element::ESTIMATED_PREPARATION_STEPS;
        out.insert(Regressor::ElementTest, grains * steps);
        return Some(out);
    }
    let scene = scene_from_params(&params);
    let grains = scene.estimated_grains() as f64;
    out.insert(
        Regressor::Preparation,
        grains * scene.preparation_steps() as f64,
    );
    out.insert(
        Regressor::Penetration,
        grains * scene.penetration_steps() as f64,
    );
    out.insert(
        Regressor::Frames,
        grains * super::fields::field_depths(&scene).len() as f64,
    );
    Some(out)
}

/// Seconds per regressor unit of each phase of each job kind.
#[derive(Clone, Debug, PartialEq)]
pub struct CostModel {
    /// (kind, phase) → (seconds per unit, attempts it was fitted to).
    rates: BTreeMap<(String, String), (f64, usize)>,
}

/// A job's predicted wall time, per phase.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Prediction {
    pub phases: Vec<(String, f64)>,
    /// True when some phase had no recorded attempt and took the default rate.
    pub uses_defaults: bool,
}

impl Prediction {
    pub fn seconds(&self) -> f64 {
        self.phases.iter().map(|(_, s)| s).sum()
    }
}

/// Rates used before anything was recorded on this machine (one thread per job; the README's
/// `reduced` runs): the kernel at 3 M particle-steps/s, a default field frame at 20 µs a grain.
const DEFAULT_SECONDS_PER_PARTICLE_STEP: f64 = 1.0 / 3.0e6;
const DEFAULT_SECONDS_PER_GRAIN_FRAME: f64 = 2.0e-5;

fn phases_of(kind: &str) -> &'static [&'static str] {
    match kind {
        "bed" => &["pour", "settle"],
        "triaxial" => &[TRIAXIAL],
        _ => &["lower", "penetrate", FIELD_FRAMES, ANALYSIS],
    }
}

fn default_rate(phase: &str) -> f64 {
    match phase {
        // Lowering is short (insert protocol only); analysis is included in the frame rate.
        "lower" | ANALYSIS => 0.0,
        FIELD_FRAMES => DEFAULT_SECONDS_PER_GRAIN_FRAME,
        // Pouring and settling each take about half of the preparation estimate.
        "pour" | "settle" => 0.5 * DEFAULT_SECONDS_PER_PARTICLE_STEP,
        _ => DEFAULT_SECONDS_PER_PARTICLE_STEP,
    }
}

impl CostModel {
    /// Fits the rates to recorded phases (see the module doc).
    pub fn fit(observations: &[CostObservation]) -> CostModel {
        // Per (kind, phase): Σ wall, Σ regressor, and the distinct attempts (by params).
        let mut sums: BTreeMap<(String, String), (f64, f64, usize)> = BTreeMap::new();
        let mut cache: BTreeMap<(String, String), Option<BTreeMap<Regressor, f64>>> =
            BTreeMap::new();
        for o in observations {
            let Some(regressor) = regressor_of(&o.phase) else {
                continue;
            };
            let x = cache
                .entry((o.kind.clone(), o.params_json.clone()))
                .or_insert_with(|| regressors(&o.kind, &o.params_json))
                .as_ref()
                .and_then(|r| r.get(&regressor).copied());
            let Some(x) = x.filter(|x| *x > 0.0) else {
                continue;
            };
            let entry = sums
                .entry((o.kind.clone(), o.phase.clone()))
                .or_insert((0.0, 0.0, 0));
            entry.0 += o.wall_seconds;
            entry.1 += x;
            entry.2 += 1;
        }
        CostModel {
            rates: sums
                .into_iter()
                .map(|(k, (wall, x, n))| (k, (wall / x, n)))
                .collect(),
        }
    }

    /// Attempts behind the rate of one phase (0: the default rate).
    pub fn support(&self, kind: &str, phase: &str) -> usize {
        self.rates
            .get(&(kind.to_string(), phase.to_string()))
            .map_or(0, |(_, n)| *n)
    }

    /// Predicted wall time of a job from its stored kind and parameters.
    pub fn predict(&self, kind: &str, params_json: &str) -> Option<Prediction> {
        let x = regressors(kind, params_json)?;
        let mut prediction = Prediction::default();
        for phase in phases_of(kind) {
            let rate = match self.rates.get(&(kind.to_string(), phase.to_string())) {
                Some((rate, _)) => *rate,
                None => {
                    let rate = default_rate(phase);
                    prediction.uses_defaults |= rate > 0.0;
                    rate
                }
            };
            let units = regressor_of(phase).and_then(|r| x.get(&r).copied())?;
            prediction.phases.push((phase.to_string(), rate * units));
        }
        Some(prediction)
    }
}

/// The phases this attempt ran: the run's timings at its end minus those it started from (a
/// bed or a checkpoint carries the timings of earlier attempts). The field frames' time is
/// taken out of the penetration and reported as its own phase, in frames.
pub fn attempt_phases(
    before: &[(Phase, PhaseTiming)],
    after: &[(Phase, PhaseTiming)],
    frames_taken: usize,
    grains: usize,
    sensitivity: bool,
) -> Vec<CostItem> {
    let total = |timings: &[(Phase, PhaseTiming)], phase: Phase| {
        let mut sum = PhaseTiming::default();
        for (_, t) in timings.iter().filter(|(p, _)| *p == phase) {
            sum.add(t);
        }
        sum
    };
    let mut items = Vec::new();
    let mut frame_seconds = 0.0;
    for phase in [Phase::Pour, Phase::Settle, Phase::Lower, Phase::Penetrate] {
        let (a, b) = (total(after, phase), total(before, phase));
        let steps = a.steps.saturating_sub(b.steps);
        let frames = a.field_frame_seconds - b.field_frame_seconds;
        let wall = a.wall_seconds - b.wall_seconds - frames;
        frame_seconds += frames;
        if steps == 0 && wall <= 0.0 {
            continue;
        }
        items.push(CostItem {
            name: phase.name().to_string(),
            steps: Some(steps as i64),
            particle_steps: Some(a.particle_steps.saturating_sub(b.particle_steps) as i64),
            wall_seconds: wall.max(0.0),
            // Frames run on the driving thread, about one CPU second per wall second.
            cpu_seconds: Some((a.cpu_seconds - b.cpu_seconds - frames).max(0.0)),
        });
    }
    if frames_taken > 0 {
        items.push(CostItem {
            name: if sensitivity {
                FIELD_FRAMES_SENSITIVITY
            } else {
                FIELD_FRAMES
            }
            .to_string(),
            steps: Some(frames_taken as i64),
            particle_steps: Some((frames_taken * grains) as i64),
            wall_seconds: frame_seconds,
            cpu_seconds: Some(frame_seconds),
        });
    }
    items
}

pub fn section_items(sections: &SectionSeconds) -> Vec<CostItem> {
    SectionSeconds::NAMES
        .iter()
        .zip(sections.values())
        .map(|(name, seconds)| CostItem {
            name: name.to_string(),
            wall_seconds: seconds,
            ..CostItem::default()
        })
        .collect()
}

/// Peak resident set of this process (VmHWM) \[bytes\]; `None` where /proc is not Linux's.
pub fn peak_rss_bytes() -> Option<i64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: i64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Completes an attempt's cost from its phases: the wall time not inside any phase (loading,
/// storing, a failed step) is booked as `other`.
pub fn attempt_cost(
    mut phases: Vec<CostItem>,
    sections: &SectionSeconds,
    wall_seconds: f64,
    threads: usize,
    tracked_memory: Option<usize>,
    samples: Option<ContactSamples>,
) -> AttemptCost {
    let booked: f64 = phases.iter().map(|p| p.wall_seconds).sum();
    if wall_seconds - booked > 0.05 {
        phases.push(CostItem {
            name: "other".into(),
            wall_seconds: wall_seconds - booked,
            ..CostItem::default()
        });
    }
    let cpu: Vec<f64> = phases.iter().filter_map(|p| p.cpu_seconds).collect();
    AttemptCost {
        threads: threads as i64,
        wall_seconds,
        cpu_seconds: (!cpu.is_empty()).then(|| cpu.iter().sum()),
        tracked_memory: tracked_memory.map(|b| b as i64),
        peak_rss: peak_rss_bytes(),
        phases,
        sections: section_items(sections),
        overlaps: samples
            .as_ref()
            .map(|s| overlap_rows(s.overlaps))
            .unwrap_or_default(),
        stiffness: samples.as_ref().map(stiffness_rows).unwrap_or_default(),
    }
}

/// The contact samples of an attempt: its overlaps and dt·ω, with the scene's dt·ω warning.
pub struct ContactSamples<'a> {
    pub overlaps: &'a OverlapHistogram,
    pub stiffness: &'a StiffnessHistograms,
    pub stiffness_warning: f64,
}

fn stiffness_rows(samples: &ContactSamples) -> Vec<StiffnessRow> {
    let mut rows = Vec::new();
    for (component, histogram) in [
        ("normal", &samples.stiffness.normal),
        ("tangential", &samples.stiffness.tangential),
    ] {
        for (class, s) in CONTACT_CLASSES
            .iter()
            .zip(histogram.classes(samples.stiffness_warning))
        {
            if s.samples > 0 {
                rows.push(StiffnessRow {
                    class: class.to_string(),
                    component: component.into(),
                    samples: s.samples as i64,
                    median: s.median,
                    p99: s.p99,
                    p999: s.p999,
                    above_warning: s.above_warning,
                });
            }
        }
    }
    rows
}

fn overlap_rows(histogram: &OverlapHistogram) -> Vec<OverlapRow> {
    CONTACT_CLASSES
        .iter()
        .zip(histogram.classes(HERTZ_STRETCHED_FRACTION))
        .filter(|(_, s)| s.samples > 0)
        .map(|(class, s)| OverlapRow {
            class: class.to_string(),
            samples: s.samples as i64,
            median: s.median,
            p99: s.p99,
            p999: s.p999,
            stretched: s.above_warning,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn timing(steps: u64, wall: f64, frames: f64) -> PhaseTiming {
        PhaseTiming {
            steps,
            wall_seconds: wall,
            particle_steps: steps * 100,
            cpu_seconds: wall,
            field_frame_seconds: frames,
        }
    }

    #[test]
    fn an_attempt_books_only_what_it_ran_and_frames_apart() {
        let before = vec![(Phase::Pour, timing(10, 5.0, 0.0))];
        let after = vec![
            (Phase::Pour, timing(10, 5.0, 0.0)),
            (Phase::Penetrate, timing(40, 8.0, 2.0)),
        ];
        let items = attempt_phases(&before, &after, 4, 100, false);
        assert_eq!(items.len(), 2, "{items:?}");
        assert_eq!(items[0].name, "penetrate");
        assert_eq!(items[0].steps, Some(40));
        assert_eq!(items[0].particle_steps, Some(4000));
        assert!((items[0].wall_seconds - 6.0).abs() < 1e-12);
        assert_eq!(items[1].name, FIELD_FRAMES);
        assert!((items[1].wall_seconds - 2.0).abs() < 1e-12);
        assert_eq!(items[1].particle_steps, Some(400));
        let cost = attempt_cost(items, &SectionSeconds::default(), 9.0, 1, None, None);
        let other = cost.phases.iter().find(|p| p.name == "other").unwrap();
        assert!((other.wall_seconds - 1.0).abs() < 1e-12);
        assert_eq!(cost.cpu_seconds, Some(8.0));
    }

    #[test]
    fn the_model_recovers_planted_rates_and_says_when_it_defaults() {
        let sweep = crate::sweep::parse(
            "c.toml",
            "name = \"c\"\n[base]\npreset = \"smoke\"\nseed = 1\n",
            crate::sweep::ExpandOptions::default(),
        )
        .unwrap();
        let job = &sweep.jobs[0];
        let json = job.canonical_json.clone();
        let x = regressors("penetration", &json).unwrap();
        // Two attempts at a planted 2 µs per particle-step and 50 µs per grain-frame.
        let mut observations = Vec::new();
        for _ in 0..2 {
            for (phase, rate, r) in [
                ("penetrate", 2e-6, Regressor::Penetration),
                (FIELD_FRAMES, 5e-5, Regressor::Frames),
            ] {
                observations.push(CostObservation {
                    kind: "penetration".into(),
                    params_json: json.clone(),
                    threads: Some(1),
                    phase: phase.into(),
                    wall_seconds: rate * x[&r],
                });
            }
        }
        let model = CostModel::fit(&observations);
        assert_eq!(model.support("penetration", "penetrate"), 2);
        let p = model.predict("penetration", &json).unwrap();
        let expected = 2e-6 * x[&Regressor::Penetration] + 5e-5 * x[&Regressor::Frames];
        assert!((p.seconds() - expected).abs() < 1e-9 * expected);
        assert!(!p.uses_defaults, "lower and analysis have no default cost");
        let bed = CostModel::fit(&[]).predict("bed", &job.bed_json);
        assert!(bed.is_some_and(|b| b.uses_defaults && b.seconds() > 0.0));
    }
}
