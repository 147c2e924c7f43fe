//! Scene rules that need no full run: the intruder start rule, presets, and a short slice of the
//! HPC-scale `paper-fig2` scene.

use kphi::dem::measure::{check_immersion, sphere_volume_below, sphere_volume_in_cylinder};
use kphi::dem::penetration::{Phase, RunControl, RunStatus, SceneRun};
use kphi::dem::scene::{preset, PRESET_NAMES};
use std::sync::atomic::{AtomicBool, AtomicUsize};

/// The start rule: the intruder stands at H − 2.5 d and the grain count is adjusted until the
/// settled surface is 2–3 d above its bottom (`tests/kernel_bed.rs` checks this on the smoke bed);
/// the final check refuses anything outside 1.5–3.5 d. A start computed one diameter off (from
/// the radius instead of the diameter, or from the unadjusted target height) lands at the edge
/// of the adjustment band and beyond the final band once the bed settles differently.
#[test]
fn an_intruder_start_wrong_by_a_grain_diameter_is_caught() {
    let d = 3e-3;
    let surface = 0.080;
    let good = surface - 2.5 * d;
    assert!((check_immersion(surface, good, d).unwrap() - 2.5).abs() < 1e-9);
    // A bed that settled 0.2 d low plus a start one diameter too shallow: caught.
    assert!(check_immersion(surface - 0.2 * d, good + d, d).is_err());
    // A bed 0.2 d high plus a start one diameter too deep: caught.
    assert!(check_immersion(surface + 0.2 * d, good - d, d).is_err());
    assert!(
        check_immersion(surface, surface - 1.4 * d, d).is_err(),
        "1.4 d is too shallow"
    );
    assert!(
        check_immersion(surface, surface - 3.6 * d, d).is_err(),
        "3.6 d is too deep"
    );
    let message = check_immersion(surface, surface - 0.5 * d, d).unwrap_err();
    assert!(
        message.contains("0.50 grain diameters") && message.contains("allowed 1.5–3.5"),
        "{message}"
    );
}

#[test]
fn presets_have_their_documented_sizes() {
    let grains = |name: &str| preset(name).unwrap().estimated_grains();
    assert!(grains("smoke") <= 2000);
    assert!(grains("quick") <= 10_000);
    assert!(
        (30_000..=45_000).contains(&grains("reduced")),
        "reduced {}",
        grains("reduced")
    );
    assert!(
        (2_500_000..=3_300_000).contains(&grains("paper-fig2")),
        "paper-fig2 {}",
        grains("paper-fig2")
    );
    assert!(
        (140_000..=200_000).contains(&grains("paper-experiment")),
        "paper-experiment {}",
        grains("paper-experiment")
    );
    for name in PRESET_NAMES {
        let s = preset(name).unwrap();
        assert!(s.dt() > 0.0 && s.penetration_steps() > 0);
    }
    // paper-fig2 exceeds v_c = √(2gd)/10 = 1.40 cm/s at d = 1 mm, as the paper's 2 cm/s does.
    let fig2 = preset("paper-fig2").unwrap();
    assert!(
        (fig2.critical_speed() - 0.0140).abs() < 1e-4
            && fig2.intruder_speed > fig2.critical_speed()
    );
    assert!(
        preset("reduced").unwrap().critical_speed() > 0.02,
        "reduced does not warn"
    );
}

#[test]
fn paper_fig2_builds_and_runs_a_short_slice() {
    let mut run = SceneRun::new(preset("paper-fig2").unwrap());
    let cancel = AtomicBool::new(false);
    let threads = AtomicUsize::new(2);
    let mut progress = |_: &kphi::dem::penetration::Progress| {};
    let mut control = RunControl {
        stop_after_steps: Some(30),
        ..RunControl::new(&cancel, &threads, &mut progress)
    };
    assert!(matches!(
        run.run(&mut control).unwrap(),
        RunStatus::Interrupted
    ));
    assert_eq!(run.phase, Phase::Pour);
    assert!(
        run.sim.particles().len() > 10_000,
        "the first batch is in: {}",
        run.sim.particles().len()
    );
    assert!(run.grains_target() > 2_500_000);
    assert!(run
        .sim
        .particles()
        .position()
        .iter()
        .all(|p| p.iter().all(|x| x.is_finite())));
}

#[test]
fn exact_sphere_region_volumes() {
    let r = 1.0;
    let full = 4.0 / 3.0 * std::f64::consts::PI;
    assert!((sphere_volume_below(0.0, r, 0.0) - full / 2.0).abs() < 1e-12);
    assert!((sphere_volume_below(0.0, r, 2.0) - full).abs() < 1e-12);
    // A sphere centred on the side of a wide cylinder: half inside.
    let half = sphere_volume_in_cylinder([100.0, 0.0, 0.0], r, 100.0, -10.0, 10.0);
    assert!((half / (full / 2.0) - 1.0).abs() < 2e-3, "{half}");
    // Fully inside: exact.
    assert!(
        (sphere_volume_in_cylinder([0.0, 0.0, 0.0], r, 10.0, -10.0, 10.0) - full).abs() < 1e-12
    );
}

/// Protocol `insert` places the intruder above the highest grain top within its footprint: a
/// rough surface has grains standing well above its mean, and an intruder placed half a grain
/// above the mean surface starts inside them (the `reduced` insert jobs failed at the first step
/// of lowering with overlaps of 1.9–2.3 r). Grains outside the footprint do not count; a grain
/// overlapping its rim in plan view does.
#[test]
fn the_insertion_height_clears_the_highest_grain_in_the_footprint() {
    use kphi::dem::measure::highest_top_in_footprint;
    use kphi::dem::Particles;
    let (r, radius) = (1.5e-3, 15e-3);
    let mut grains = Particles::default();
    // A flat layer with tops at 80 mm, one grain 1.2 d higher on the axis, a taller one outside.
    for i in -8..=8 {
        grains.push_sphere([i as f64 * 2.0 * r, 0.0, 0.080 - r], [0.0; 3], r, 2500.0);
    }
    grains.push_sphere([0.003, 0.002, 0.080 - r + 3.6e-3], [0.0; 3], r, 2500.0);
    grains.push_sphere([0.030, 0.0, 0.090], [0.0; 3], r, 2500.0);
    assert!((highest_top_in_footprint(&grains, radius).unwrap() - (0.080 + 3.6e-3)).abs() < 1e-12);
    // A grain whose centre is outside the disc but which overlaps its rim counts.
    grains.push_sphere([radius + 0.9 * r, 0.0, 0.086], [0.0; 3], r, 2500.0);
    assert!((highest_top_in_footprint(&grains, radius).unwrap() - (0.086 + r)).abs() < 1e-12);
    assert_eq!(
        highest_top_in_footprint(&Particles::default(), radius),
        None
    );
}
