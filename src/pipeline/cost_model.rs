//! The cost model: predicted wall time of a job for `kphi submit --dry-run` and `kphi status`,
//! fitted to this machine's recorded attempts, and its leave-one-job-out check
//! (`kphi report cost`).
//!
//! Each phase's **CPU time** (of the job's own threads) is proportional to a regressor computed
//! from the job's parameters — grains × estimated preparation steps for pouring and settling,
//! grains × penetration steps for penetrating and (protocol `insert` only) lowering, grains ×
//! field frames for the
//! frames and the analysis, grains × steps for an element test — with the CPU seconds per unit
//! fitted as Σ CPU / Σ regressor over recent finished attempts that ran from scratch (a resumed
//! attempt did only part of its job). CPU time, not wall time, because the machine is shared:
//! a job's wall time moved ×9 with what else ran while its CPU time moved ±25 %.
//!
//! The rates are fitted per thread count where the database has attempts at it (a job's
//! threads spend more CPU on the same work when there are two of them) and over all attempts
//! otherwise. The wall time on a quiet machine is then CPU / (threads × s), with s the share of
//! threads × wall the job's threads got on this machine's least contended attempts at that
//! thread count (the mean of the three highest shares of its kernel phases): the parallel
//! efficiency of a job with the machine to itself, measured, not assumed. Records without a CPU
//! time count their wall time × threads.

use crate::db::CostObservation;
use crate::sweep;
use crate::sweep::params::{bed_params_from_json, params_from_json, scene_from_params, Params};
use std::collections::BTreeMap;

use super::cost::{ANALYSIS, FIELD_FRAMES, TRIAXIAL};

/// What a phase's time is proportional to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Regressor {
    Preparation,
    /// Grains × penetration steps for an `insert` job's lowering, 0 for `paper` (no lowering):
    /// a rate fitted to `insert` jobs must not be charged to `paper` ones.
    Lowering,
    Penetration,
    Frames,
    ElementTest,
}

fn regressor_of(phase: &str) -> Option<Regressor> {
    Some(match phase {
        "pour" | "settle" => Regressor::Preparation,
        "lower" => Regressor::Lowering,
        "penetrate" => Regressor::Penetration,
        FIELD_FRAMES | ANALYSIS => Regressor::Frames,
        TRIAXIAL => Regressor::ElementTest,
        _ => return None,
    })
}

/// The phases whose CPU share measures how much of the machine a job had: the kernel's.
fn measures_share(phase: &str) -> bool {
    matches!(phase, "pour" | "settle" | "penetrate" | TRIAXIAL)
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
    let penetration = grains * scene.penetration_steps() as f64;
    out.insert(Regressor::Penetration, penetration);
    out.insert(
        Regressor::Lowering,
        if scene.protocol == crate::dem::scene::Protocol::Insert {
            penetration
        } else {
            0.0
        },
    );
    out.insert(
        Regressor::Frames,
        grains * super::fields::field_depths(&scene).len() as f64,
    );
    Some(out)
}

/// CPU seconds per regressor unit of each phase of each job kind, and the measured parallel
/// efficiency per thread count.
#[derive(Clone, Debug, PartialEq)]
pub struct CostModel {
    /// (kind, phase) → (CPU seconds per unit, attempts it was fitted to), over all thread counts.
    rates: BTreeMap<(String, String), (f64, usize)>,
    /// (kind, phase, threads) → the same at one thread count.
    rates_at: BTreeMap<(String, String, i64), (f64, usize)>,
    /// threads → the share s of threads × wall a job's threads got with the machine to itself.
    quiet_share: BTreeMap<i64, f64>,
    /// The thread count predictions are made for.
    threads: i64,
}

/// A job's predicted wall time on a quiet machine, per phase.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Prediction {
    pub phases: Vec<(String, f64)>,
    /// CPU seconds of the job's threads, all phases.
    pub cpu_seconds: f64,
    /// True when some phase had no recorded attempt and took the default rate, or no attempt
    /// ran at the thread count predicted for.
    pub uses_defaults: bool,
}

impl Prediction {
    pub fn seconds(&self) -> f64 {
        self.phases.iter().map(|(_, s)| s).sum()
    }
}

