//! `kphi bench --job whole`: a preset's job end to end — the pour from nothing, settling, the
//! bed's immersion adjustments, the penetration to its target depth — timed once, for the
//! end-to-end row of the comparison with LIGGGHTS (`benches/liggghts_whole_job.sh`).
//!
//! With `--export-lammps DIR` the job is stepped one step at a time instead (not timed), and what
//! it does to the grain set and the scene between steps — each batch poured, the grains cut above
//! a height, a change of friction or of step, the intruder placed or set moving — is written as a
//! LIGGGHTS script `DIR/whole.in` that does the same at the same steps (`whole.vars` holds the
//! scene's numbers). LIGGGHTS then steps as many grains for as many steps as kphi did; its
//! trajectory is its own, so what it holds after a cut differs by a few grains.

use super::bench_job::{bench_scene, lammps_vars};
use crate::dem::penetration::{RunControl, RunStatus, SceneRun};
use crate::dem::shapes::GrainShape;
use std::fmt::Write;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize};
use std::time::Instant;

/// `kphi bench --job whole [--export-lammps DIR]`: prints the job's phases and, last,
/// `particle_steps_per_s=<value>` (the timed run) or the files written (the export).
pub fn run(preset_name: &str, threads: usize, export: Option<&Path>) -> anyhow::Result<i32> {
    match export {
        Some(dir) => export_replay(preset_name, threads, dir),
        None => time_whole_job(preset_name, threads),
    }
}

fn time_whole_job(preset_name: &str, threads: usize) -> anyhow::Result<i32> {
    let mut run = SceneRun::new(bench_scene(preset_name)?);
    run.sim.set_threads(threads);
    let cancel = AtomicBool::new(false);
    let thread_count = AtomicUsize::new(threads);
    let mut progress = |_: &crate::dem::penetration::Progress| {};
    let mut control = RunControl::new(&cancel, &thread_count, &mut progress);
    let started = Instant::now();
    let status = run
        .run(&mut control)
        .map_err(|e| anyhow::anyhow!("the {preset_name} job: {e}"))?;
    let seconds = started.elapsed().as_secs_f64();
    let RunStatus::Finished(result) = status else {
        anyhow::bail!("the {preset_name} job stopped before its end");
    };
    println!(
        "bench --job whole: preset {preset_name} (relative-cdt rolling), {threads} thread(s), {} grains at the end",
        run.sim.grain_count()
    );
    for (phase, timing) in &result.timings {
        println!(
            "phase {}: {} steps, {:.3e} particle-steps, {:.1} s",
            phase.name(),
            timing.steps,
            timing.particle_steps as f64,
            timing.wall_seconds
        );
    }
    for warning in &result.warnings {
        println!("job warning: {warning}");
    }
    println!("steps={}", result.steps);
    println!("particle_steps={}", result.particle_steps);
    println!("wall_seconds={seconds:.1}");
    println!(
        "particle_steps_per_s={:.0}",
        result.particle_steps as f64 / seconds
    );
    Ok(0)
}

/// What the replay compares between two steps.
#[derive(Clone, Copy, PartialEq)]
struct SceneState {
    grains: usize,
    dt: f64,
    sliding: f64,
    intruder_present: bool,
    intruder_vz: f64,
}

fn scene_state(run: &SceneRun) -> SceneState {
    let intruder = run.sim.intruder();
    SceneState {
        grains: run.sim.grain_count(),
        dt: run.sim.numerics().dt,
        sliding: run.sim.contact().grain_grain.sliding,
        intruder_present: intruder.is_some(),
        intruder_vz: intruder.map_or(0.0, |b| b.velocity[2]),
    }
}

/// The LIGGGHTS script being written: `run` commands between the events.
struct Replay {
    script: String,
    written_to_step: u64,
    move_fixes: usize,
    events: usize,
    /// Grains poured and cut, summed over the events.
    poured: usize,
    removed: usize,
}

