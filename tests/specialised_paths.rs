//! A contact class with μ = 0 takes its own path through the pair pass (no spring, no rotation
//! of it, no moment). It must give the general path's positions, velocities and spins bit for
//! bit (zeros of either sign being equal), on the penetration of a frictionless bed, with the
//! energy books open, for both rolling models and for equal and unequal grains.

mod common;
use common::run_scene;
use kphi::dem::penetration::{Phase, SceneRun};
use kphi::dem::RollingModel;

fn frictionless_bed(polydisperse: bool) -> std::path::PathBuf {
    smoke_bed(Some(0.0), polydisperse)
}

/// The smoke bed, prepared with grain–grain μ `friction` (the preset's when `None`).
fn smoke_bed(friction: Option<f64>, polydisperse: bool) -> std::path::PathBuf {
    let mut scene = kphi::dem::scene::preset("smoke").unwrap();
    if let Some(mu) = friction {
        scene.friction_grain_grain = mu;
    }
    if polydisperse {
        let d = scene.grain_diameter;
        scene.size_distribution = Some(
            kphi::dem::size_distribution::SizeDistribution::TruncatedGaussian {
                mean: d,
                sd: 0.1 * d,
                min: 0.8 * d,
                max: 1.2 * d,
            },
        );
    }
    let mut run = SceneRun::new(scene);
    assert!(run_scene(&mut run, true).is_none());
    assert_eq!(run.phase, Phase::Penetrate);
    let dir = std::env::temp_dir().join(format!(
        "kphi-specialised-{}-{polydisperse}-{friction:?}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bed.ckpt");
    run.save(&path).unwrap();
    path
}

fn state(run: &SceneRun) -> Vec<f64> {
    let p = run.sim.particles();
    let mut out = Vec::new();
    for i in 0..p.len() {
        out.extend_from_slice(&p.position()[i]);
        out.extend_from_slice(&p.velocity()[i]);
        out.extend_from_slice(&p.angular_velocity()[i]);
    }
    let e = run.sim.energy_balance().unwrap();
    // Every kind the books keep, each contact's dissipation included (the pair passes hand it to
    // the books in their own records), not only the residual they sum to.
    out.extend_from_slice(&[
        e.terms.intruder_work,
        e.terms.normal_damping,
        e.terms.tangential_damping,
        e.terms.sliding,
        e.terms.rolling,
        e.terms.stiffness_change,
        e.residual,
    ]);
    out.extend_from_slice(&run.sim.intruder_load().total_force);
    let diagnostics = run.sim.diagnostics();
    out.extend_from_slice(&[
        diagnostics.max_overlap_fraction,
        diagnostics.max_stiffness_number,
        diagnostics.contacts_last_step as f64,
        diagnostics.sliding_last_step as f64,
    ]);
    let elastic = run.sim.energy_account().map_or(f64::NAN, |a| a.elastic_now);
    out.push(elastic);
    out
}

#[test]
fn the_frictionless_path_is_bitwise_the_general_path() {
    let equal_grains = frictionless_bed(false);
    for (model, polydisperse) in [
        (RollingModel::OwnSpin, false),
        (RollingModel::RelativeCdt, false),
        (RollingModel::OwnSpin, true),
    ] {
        let bed = if polydisperse {
            frictionless_bed(true)
        } else {
            equal_grains.clone()
        };
        let mut results = Vec::new();
        for specialise in [true, false] {
            let mut run = SceneRun::load(&bed).unwrap();
            // The rolling law switches at the start of the penetration, in both runs alike.
            run.sim.contact_mut().rolling_model = model;
            run.sim.set_contact_specialisation(specialise);
            run.sim.set_threads(2);
            for _ in 0..1500 {
                run.sim.step().unwrap();
            }
            results.push(state(&run));
        }
        // `==` on f64 treats +0 and −0 as equal, as the issue allows; everything else is bits.
        assert!(
            results[0] == results[1],
            "{model:?}, polydisperse {polydisperse}: the frictionless path differs"
        );
    }
}

/// Identical frictional grains take the four-wide pair pass; it must give the scalar pass's
/// state bit for bit (signs of zeros included), with the books open, for both rolling models
/// (own-spin runs the scalar pass's uniform path, relative-cdt its general one).
#[test]
fn the_four_wide_pair_pass_is_bitwise_the_scalar_pass() {
    let bed = smoke_bed(None, false);
    for model in [RollingModel::OwnSpin, RollingModel::RelativeCdt] {
        let mut results = Vec::new();
        for vector in [true, false] {
            let mut run = SceneRun::load(&bed).unwrap();
            run.sim.contact_mut().rolling_model = model;
            run.sim.set_vector_pair_pass(vector);
            run.sim.set_threads(2);
            for _ in 0..1500 {
                run.sim.step().unwrap();
            }
            let bits: Vec<u64> = state(&run).iter().map(|x| x.to_bits()).collect();
            results.push(bits);
        }
        assert!(
            results[0] == results[1],
            "{model:?}: the four-wide pass differs"
        );
    }
}

/// The gather sums each grain's pairs with lane blends instead of a branch per pair; it must
/// give the scalar loop's state bit for bit (signs of zeros included), with the books open, for
/// both rolling models, on equal and on unequal grains (the latter take the scalar pair pass, so
/// the blended gather is checked against the same pair outputs either way). A change of one
/// term's order or sign in the blended sum shows here within the 1 500 steps.
#[test]
fn the_branch_free_gather_is_bitwise_the_scalar_gather() {
    let equal_grains = smoke_bed(None, false);
    let unequal_grains = smoke_bed(None, true);
    for (model, bed) in [
        (RollingModel::OwnSpin, &equal_grains),
        (RollingModel::RelativeCdt, &equal_grains),
        (RollingModel::RelativeCdt, &unequal_grains),
    ] {
        let mut results = Vec::new();
        for vector in [true, false] {
            let mut run = SceneRun::load(bed).unwrap();
            run.sim.contact_mut().rolling_model = model;
            run.sim.set_vector_gather(vector);
            run.sim.set_threads(2);
            for _ in 0..1500 {
                run.sim.step().unwrap();
            }
            let bits: Vec<u64> = state(&run).iter().map(|x| x.to_bits()).collect();
            results.push(bits);
        }
        assert!(
            results[0] == results[1],
            "{model:?} on {}: the blended gather differs",
            bed.display()
        );
    }
}
