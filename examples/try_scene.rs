use kphi::dem::penetration::*;
use kphi::dem::scene::preset;
use std::sync::atomic::{AtomicBool, AtomicUsize};
fn main() {
    let name = std::env::args().nth(1).unwrap_or("smoke".into());
    let threads: usize = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(2);
    let scene = preset(&name).unwrap();
    println!(
        "grains target {} dt {:.3e} pen steps {}",
        scene.estimated_grains(),
        scene.dt(),
        scene.penetration_steps()
    );
    let mut run = SceneRun::new(scene);
    let cancel = AtomicBool::new(false);
    let th = AtomicUsize::new(threads);
    let t0 = std::time::Instant::now();
    let mut progress = |p: &Progress| {
        println!(
            "{:?} {:.3} depth {:.4} grains {} step {} rate {:.2e}",
            p.phase, p.phase_fraction, p.depth, p.grains, p.step, p.particle_steps_per_second
        )
    };
    let mut ctl = RunControl::new(&cancel, &th, &mut progress);
    match run.run(&mut ctl) {
        Ok(RunStatus::Finished(r)) => {
            println!("bed {:?}", r.bed);
            println!("warnings {:?}", r.warnings);
            println!("timings {:?}", r.timings);
            for s in r.fdr.iter().step_by(4) {
                println!(
                    "{:.5} {:.4} b {:.4} s {:.4} r {:.4}",
                    s.depth, s.force, s.force_bottom, s.force_side, s.force_rim
                );
            }
            println!(
                "wall {:.1}s pst {:.3e}/s maxov {:.3} stiff {:.3}",
                t0.elapsed().as_secs_f64(),
                r.particle_steps as f64 / t0.elapsed().as_secs_f64(),
                r.max_overlap_fraction,
                r.max_stiffness_number
            );
        }
        Ok(RunStatus::Interrupted) => println!("interrupted"),
        Ok(RunStatus::BedReady(_)) => println!("bed ready"),
        Err(e) => println!("error {e}"),
    }
}
