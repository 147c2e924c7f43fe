mod common;
use kphi::dem::triaxial::*;

struct Quiet;
impl TriaxialObserver for Quiet {}

#[test]
#[ignore]
fn explore() {
    let mu: f64 = std::env::var("MU").map(|s| s.parse().unwrap()).unwrap_or(0.0);
    let i: f64 = std::env::var("INERTIA").map(|s| s.parse().unwrap()).unwrap_or(1e-3);
    let n: usize = std::env::var("GRAINS").map(|s| s.parse().unwrap()).unwrap_or(1000);
    let spec = TriaxialSpec {
        grains: n,
        diameter: 3e-3,
        size_spread: 0.05,
        contact: common::contact(common::material(1e6, 0.8), mu, 0.0),
        preparation_friction: 0.0,
        confining_stress: 5e3,
        inertial_number: i,
        final_axial_strain: 0.10,
        sample_strain: 0.005,
        dt_fraction: 0.2,
        max_preparation_steps: 100_000,
        seed: 1,
    };
    let t = std::time::Instant::now();
    let out = Triaxial::new(spec, 2).unwrap().run(0.0, &mut Quiet).unwrap();
    println!("{:?}\n{:?}\npsi {} {} steps {} t {:?}", out.compression, out.relaxation, out.packing_interior, out.packing_global, out.shear_steps, t.elapsed());
    for s in &out.samples {
        let s3 = 0.5 * (s.lateral_stress[0] + s.lateral_stress[1]);
        let phi = ((s.axial_stress - s3) / (s.axial_stress + s3)).asin().to_degrees();
        println!("{:.3} ev {:+.4} sa {:.0} sl {:.0} {:.0} psi {:.4} Z {:.2} ag {:.1e} phi {:.2}", s.axial_strain, s.volumetric_strain, s.axial_stress, s.lateral_stress[0], s.lateral_stress[1], s.packing_fraction, s.coordination, s.agitation, phi);
    }
}
