//! `kphi bench --job lattice`: a preset's full grain count stepped at once, for the throughput
//! and memory of scenes too large to prepare on this machine (Speed issue item 5: `paper-fig2`,
//! ≈ 2.9 × 10⁶ grains). Every grain the job would pour is placed in one go on the pour's own
//! lattice, continued layer above layer from the floor up to the container's top with the
//! intruder standing, and the column is stepped under gravity: it falls and compacts from the
//! floor up. This is not a prepared bed — the first steps have few contacts and the falling
//! grains force frequent neighbour rebuilds — so the rate is reported per block of steps along
//! with the contacts per grain it was measured at.

use crate::dem::penetration::SceneRun;
use crate::dem::scene::preset;
use std::time::Instant;

/// Steps of each reported block.
const BLOCK_STEPS: u64 = 500;
/// Untimed steps before the first block (the first neighbour list of the whole column).
const WARM_UP_STEPS: u64 = 20;

/// Prints the column's figures, `particle_steps_per_s=<value>` (over all timed steps) last.
pub fn run(preset_name: &str, steps: u64, threads: usize) -> anyhow::Result<i32> {
    let Some(scene) = preset(preset_name) else {
        eprintln!(
            "error: --preset `{preset_name}` is not a preset (allowed: {})",
            crate::dem::scene::PRESET_NAMES.join(", ")
        );
        return Ok(2);
    };
    let built = Instant::now();
    let mut run = SceneRun::new(scene);
    let placed = run.fill_pour_lattice();
    let target = run.grains_target();
    let highest = run
        .sim
        .particles()
        .position()
        .iter()
        .map(|p| p[2])
        .fold(f64::NEG_INFINITY, f64::max);
    println!(
        "bench --job lattice: preset {preset_name} ({} rolling, dt = {:.3e} s), {placed} of its {target} grains on the pour lattice up to z = {:.1} mm in a container {:.0} mm tall ({:.1} s to place), {steps} steps, {threads} thread(s)",
        match run.scene.rolling_model {
            crate::dem::params::RollingModel::OwnSpin => "own-spin",
            crate::dem::params::RollingModel::RelativeCdt => "relative-cdt",
        },
        run.sim.numerics().dt,
        highest * 1e3,
        run.scene.container_height * 1e3,
        built.elapsed().as_secs_f64()
    );
    run.sim.set_threads(threads);
    let step = |run: &mut SceneRun, count: u64| -> anyhow::Result<()> {
        for _ in 0..count {
            run.sim
                .step()
                .map_err(|e| anyhow::anyhow!("the lattice column: {e}"))?;
        }
        Ok(())
    };
    let warm = Instant::now();
    step(&mut run, WARM_UP_STEPS)?;
    println!(
        "warm_up_seconds={:.1} ({WARM_UP_STEPS} steps, the first neighbour list included)",
        warm.elapsed().as_secs_f64()
    );
    let n = run.sim.particles().len();
    let sections_before = run.sim.section_seconds();
    let builds_before = run.sim.neighbours().builds;
    let mut timed = 0.0;
    let mut done = 0;
    while done < steps {
        let block = BLOCK_STEPS.min(steps - done);
        let builds = run.sim.neighbours().builds;
        let started = Instant::now();
        step(&mut run, block)?;
        let seconds = started.elapsed().as_secs_f64();
        timed += seconds;
        done += block;
        println!(
            "block: steps {}..{}, {:.1} s, {:.2} M particle-steps/s, contacts_per_grain={:.2}, neighbour_rebuilds={}",
            done - block + WARM_UP_STEPS,
            done + WARM_UP_STEPS,
            seconds,
            n as f64 * block as f64 / seconds / 1e6,
            run.sim.diagnostics().contacts_last_step as f64 / n as f64,
            run.sim.neighbours().builds - builds
        );
    }
    println!("wall_seconds={timed:.3}");
    let sections = run.sim.section_seconds().since(&sections_before);
    println!(
        "sections: {}",
        super::bench::section_shares(&sections, timed)
    );
    println!(
        "neighbour_rebuilds={}",
        run.sim.neighbours().builds - builds_before
    );
    println!(
        "neighbour_pairs_per_grain={:.2}",
        run.sim.neighbours().len() as f64 / n as f64
    );
    println!(
        "memory_per_grain_bytes={:.0}",
        run.sim.memory_bytes() as f64 / n as f64
    );
    if let Some(peak) = crate::pipeline::cost::peak_rss_bytes() {
        println!("peak_rss_bytes={peak} ({:.2} GB)", peak as f64 / 1e9);
    }
    println!(
        "particle_steps_per_s={:.0}",
        n as f64 * steps as f64 / timed
    );
    Ok(0)
}
