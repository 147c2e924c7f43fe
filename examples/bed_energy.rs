//! The kinetic energy left in prepared beds, split into translation and rotation, and how few
//! grains hold it: the settle study's probe (README, "Why relative-cdt beds never settle").
//!
//!     cargo run --release --example bed_energy -- path/to/*.bed

use kphi::dem::penetration::SceneRun;

fn main() {
    for path in std::env::args().skip(1) {
        let run = match SceneRun::load(std::path::Path::new(&path)) {
            Ok(run) => run,
            Err(e) => {
                eprintln!("{path}: {e}");
                continue;
            }
        };
        let p = run.sim.particles();
        let norm2 = |v: [f64; 3]| v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
        let (mut translational, mut rotational) = (0.0, 0.0);
        let mut per_grain: Vec<f64> = Vec::new();
        for i in 0..p.len() {
            let mass = p.mass()[i];
            if !mass.is_finite() {
                continue;
            }
            let t = 0.5 * mass * norm2(p.velocity()[i]);
            let r = 0.5 * p.inertia()[i] * norm2(p.angular_velocity()[i]);
            translational += t;
            rotational += r;
            per_grain.push(t + r);
        }
        per_grain.sort_by(|a, b| b.total_cmp(a));
        let total: f64 = per_grain.iter().sum();
        let top: f64 = per_grain.iter().take(per_grain.len() / 100 + 1).sum();
        let above = per_grain.iter().filter(|e| **e > 0.01 * total).count();
        println!(
            "{path}: {} grains; translational {translational:.3e} J, rotational {rotational:.3e} J ({:.1} % rotation); the top 1 % of grains hold {:.1} %; {above} grains hold more than 1 % each",
            per_grain.len(),
            100.0 * rotational / total.max(f64::MIN_POSITIVE),
            100.0 * top / total.max(f64::MIN_POSITIVE)
        );
    }
}
