//! Packing-fraction control (protocol friction-tuned): the pour friction μ_prep is searched
//! until ψ_core is within ±0.002 of the target, in at most 6 preparations; an unreachable target
//! is an error that states the range measured at the two ends.
//!
//! The smoke bed's core holds only ~100 grains and its ψ_core moves by ±0.005 between
//! preparations, so these tests use a tolerance of 0.006; sweeps use the paper's 0.002, which
//! needs `quick` scale or larger.

use kphi::dem::penetration::{
    RunControl, RunFailure, RunStatus, SceneRun, MAX_PACKING_TRIES, PACKING_FRICTION_MAX,
};
use kphi::dem::scene::preset;
use std::sync::atomic::{AtomicBool, AtomicUsize};

const TOLERANCE: f64 = 0.006;

fn prepare(target: f64) -> Result<RunStatus, RunFailure> {
    let mut scene = preset("smoke").unwrap();
    scene.packing_fraction_target = target;
    scene.packing_tolerance = TOLERANCE;
    let mut run = SceneRun::new(scene);
    let cancel = AtomicBool::new(false);
    let threads = AtomicUsize::new(2);
    let mut progress = |_: &kphi::dem::penetration::Progress| {};
    let mut control = RunControl {
        stop_at_preparation_end: true,
        ..RunControl::new(&cancel, &threads, &mut progress)
    };
    run.run(&mut control)
}

#[test]
fn the_pour_friction_is_searched_until_the_target_is_met() {
    let target = 0.590;
    let bed = match prepare(target) {
        Ok(RunStatus::BedReady(bed)) => bed,
        Err(e) => panic!("preparation failed: {e}"),
        _ => panic!("unexpected status"),
    };
    let tries = &bed.packing_tries;
    println!(
        "tries: {tries:?}, final ψ_core {}",
        bed.measurement.psi_core
    );
    assert!(tries.len() <= MAX_PACKING_TRIES);
    assert_eq!(tries[0].0, 0.0, "the dense end first");
    assert_eq!(tries[1].0, PACKING_FRICTION_MAX, "then the loose end");
    assert!(tries[0].1 > tries[1].1, "μ_prep = 0 packs denser");
    assert!((tries.last().unwrap().1 - target).abs() <= TOLERANCE);
    // The immersion adjustment afterwards touches only the top layers.
    assert!(
        (bed.measurement.psi_core - target).abs() <= 2.0 * TOLERANCE,
        "final ψ_core {}",
        bed.measurement.psi_core
    );
}

#[test]
fn an_unreachable_target_states_the_reachable_range() {
    match prepare(0.66) {
        Err(RunFailure::Preparation(message)) => {
            assert!(
                message.contains("outside the reachable range ["),
                "{message}"
            );
        }
        other => panic!("expected a preparation error, got {:?}", other.map(|_| ())),
    }
}
