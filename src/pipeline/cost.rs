//! Job cost: the planning estimate stored at submission (grains × steps) and the cost record of
//! every attempt (per phase and kernel section). The model fitted to those records is in
//! [`super::cost_model`].

pub use super::cost_model::{CostModel, Prediction};
use crate::db::{AttemptCost, CostItem, JobEstimate, OverlapRow, StiffnessRow};
use crate::dem::params::HERTZ_STRETCHED_FRACTION;
use crate::dem::penetration::{Phase, PhaseTiming};
use crate::dem::simulation::SectionSeconds;
use crate::dem::simulation::{OverlapHistogram, StiffnessHistograms, CONTACT_CLASSES};
use crate::sweep;
use crate::sweep::params::scene_from_params;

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
}
