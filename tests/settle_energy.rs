//! `preparation.settle_energy`: the settle criterion on the translational kinetic energy.
//! `relative-cdt` beds kept 100 % of their leftover kinetic energy as the spin of a handful of
//! grains (a spin about a contact normal meets no friction and no cdt torque), so the total
//! criterion waited at its cap for grains that no longer move. At "total" the key is absent from
//! every key; the translational criterion reads what it says and really settles such a bed.

mod common;
use common::run_scene;
use kphi::dem::penetration::{Phase, SceneRun};
use kphi::dem::scene::SettleEnergy;
use kphi::sweep::{parse, ExpandOptions};

fn keys(extra: &str) -> (String, String) {
    let text = format!("name = \"x\"\n[base]\npreset = \"smoke\"\nseed = 1\n{extra}\n");
    let sweep = parse("x.toml", &text, ExpandOptions::default()).expect("sweep");
    (sweep.jobs[0].key.clone(), sweep.jobs[0].bed_key.clone())
}

#[test]
fn total_keeps_every_key_and_translational_makes_its_own_bed() {
    let base = keys("");
    assert_eq!(keys("preparation.settle_energy = \"total\""), base);
    let translational = keys("preparation.settle_energy = \"translational\"");
    assert_ne!(translational.0, base.0);
    assert_ne!(translational.1, base.1, "the criterion shapes the bed");
    let Err(error) = parse(
        "x.toml",
        "name = \"x\"\n[base]\npreset = \"smoke\"\npreparation.settle_energy = \"rotational\"\n",
        ExpandOptions::default(),
    ) else {
        panic!("an unknown criterion is refused");
    };
    let text = error.to_string();
    assert!(
        text.contains("preparation.settle_energy") && text.contains("translational"),
        "{text}"
    );
}

#[test]
fn a_relative_cdt_bed_settles_on_its_translational_energy() {
    let mut scene = kphi::dem::scene::preset("smoke").unwrap();
    scene.rolling_model = kphi::dem::RollingModel::RelativeCdt;
    scene.settle_energy = SettleEnergy::Translational;
    let mut run = SceneRun::new(scene.clone());
    assert!(run_scene(&mut run, true).is_none());
    assert_eq!(run.phase, Phase::Penetrate);
    let bed = run.bed.clone().unwrap();
    assert!(bed.settle_converged, "{:?}", run.warnings);
    let translational = run.sim.translational_kinetic_energy();
    let total = run.sim.kinetic_energy();
    assert!(translational <= total);
    // The criterion read the translational energy against a translational reference.
    assert!(bed.kinetic_final < scene.settle_energy_ratio * bed.kinetic_reference);
    assert!(
        (bed.kinetic_final - translational).abs() <= 1e-9 * bed.kinetic_reference,
        "kinetic_final {} is the translational energy {translational}",
        bed.kinetic_final
    );
}
