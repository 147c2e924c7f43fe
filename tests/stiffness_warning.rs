//! The time-step warning separates the step the paper uses from one known to be bad: on the
//! same prepared bed (Table 2 materials, G = 1 MPa, e = 0.8), a penetration at 0.2 T_R does not
//! warn and one at 0.4 T_R does (dt·ω is linear in dt: 0.72–0.75 against 1.3–1.8 on the loaded
//! grain–intruder contacts). The warning is a fraction of the damped Verlet bound, so heavier
//! damping (lower e) warns earlier.

mod common;
use kphi::dem::penetration::{Phase, RunControl, SceneRun};
use kphi::dem::scene::preset;
use kphi::dem::timestep::{stiffness_warning, verlet_bound};
use std::sync::atomic::{AtomicBool, AtomicUsize};

use common::run_scene as run_to_end;

#[test]
fn the_bound_follows_the_damping() {
    // ζ = √(5/6)|β|: 0.065 at e = 0.8 (bound 1.87), 0.63 at e = 0.05 (bound 1.10), 0 at e = 1.
    assert!(
        (verlet_bound(0.8) - 1.874).abs() < 2e-3,
        "{}",
        verlet_bound(0.8)
    );
    assert!(
        (verlet_bound(0.05) - 1.104).abs() < 2e-3,
        "{}",
        verlet_bound(0.05)
    );
    assert_eq!(verlet_bound(1.0), 2.0);
    assert!(stiffness_warning(0.8) > 0.75 && stiffness_warning(0.8) < 1.3);
}

#[test]
fn a_coarse_step_warns_and_the_papers_does_not() {
    let scene = preset("smoke").unwrap();
    let mut bed = SceneRun::new(scene.clone());
    assert!(run_to_end(&mut bed, true).is_none());
    assert_eq!(bed.phase, Phase::Penetrate);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bed.ckpt");
    bed.save(&path).unwrap();

    let penetrate = |fraction: f64| {
        let mut run = SceneRun::load(&path).unwrap();
        let mut s = scene.clone();
        s.dt_fraction = fraction;
        s.target_depth = 0.006;
        run.adopt_scene(s.clone()).unwrap();
        run.sim.numerics_mut().dt = s.dt();
        run_to_end(&mut run, false).expect("finished")
    };
    let fine = penetrate(0.2);
    let coarse = penetrate(0.4);
    let warned =
        |r: &kphi::dem::penetration::JobResult| r.warnings.iter().any(|w| w.contains("dt·√(k/m*)"));
    let limit = stiffness_warning(scene.material.restitution);
    assert!(
        fine.max_stiffness_number < limit && !warned(&fine),
        "0.2 T_R: max dt·ω {} (warning above {limit}), {:?}",
        fine.max_stiffness_number,
        fine.warnings
    );
    assert!(
        coarse.max_stiffness_number > limit && warned(&coarse),
        "0.4 T_R: max dt·ω {} (warning above {limit}), {:?}",
        coarse.max_stiffness_number,
        coarse.warnings
    );
    // dt·ω is linear in dt, so the coarse run reads about twice the fine one.
    let ratio = coarse.max_stiffness_number / fine.max_stiffness_number;
    eprintln!(
        "max dt·ω: {:.3} at 0.2 T_R, {:.3} at 0.4 T_R (warning above {limit:.3})",
        fine.max_stiffness_number, coarse.max_stiffness_number
    );
    assert!(ratio > 1.6 && ratio < 2.6, "ratio {ratio}");
}

#[test]
fn a_numerical_failure_says_where_and_what_to_change() {
    let mut run = SceneRun::new(preset("smoke").unwrap());
    // A limit far below what pouring reaches, so the guard trips within the first batches.
    run.sim.numerics_mut().max_overlap_fraction = 0.01;
    let cancel = AtomicBool::new(false);
    let threads = AtomicUsize::new(1);
    let mut progress = |_: &kphi::dem::penetration::Progress| {};
    let mut control = RunControl::new(&cancel, &threads, &mut progress);
    let failure = match run.run(&mut control) {
        Err(f) => f,
        Ok(_) => panic!("the run should have stopped at the overlap guard"),
    };
    assert!(failure.is_deterministic());
    let text = failure.to_string();
    for needed in [
        "overlap",
        "in phase",
        "dt·√(k/m*)",
        "99.9th-percentile overlaps",
        "raise grain.shear_modulus",
    ] {
        assert!(text.contains(needed), "{needed} missing from: {text}");
    }
}

/// The warning is predicted at submission too, from the damping: the default 0.2 T_R warns for
/// e = 0.05 (damped Verlet bound 1.10; that bed never settled in the edge-case study) and not
/// for Table 2's e = 0.8; half the step clears e = 0.05.
#[test]
fn submission_warns_when_the_damping_lowers_the_bound_below_the_step() {
    let warns = |extra: &str| -> bool {
        let text = format!("name = \"x\"\n[base]\npreset = \"quick\"\n{extra}\n");
        let sweep = kphi::sweep::parse("x.toml", &text, kphi::sweep::ExpandOptions::default())
            .expect("valid sweep");
        sweep
            .warnings
            .iter()
            .any(|w| w.contains("damped Verlet bound"))
    };
    assert!(!warns(""), "Table 2 at 0.2 T_R");
    assert!(warns("grain.restitution = 0.05"));
    assert!(!warns(
        "grain.restitution = 0.05\nnumerics.dt_fraction = 0.1"
    ));
    assert!(
        warns("numerics.dt_fraction = 0.3"),
        "0.3 T_R warns after the run too"
    );
}
