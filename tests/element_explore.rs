//! Exploration harness for element tests outside CI (`--ignored`): one test from environment
//! variables, its summary and φ(ε) on stdout.
mod common;
use kphi::dem::triaxial::TriaxialSpec;
use kphi::pipeline::element::{friction_angles, run_element_test, ElementAnalysis};

fn env(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .map(|s| s.parse().unwrap())
        .unwrap_or(default)
}

#[test]
#[ignore]
fn explore() {
    let spec = TriaxialSpec {
        grains: env("GRAINS", 2000.0) as usize,
        diameter: 3e-3,
        size_spread: env("SPREAD", 0.05),
        contact: common::contact(common::material(env("G", 1e6), 0.8), env("MU", 0.0), 0.0),
        preparation_friction: env("MU_PREP", 0.0),
        confining_stress: env("SIGMA3", 5e3),
        inertial_number: env("INERTIA", 1e-3),
        final_axial_strain: env("STRAIN", 0.3),
        sample_strain: 0.002,
        dt_fraction: 0.2,
        max_preparation_steps: 400_000,
        seed: env("SEED", 1.0) as u64,
    };
    let t = std::time::Instant::now();
    let record =
        run_element_test(&spec, &ElementAnalysis::default(), 1, &mut |_, _, _| true).unwrap();
    let out = &record.outcome;
    println!("SPEC {spec:?}");
    println!(
        "PREP {:?} {:?} psi_int {:.4} psi_glob {:.4} shear_steps {} wall {:?}",
        out.compression,
        out.relaxation,
        out.packing_interior,
        out.packing_global,
        out.shear_steps,
        t.elapsed()
    );
    println!(
        "Q6 before {:?} after {:?}",
        record.order_before_shear, record.order_after_shear
    );
    println!("SUMMARY {:?}", record.summary);
    for (s, phi) in out.samples.iter().zip(friction_angles(out)).step_by(5) {
        println!(
            "{:.3} ev {:+.4} psi {:.4} Z {:.2} ag {:.1e} phi {:.2}",
            s.axial_strain,
            s.volumetric_strain,
            s.packing_fraction,
            s.coordination,
            s.agitation,
            phi
        );
    }
}