/// Rates used before anything was recorded on this machine (one thread, the README's `reduced`
/// runs): the kernel at 3 M particle-steps/s, a default field frame at 20 µs a grain.
const DEFAULT_SECONDS_PER_PARTICLE_STEP: f64 = 1.0 / 3.0e6;
/// The penetration keeps the energy books and pushes the densest contacts: a `reduced` baseline
/// penetration (38 175 grains, 29 400 steps) took 8m37s–9m01s of CPU in
/// `results/convergence-protocol/report_cost.txt`, 2.1 M particle-steps per CPU second.
const DEFAULT_SECONDS_PER_PENETRATION_STEP: f64 = 1.0 / 2.1e6;
const DEFAULT_SECONDS_PER_GRAIN_FRAME: f64 = 2.0e-5;
/// The highest recorded CPU shares averaged as "the machine to itself".
const QUIET_RECORDS: usize = 3;
/// Kernel phases shorter than this do not measure a share (start-up and hand-offs dominate).
const SHARE_MIN_WALL_SECONDS: f64 = 1.0;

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
        "penetrate" => DEFAULT_SECONDS_PER_PENETRATION_STEP,
        _ => DEFAULT_SECONDS_PER_PARTICLE_STEP,
    }
}

fn observed_cpu(o: &CostObservation) -> f64 {
    o.cpu_seconds
        .unwrap_or(o.wall_seconds * o.threads.unwrap_or(1).max(1) as f64)
}

/// The mean of the `n` largest of `values` (not empty).
fn mean_of_largest(values: &mut [f64], n: usize) -> f64 {
    values.sort_by(|a, b| b.total_cmp(a));
    let top = &values[..n.min(values.len())];
    top.iter().sum::<f64>() / top.len() as f64
}

impl CostModel {
    /// Fits the rates and shares to recorded phases (see the module doc); predictions are for
    /// the thread count most of them ran at (1 without records) until [`Self::for_threads`].
    pub fn fit(observations: &[CostObservation]) -> CostModel {
        // Per (kind, phase): Σ CPU, Σ regressor, and the observations.
        let mut sums: BTreeMap<(String, String), (f64, f64, usize)> = BTreeMap::new();
        let mut sums_at: BTreeMap<(String, String, i64), (f64, f64, usize)> = BTreeMap::new();
        let mut shares: BTreeMap<i64, Vec<f64>> = BTreeMap::new();
        let mut thread_counts: BTreeMap<i64, usize> = BTreeMap::new();
        let mut cache: BTreeMap<(String, String), Option<BTreeMap<Regressor, f64>>> =
            BTreeMap::new();
        for o in observations {
            let threads = o.threads.unwrap_or(1).max(1);
            if let (true, Some(cpu)) = (measures_share(&o.phase), o.cpu_seconds) {
                if o.wall_seconds >= SHARE_MIN_WALL_SECONDS {
                    let share = (cpu / (threads as f64 * o.wall_seconds)).min(1.0);
                    shares.entry(threads).or_default().push(share);
                    *thread_counts.entry(threads).or_default() += 1;
                }
            }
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
            entry.0 += observed_cpu(o);
            entry.1 += x;
            entry.2 += 1;
            let entry = sums_at
                .entry((o.kind.clone(), o.phase.clone(), threads))
                .or_insert((0.0, 0.0, 0));
            entry.0 += observed_cpu(o);
            entry.1 += x;
            entry.2 += 1;
        }
        let threads = thread_counts
            .iter()
            .max_by_key(|(t, n)| (**n, std::cmp::Reverse(**t)))
            .map_or(1, |(t, _)| *t);
        CostModel {
            rates: sums
                .into_iter()
                .map(|(k, (cpu, x, n))| (k, (cpu / x, n)))
                .collect(),
            rates_at: sums_at
                .into_iter()
                .map(|(k, (cpu, x, n))| (k, (cpu / x, n)))
                .collect(),
            quiet_share: shares
                .into_iter()
                .map(|(t, mut v)| (t, mean_of_largest(&mut v, QUIET_RECORDS)))
                .collect(),
            threads,
        }
    }

    /// Predictions for jobs that run on `threads` threads.
    pub fn for_threads(mut self, threads: usize) -> CostModel {
        self.threads = threads.max(1) as i64;
        self
    }

    pub fn threads(&self) -> i64 {
        self.threads
    }

    /// Attempts behind the rate of one phase (0: the default rate).
    pub fn support(&self, kind: &str, phase: &str) -> usize {
        self.rates
            .get(&(kind.to_string(), phase.to_string()))
            .map_or(0, |(_, n)| *n)
    }

    /// The measured quiet share at the thread count predicted for, if any attempt ran at it.
    pub fn quiet_share(&self) -> Option<f64> {
        self.quiet_share.get(&self.threads).copied()
    }