impl Replay {
    /// Runs LIGGGHTS up to `step` (the events that follow happen before that step).
    fn run_to(&mut self, step: u64) -> std::fmt::Result {
        if step > self.written_to_step {
            writeln!(self.script, "run {}", step - self.written_to_step)?;
            self.written_to_step = step;
        }
        Ok(())
    }

    fn place_intruder(&mut self) -> std::fmt::Result {
        self.events += 1;
        writeln!(
            self.script,
            "fix cyl all mesh/surface/stress file ${{stl}} type 2\n\
             fix intr all wall/gran model hertz tangential history rolling_friction cdt mesh n_meshes 1 meshes cyl\n\
             fix load all ave/time 1 1 1 f_cyl[3] file ${{force}}"
        )
    }
}

fn export_replay(preset_name: &str, threads: usize, dir: &Path) -> anyhow::Result<i32> {
    let scene = bench_scene(preset_name)?;
    if scene.grain_shape != GrainShape::Sphere || scene.size_distribution.is_some() {
        anyhow::bail!(
            "--job whole --export-lammps replays monodisperse spheres only; preset `{preset_name}` has other grains"
        );
    }
    std::fs::create_dir_all(dir)?;
    let density = scene.material.density;
    let mut run = SceneRun::new(scene);
    run.sim.set_threads(threads);
    let cancel = AtomicBool::new(false);
    let thread_count = AtomicUsize::new(threads);
    let mut progress = |_: &crate::dem::penetration::Progress| {};
    let mut replay = Replay {
        script: String::from(
            "# written by `kphi bench --job whole --export-lammps`: the job's events at its steps\n",
        ),
        written_to_step: 0,
        move_fixes: 0,
        events: 0,
        poured: 0,
        removed: 0,
    };
    let mut placed_z = run.sim.intruder().map(|b| b.bottom_centre[2]);
    if placed_z.is_some() {
        replay.place_intruder()?;
    }
    let started = Instant::now();
    loop {
        let before = scene_state(&run);
        let step = run.sim.step_count();
        let mut control = RunControl::new(&cancel, &thread_count, &mut progress);
        control.stop_after_steps = Some(1);
        let finished = match run
            .run(&mut control)
            .map_err(|e| anyhow::anyhow!("the {preset_name} job: {e}"))?
        {
            RunStatus::Interrupted => false,
            RunStatus::Finished(_) => true,
            RunStatus::BedReady(_) => anyhow::bail!("the {preset_name} job stopped at its bed"),
        };
        let after = scene_state(&run);
        if after != before {
            replay.run_to(step)?;
            if after.intruder_present && !before.intruder_present {
                if placed_z.is_some() {
                    anyhow::bail!("the intruder was placed twice: the replay takes one placement");
                }
                placed_z = run.sim.intruder().map(|b| b.bottom_centre[2]);
                replay.place_intruder()?;
            } else if !after.intruder_present && before.intruder_present {
                anyhow::bail!("the intruder was removed: the replay cannot follow");
            }
            write_events(&mut replay, &run, &before, &after, density)?;
        }
        if finished {
            break;
        }
    }
    replay.run_to(run.sim.step_count())?;
    let Some(intruder_z) = placed_z else {
        anyhow::bail!("the {preset_name} job never placed its intruder");
    };
    let vars = lammps_vars(&run.scene, run.sim.grain_count(), Some(intruder_z), false);
    let height = run.scene.container_height;
    let half = 0.5 * run.scene.container_diameter + run.scene.grain_diameter;
    let vars = format!(
        "{vars}half {half:e}\nzlo {:e}\nzhi {:e}\n",
        -run.scene.grain_diameter,
        height + 0.1
    );
    std::fs::write(dir.join("whole.in"), &replay.script)?;
    std::fs::write(dir.join("whole.vars"), vars)?;
    println!(
        "bench --job whole: preset {preset_name}, {} steps, {} events replayed, {:.0} s",
        run.sim.step_count(),
        replay.events,
        started.elapsed().as_secs_f64()
    );
    println!("poured={}", replay.poured);
    println!("removed={}", replay.removed);
    println!("replay written to {}/whole.in and .vars", dir.display());
    Ok(0)
}

