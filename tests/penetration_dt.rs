//! The penetration's own time step (`numerics.penetration_dt_fraction`) for paired dt studies on
//! one bed, and `numerics.allow_unsafe_dt`: neither moves an existing key at its default, the
//! bed is shared across penetration steps, the penetration really runs at its own step, and an
//! unsafe step is flagged.

mod common;
use kphi::dem::penetration::{Phase, SceneRun};
use kphi::sweep::{parse, ExpandOptions};

fn keys(extra: &str) -> (String, String, Vec<String>) {
    let text = format!("name = \"x\"\n[base]\npreset = \"smoke\"\nseed = 1\n{extra}\n");
    let sweep = parse("x.toml", &text, ExpandOptions::default()).expect("sweep");
    let job = &sweep.jobs[0];
    (job.key.clone(), job.bed_key.clone(), sweep.warnings.clone())
}

#[test]
fn defaults_keep_every_key_and_a_new_step_shares_the_bed() {
    let (base, base_bed, _) = keys("");
    assert_eq!(keys("numerics.penetration_dt_fraction = 0").0, base);
    assert_eq!(
        keys("numerics.penetration_dt_fraction = 0.2").0,
        base,
        "equal to dt_fraction"
    );
    assert_eq!(
        keys("numerics.allow_unsafe_dt = true").0,
        base,
        "a permission changes no trajectory"
    );
    let (fine, fine_bed, _) = keys("numerics.penetration_dt_fraction = 0.1");
    assert_ne!(fine, base);
    assert_eq!(
        fine_bed, base_bed,
        "the bed is prepared at dt_fraction either way"
    );
    let (coarse, coarse_bed, warnings) =
        keys("numerics.penetration_dt_fraction = 0.4\nnumerics.allow_unsafe_dt = true");
    assert_ne!(coarse, base);
    assert_eq!(coarse_bed, base_bed);
    assert!(
        warnings.iter().any(|w| w.contains("above MAX_DT_FRACTION")),
        "{warnings:?}"
    );
}

use common::run_scene as run;

#[test]
fn the_penetration_runs_at_its_own_step_from_a_shared_bed() {
    let mut scene = kphi::dem::scene::preset("smoke").unwrap();
    scene.target_depth = 0.004;
    let mut bed = SceneRun::new(scene.clone());
    assert!(run(&mut bed, true).is_none());
    assert_eq!(bed.phase, Phase::Penetrate);
    let bed_dt = bed.sim.numerics().dt;
    assert_eq!(bed_dt, scene.dt());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bed.ckpt");
    bed.save(&path).unwrap();
    let penetrate = |fraction: Option<f64>| {
        let mut job = SceneRun::load(&path).unwrap();
        let mut s = scene.clone();
        s.penetration_dt_fraction = fraction;
        job.adopt_scene(s.clone()).unwrap();
        assert_eq!(job.sim.numerics().dt, s.penetration_dt());
        let start = job.sim.step_count();
        let result = run(&mut job, false).expect("finished");
        (job.sim.step_count() - start, result)
    };
    let (steps_default, default) = penetrate(None);
    let (steps_half, half) = penetrate(Some(0.1));
    // Half the step, twice the steps over the same travel, and the same depth reached.
    // (each count is ⌈travel / (v dt)⌉, so the doubled one may be one short)
    assert!(
        steps_half.abs_diff(2 * steps_default) <= 1,
        "{steps_half} vs {steps_default}"
    );
    let depth = |r: &kphi::dem::penetration::JobResult| r.fdr.last().unwrap().depth;
    assert!((depth(&half) - depth(&default)).abs() < 1e-9);
    assert!(!default
        .warnings
        .iter()
        .any(|w| w.contains("unsafe time step")));
    let (_, unsafe_run) = penetrate(Some(0.4));
    assert!(
        unsafe_run
            .warnings
            .iter()
            .any(|w| w.contains("unsafe time step")),
        "{:?}",
        unsafe_run.warnings
    );
}