    /// Predicted wall time on a quiet machine of a job from its stored kind and parameters.
    pub fn predict(&self, kind: &str, params_json: &str) -> Option<Prediction> {
        let x = regressors(kind, params_json)?;
        let mut prediction = Prediction::default();
        // Without a record at this thread count, the best share recorded at any (and 1 with
        // none): an assumption, flagged.
        let share = match self.quiet_share() {
            Some(s) => s,
            None => {
                prediction.uses_defaults |= self.threads > 1 || !self.quiet_share.is_empty();
                self.quiet_share.values().copied().fold(0.0, f64::max)
            }
        };
        let share = if share > 0.0 { share } else { 1.0 };
        for phase in phases_of(kind) {
            let at_threads =
                self.rates_at
                    .get(&(kind.to_string(), phase.to_string(), self.threads));
            let rate = match at_threads.or(self.rates.get(&(kind.to_string(), phase.to_string()))) {
                Some((rate, _)) => *rate,
                None => {
                    let rate = default_rate(phase);
                    prediction.uses_defaults |= rate > 0.0;
                    rate
                }
            };
            let units = regressor_of(phase).and_then(|r| x.get(&r).copied())?;
            let cpu = rate * units;
            prediction.cpu_seconds += cpu;
            prediction
                .phases
                .push((phase.to_string(), cpu / (self.threads as f64 * share)));
        }
        Some(prediction)
    }
}

/// One job's recorded cost against the model fitted without it.
#[derive(Clone, Debug, PartialEq)]
pub struct HeldOutCheck {
    pub job_key: String,
    pub kind: String,
    pub threads: i64,
    pub measured_cpu: f64,
    pub measured_wall: f64,
    /// None when the job's parameters cannot be read.
    pub predicted: Option<Prediction>,
}

impl HeldOutCheck {
    /// The share of threads × wall its threads got (1: the machine to itself).
    pub fn share(&self) -> f64 {
        self.measured_cpu / (self.threads as f64 * self.measured_wall).max(f64::MIN_POSITIVE)
    }
}