/// The LIGGGHTS commands that take the scene from `before` to `after` (one step apart).
fn write_events(
    replay: &mut Replay,
    run: &SceneRun,
    before: &SceneState,
    after: &SceneState,
    density: f64,
) -> anyhow::Result<()> {
    let p = run.sim.particles();
    let out = &mut replay.script;
    if after.grains > before.grains {
        let new = poured_grains(p.position(), after.grains - before.grains);
        replay.poured += new.len();
        writeln!(out, "group old type 1")?;
        for &i in &new {
            let x = p.position()[i];
            writeln!(
                out,
                "create_atoms 1 single {:.17e} {:.17e} {:.17e} units box",
                x[0], x[1], x[2]
            )?;
        }
        let diameter = 2.0 * p.radius()[new[0]];
        writeln!(
            out,
            "group grains type 1\ngroup new subtract grains old\n\
             set group new diameter {diameter:e}\nset group new density {density}\n\
             group new delete\ngroup old delete\ngroup grains delete"
        )?;
        replay.events += 1;
    } else if after.grains < before.grains {
        replay.removed += before.grains - after.grains;
        // kphi cut every grain above a height; LIGGGHTS cuts above the highest grain kphi kept.
        let kept_top = p
            .position()
            .iter()
            .map(|x| x[2])
            .fold(f64::NEG_INFINITY, f64::max);
        writeln!(
            out,
            "region cut{n} block INF INF INF INF {kept_top:e} INF units box\ndelete_atoms region cut{n}",
            n = replay.events
        )?;
        replay.events += 1;
    }
    if after.sliding != before.sliding {
        writeln!(
            out,
            "fix m4 all property/global coefficientFriction peratomtypepair 2 {} ${{mu_gw}} ${{mu_gw}} ${{mu_gw}}",
            after.sliding
        )?;
        replay.events += 1;
    }
    if after.dt != before.dt {
        writeln!(out, "timestep {:e}", after.dt)?;
        replay.events += 1;
    }
    if after.intruder_vz != before.intruder_vz {
        // Moves superpose in LIGGGHTS: each change adds the difference.
        let change = after.intruder_vz - before.intruder_vz;
        writeln!(
            out,
            "fix mv{} all move/mesh mesh cyl linear 0.0 0.0 {change:e}",
            replay.move_fixes
        )?;
        replay.move_fixes += 1;
        replay.events += 1;
    }
    Ok(())
}

/// The `added` grains of a batch just poured: the highest ones, since a batch is placed above
/// every grain present (after one step, and perhaps a spatial sort that scattered them through
/// the arrays; grain ids cannot tell them, as `push_sphere` numbers from the last grain's id).
/// Placed where kphi holds them after that step, at rest as kphi inserts them.
fn poured_grains(positions: &[crate::dem::vec3::Vec3], added: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..positions.len()).collect();
    order.sort_by(|&a, &b| positions[b][2].total_cmp(&positions[a][2]).then(a.cmp(&b)));
    order.truncate(added);
    order.sort_unstable();
    order
}

#[cfg(test)]
mod tests {
    use super::poured_grains;

    #[test]
    fn the_poured_batch_is_found_wherever_a_sort_put_it() {
        // A bed of five grains below 0.1 m and a batch of three above it, shuffled.
        let positions = [
            [0.0, 0.0, 0.02],
            [0.0, 0.0, 0.31],
            [0.0, 0.0, 0.05],
            [0.0, 0.0, 0.30],
            [0.0, 0.0, 0.01],
            [0.0, 0.0, 0.08],
            [0.0, 0.0, 0.32],
            [0.0, 0.0, 0.07],
        ];
        assert_eq!(poured_grains(&positions, 3), vec![1, 3, 6]);
        assert!(poured_grains(&positions, 0).is_empty());
    }
}