/// For each job among `checked`, its phases' CPU and wall beside the prediction of the model
/// fitted to `all` without that job's records (the job's own cost never predicts itself).
pub fn leave_one_job_out(
    all: &[CostObservation],
    checked: &[CostObservation],
) -> Vec<HeldOutCheck> {
    let mut jobs: BTreeMap<&str, Vec<&CostObservation>> = BTreeMap::new();
    for o in checked {
        jobs.entry(o.job_key.as_str()).or_default().push(o);
    }
    jobs.into_iter()
        .map(|(key, phases)| {
            let first = phases[0];
            let threads = first.threads.unwrap_or(1).max(1);
            // Only the phases the model predicts are compared.
            let modelled = phases_of(&first.kind);
            let (cpu, wall) = phases
                .iter()
                .filter(|o| modelled.contains(&o.phase.as_str()))
                .fold((0.0, 0.0), |(c, w), o| {
                    (c + observed_cpu(o), w + o.wall_seconds)
                });
            let others: Vec<CostObservation> =
                all.iter().filter(|o| o.job_key != key).cloned().collect();
            let model = CostModel::fit(&others).for_threads(threads as usize);
            HeldOutCheck {
                job_key: key.to_string(),
                kind: first.kind.clone(),
                threads,
                measured_cpu: cpu,
                measured_wall: wall,
                predicted: model.predict(&first.kind, &first.params_json),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn observation(
        key: &str,
        json: &str,
        phase: &str,
        threads: i64,
        wall: f64,
        cpu: f64,
    ) -> CostObservation {
        CostObservation {
            job_key: key.into(),
            kind: "penetration".into(),
            params_json: json.into(),
            threads: Some(threads),
            phase: phase.into(),
            wall_seconds: wall,
            cpu_seconds: Some(cpu),
        }
    }

    fn smoke_job() -> sweep::ExpandedJob {
        let sweep = crate::sweep::parse(
            "c.toml",
            "name = \"c\"\n[base]\npreset = \"smoke\"\nseed = 1\n",
            crate::sweep::ExpandOptions::default(),
        )
        .unwrap();
        sweep.jobs[0].clone()
    }

    #[test]
    fn the_model_recovers_planted_rates_and_says_when_it_defaults() {
        let job = &smoke_job();
        let json = job.canonical_json.clone();
        let x = regressors("penetration", &json).unwrap();
        // Two attempts at a planted 2 µs per particle-step and 50 µs per grain-frame.
        let mut observations = Vec::new();
        for k in 0..2 {
            for (phase, rate, r) in [
                ("penetrate", 2e-6, Regressor::Penetration),
                (FIELD_FRAMES, 5e-5, Regressor::Frames),
            ] {
                observations.push(observation(
                    &format!("job{k}"),
                    &json,
                    phase,
                    1,
                    rate * x[&r],
                    rate * x[&r],
                ));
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

    #[test]
    fn lowering_is_charged_to_insert_jobs_only() {
        let parse = |protocol: &str| {
            let text = format!(
                "name = \"c\"\n[base]\npreset = \"smoke\"\nseed = 1\npreparation.protocol = \"{protocol}\"\n"
            );
            crate::sweep::parse("c.toml", &text, crate::sweep::ExpandOptions::default())
                .unwrap()
                .jobs[0]
                .canonical_json
                .clone()
        };
        let (insert, paper) = (parse("insert"), parse("paper"));
        let x = regressors("penetration", &insert).unwrap()[&Regressor::Lowering];
        assert!(x > 0.0);
        assert_eq!(
            regressors("penetration", &paper).unwrap()[&Regressor::Lowering],
            0.0
        );
        // An insert job lowered at 3 µs per unit: the paper job is charged nothing for it.
        let model = CostModel::fit(&[observation("i", &insert, "lower", 1, 3e-6 * x, 3e-6 * x)]);
        let lower = |json: &str| {
            model
                .predict("penetration", json)
                .unwrap()
                .phases
                .into_iter()
                .find(|(p, _)| p == "lower")
                .unwrap()
                .1
        };
        assert!((lower(&insert) - 3e-6 * x).abs() < 1e-9 * x);
        assert_eq!(lower(&paper), 0.0);
    }

    #[test]
    fn a_loaded_machine_does_not_move_the_prediction_and_the_quiet_share_is_measured() {
        let job = smoke_job();
        let json = job.canonical_json.clone();
        let x = regressors("penetration", &json).unwrap()[&Regressor::Penetration];
        // The same work (2 µs of CPU per unit on 2 threads) recorded at shares 0.9 (quiet)
        // and 0.1–0.5 (loaded): the CPU rate is the same, and the quiet share is the mean of
        // the three highest shares.
        let frames = regressors("penetration", &json).unwrap()[&Regressor::Frames];
        let mut observations = Vec::new();
        for (k, share) in [0.9, 0.5, 0.3, 0.2, 0.1, 0.9, 0.4, 0.3, 0.2, 0.1]
            .iter()
            .enumerate()
        {
            let cpu = 2e-6 * x;
            let key = format!("job{k}");
            observations.push(observation(
                &key,
                &json,
                "penetrate",
                2,
                cpu / (2.0 * share),
                cpu,
            ));
            // Frames at 10 µs a grain-frame (a phase that does not measure the share).
            let frames_cpu = 1e-5 * frames;
            observations.push(observation(
                &key,
                &json,
                FIELD_FRAMES,
                2,
                frames_cpu / (2.0 * share),
                frames_cpu,
            ));
        }
        let model = CostModel::fit(&observations);
        assert_eq!(model.threads(), 2);
        let quiet = (0.9 + 0.9 + 0.5) / 3.0;
        assert!((model.quiet_share().unwrap() - quiet).abs() < 1e-12);
        let p = model.predict("penetration", &json).unwrap();
        let penetrate = p.phases.iter().find(|(n, _)| n == "penetrate").unwrap().1;
        assert!((p.cpu_seconds - 2e-6 * x - 1e-5 * frames).abs() < 1e-9 * p.cpu_seconds);
        assert!((penetrate - 2e-6 * x / (2.0 * quiet)).abs() < 1e-9 * penetrate);
        // A thread count with no record takes the best recorded share and says so.
        let one = model
            .clone()
            .for_threads(1)
            .predict("penetration", &json)
            .unwrap();
        assert!(one.uses_defaults);
        // Left out one at a time, each job is predicted by the others: exactly its CPU time.
        let checks = leave_one_job_out(&observations, &observations[..6]);
        assert_eq!(checks.len(), 3);
        for c in &checks {
            let p = c.predicted.as_ref().unwrap();
            assert!((p.cpu_seconds / c.measured_cpu - 1.0).abs() < 1e-9, "{c:?}");
        }
        assert!((checks[1].share() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_held_out_job_is_not_its_own_evidence() {
        let job = smoke_job();
        let json = job.canonical_json.clone();
        let x = regressors("penetration", &json).unwrap()[&Regressor::Penetration];
        // Two jobs of the same parameters, one at twice the other's CPU rate: each predicts
        // the other, so the check reads ×2 and ×0.5, never 1.
        let frames = regressors("penetration", &json).unwrap()[&Regressor::Frames];
        let observations = vec![
            observation("a", &json, "penetrate", 1, 1e-6 * x, 1e-6 * x),
            observation("a", &json, FIELD_FRAMES, 1, 1e-5 * frames, 1e-5 * frames),
            observation("b", &json, "penetrate", 1, 2e-6 * x, 2e-6 * x),
            observation("b", &json, FIELD_FRAMES, 1, 2e-5 * frames, 2e-5 * frames),
        ];
        let checks = leave_one_job_out(&observations, &observations);
        let ratio = |c: &HeldOutCheck| c.predicted.as_ref().unwrap().cpu_seconds / c.measured_cpu;
        assert!((ratio(&checks[0]) - 2.0).abs() < 1e-9);
        assert!((ratio(&checks[1]) - 0.5).abs() < 1e-9);
    }
}
