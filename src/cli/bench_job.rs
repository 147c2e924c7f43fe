//! `kphi bench --job PHASE`: the throughput of one phase of a real job, for the side-by-side
//! comparison with LIGGGHTS (`benches/liggghts_job.sh`). A preset's job (default `reduced`, with
//! `relative-cdt` rolling as LIGGGHTS has it) is run once through its own state machine — pour,
//! settle, penetrate — and three states are cached under `target/kphi-bench/job-<preset>/`: the
//! pour half done (by grain count), the settling 2 000 steps in, and the intruder at h̃ = h/R ≈ 1.
//! A window then resumes one state and runs the job's own loop (batch insertion, settle checks,
//! FDR bins, guards) for the given steps. `--export-lammps DIR` writes the state as a LIGGGHTS
//! data file with a sidecar of the scene's numbers, so both codes start from the same grains.

use crate::dem::params::RollingModel;
use crate::dem::penetration::{Phase, RunControl, RunStatus, SceneRun};
use crate::dem::scene::{preset, SceneDescription};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize};
use std::time::Instant;

/// Settle steps before the settling state is taken.
const SETTLE_STATE_STEPS: u64 = 2000;
/// h̃ = h/R of the penetration state.
const PENETRATION_STATE_DEPTH: f64 = 1.0;
/// Steps between the checks of the state-building run.
const BUILD_CHUNK: u64 = 200;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum JobPhase {
    Pour,
    Settle,
    Penetrate,
    /// The whole job from nothing to its end, timed once (`super::bench_whole_job`).
    Whole,
    /// Every grain of the preset at once on its pour lattice, stepped as it compacts
    /// (`super::bench_lattice`; for scenes too large to prepare here, e.g. `paper-fig2`).
    Lattice,
}

impl JobPhase {
    fn name(self) -> &'static str {
        match self {
            JobPhase::Pour => "pour",
            JobPhase::Settle => "settle",
            JobPhase::Penetrate => "penetrate",
            JobPhase::Whole => "whole",
            JobPhase::Lattice => "lattice",
        }
    }
}

/// The benchmarked scene: the preset with LIGGGHTS' rolling model.
pub fn bench_scene(preset_name: &str) -> anyhow::Result<SceneDescription> {
    let mut scene = preset(preset_name)
        .ok_or_else(|| anyhow::anyhow!("unknown preset `{preset_name}` for --job"))?;
    scene.rolling_model = RollingModel::RelativeCdt;
    Ok(scene)
}

fn state_dir(preset_name: &str) -> PathBuf {
    PathBuf::from("target/kphi-bench").join(format!("job-{preset_name}"))
}

fn state_path(preset_name: &str, phase: JobPhase) -> PathBuf {
    state_dir(preset_name).join(format!("{}.state", phase.name()))
}

/// h = the intruder bottom's depth below the bed surface.
fn penetration_reached(run: &SceneRun) -> bool {
    let Some(bed) = &run.bed else { return false };
    let immersion = bed.immersion * run.scene.grain_diameter;
    (immersion + run.depth()) / run.scene.intruder_radius() >= PENETRATION_STATE_DEPTH
}

/// Runs the job once, writing the three states as it passes them (skipped if all exist).
fn build_states(preset_name: &str, threads: usize) -> anyhow::Result<()> {
    let phases = [JobPhase::Pour, JobPhase::Settle, JobPhase::Penetrate];
    if phases.iter().all(|p| state_path(preset_name, *p).exists()) {
        return Ok(());
    }
    std::fs::create_dir_all(state_dir(preset_name))?;
    // The cache is relative to the working directory: say so before minutes of stepping.
    eprintln!(
        "bench states of `{preset_name}` not found under {}: building them (the job run to h/R = {PENETRATION_STATE_DEPTH}; minutes)",
        state_dir(preset_name).display()
    );
    let started = Instant::now();
    let mut run = SceneRun::new(bench_scene(preset_name)?);
    run.sim.set_threads(threads);
    let cancel = AtomicBool::new(false);
    let thread_count = AtomicUsize::new(threads);
    let mut progress = |_: &crate::dem::penetration::Progress| {};
    let mut settle_started_at = None;
    let mut pending: Vec<JobPhase> = phases.to_vec();
    while !pending.is_empty() {
        let mut control = RunControl::new(&cancel, &thread_count, &mut progress);
        control.stop_after_steps = Some(BUILD_CHUNK);
        match run.run(&mut control) {
            Ok(RunStatus::Interrupted) => {}
            Ok(_) => anyhow::bail!("the {preset_name} job ended before its bench states"),
            Err(e) => anyhow::bail!("building the bench states of {preset_name}: {e}"),
        }
        if run.phase == Phase::Settle && settle_started_at.is_none() {
            settle_started_at = Some(run.sim.step_count());
        }
        let due = match pending[0] {
            JobPhase::Pour => {
                run.phase == Phase::Pour && 2 * run.sim.grain_count() >= run.grains_target()
            }
            JobPhase::Settle => settle_started_at.is_some_and(|s| {
                run.phase == Phase::Settle && run.sim.step_count() >= s + SETTLE_STATE_STEPS
            }),
            JobPhase::Penetrate => run.phase == Phase::Penetrate && penetration_reached(&run),
            JobPhase::Whole | JobPhase::Lattice => {
                unreachable!("the whole job and the lattice have no cached state")
            }
        };
        if due {
            let phase = pending.remove(0);
            run.save(&state_path(preset_name, phase))?;
            eprintln!(
                "bench state `{}` written at step {} ({} grains, {:.0} s so far)",
                phase.name(),
                run.sim.step_count(),
                run.sim.grain_count(),
                started.elapsed().as_secs_f64()
            );
        }
    }
    Ok(())
}

/// Writes the state's grains as a LIGGGHTS `atom_style granular` data file `<phase>.data` and
/// its scene as `<phase>.vars` (`name value` lines for LIGGGHTS' `-var`).
fn export_lammps(run: &SceneRun, phase: JobPhase, dir: &Path) -> anyhow::Result<()> {
    use std::fmt::Write;
    std::fs::create_dir_all(dir)?;
    let scene = &run.scene;
    let p = run.sim.particles();
    let n = p.len();
    let half = 0.5 * scene.container_diameter + scene.grain_diameter;
    let mut out = String::new();
    writeln!(out, "kphi bench --job {}: {n} grains\n", phase.name())?;
    writeln!(out, "{n} atoms\n2 atom types\n")?;
    writeln!(
        out,
        "{} {} xlo xhi\n{} {} ylo yhi",
        -half, half, -half, half
    )?;
    writeln!(
        out,
        "{} {} zlo zhi\n",
        -scene.grain_diameter,
        scene.container_height + 0.1
    )?;
    super::bench::write_lammps_grains(&mut out, p, scene.material.density)?;
    std::fs::write(dir.join(format!("{}.data", phase.name())), out)?;
    let intruder = run.sim.intruder();
    let text = lammps_vars(
        scene,
        n,
        intruder.map(|b| b.bottom_centre[2]),
        phase == JobPhase::Penetrate,
    );
    std::fs::write(dir.join(format!("{}.vars", phase.name())), text)?;
    Ok(())
}

/// The scene's numbers as `name value` lines for LIGGGHTS' `-var` (benches/liggghts/*): grains,
/// step, container, materials, kphi's skin, and the intruder (its bottom's height when present,
/// its speed when `moving`).
pub(super) fn lammps_vars(
    scene: &SceneDescription,
    grains: usize,
    intruder_z: Option<f64>,
    moving: bool,
) -> String {
    let material = &scene.material;
    let youngs = 2.0 * material.shear_modulus * (1.0 + material.poisson_ratio);
    let vars = [
        ("grains", grains.to_string()),
        ("dt", format!("{:e}", scene.dt())),
        (
            "container_radius",
            format!("{:e}", 0.5 * scene.container_diameter),
        ),
        ("youngs", format!("{youngs:e}")),
        ("poisson", format!("{}", material.poisson_ratio)),
        ("restitution", format!("{}", material.restitution)),
        ("mu_gg", format!("{}", scene.friction_grain_grain)),
        ("mu_gw", format!("{}", scene.friction_grain_wall)),
        ("mur", format!("{}", scene.rolling_friction)),
        (
            "kphi_skin",
            format!("{:e}", scene.skin_fraction * scene.grain_diameter),
        ),
        (
            "intruder",
            if intruder_z.is_some() { "1" } else { "0" }.into(),
        ),
        ("intruder_z", format!("{:e}", intruder_z.unwrap_or(0.0))),
        ("intruder_radius", format!("{:e}", scene.intruder_radius())),
        ("intruder_length", format!("{:e}", scene.intruder_length)),
        (
            "intruder_speed",
            format!("{:e}", if moving { scene.intruder_speed } else { 0.0 }),
        ),
    ];
    vars.iter().map(|(k, v)| format!("{k} {v}\n")).collect()
}

/// What one window measured.
pub struct WindowRate {
    pub grains: usize,
    pub steps: u64,
    pub seconds: f64,
    pub particle_steps_per_s: f64,
    /// The kernel's sections over the window; the rest of `seconds` is the job's own loop.
    pub sections: crate::dem::simulation::SectionSeconds,
    pub neighbour_rebuilds: u64,
    /// Field frames taken on the job's schedule (with `--field-frames`) and their seconds,
    /// which are inside `seconds`.
    pub field_frames: usize,
    pub field_frame_seconds: f64,
}

/// Resumes the cached `phase` state and runs `steps` steps of the job's own loop; with
/// `field_frames`, the penetration takes the job's default field frames on their schedule.
pub fn time_window(
    preset_name: &str,
    phase: JobPhase,
    steps: u64,
    threads: usize,
    export: Option<&Path>,
    field_frames: bool,
) -> anyhow::Result<WindowRate> {
    build_states(preset_name, threads.max(2))?;
    let path = state_path(preset_name, phase);
    let mut run = SceneRun::load(&path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    if let Some(dir) = export {
        export_lammps(&run, phase, dir)?;
    }
    run.sim.set_threads(threads);
    let cancel = AtomicBool::new(false);
    let thread_count = AtomicUsize::new(threads);
    let mut progress = |_: &crate::dem::penetration::Progress| {};
    let mut control = RunControl::new(&cancel, &thread_count, &mut progress);
    control.stop_after_steps = Some(steps);
    // The state was built without frames: the schedule resumes at the depths still ahead.
    let scene = run.scene.clone();
    let depth_now = run.depth();
    let frame_seconds = std::cell::Cell::new(0.0);
    let frames_taken = std::cell::Cell::new(0usize);
    let mut sample = |sim: &crate::dem::Simulation, depth: f64| {
        let started = Instant::now();
        let frame = crate::pipeline::record_field_frame(sim, &scene, depth, false).encode();
        frame_seconds.set(frame_seconds.get() + started.elapsed().as_secs_f64());
        frames_taken.set(frames_taken.get() + 1);
        frame
    };
    if field_frames {
        if phase != JobPhase::Penetrate {
            anyhow::bail!("--field-frames applies to --job penetrate only");
        }
        control.field_sampler = Some(crate::dem::penetration::FieldSampler {
            depths: crate::pipeline::field_depths(&scene)
                .into_iter()
                .filter(|h| *h > depth_now)
                .collect(),
            sample: &mut sample,
        });
    }
    let grains = run.sim.grain_count();
    let particle_steps_before = run.particle_steps();
    let step_before = run.sim.step_count();
    let sections_before = run.sim.section_seconds();
    let builds_before = run.sim.neighbours().builds;
    let started = Instant::now();
    match run.run(&mut control) {
        Ok(RunStatus::Interrupted) => {}
        Ok(_) => anyhow::bail!(
            "the {} window ran past the end of its phase's job",
            phase.name()
        ),
        Err(e) => anyhow::bail!("the {} window: {e}", phase.name()),
    }
    let seconds = started.elapsed().as_secs_f64();
    let sections = run.sim.section_seconds().since(&sections_before);
    let stepped = run.sim.step_count() - step_before;
    let particle_steps = run.particle_steps() - particle_steps_before;
    if run.phase.name() != phase.name() {
        anyhow::bail!(
            "the {} window ended in phase {}: shorten --steps",
            phase.name(),
            run.phase.name()
        );
    }
    Ok(WindowRate {
        grains,
        steps: stepped,
        seconds,
        particle_steps_per_s: particle_steps as f64 / seconds,
        sections,
        neighbour_rebuilds: run.sim.neighbours().builds - builds_before,
        field_frames: frames_taken.get(),
        field_frame_seconds: frame_seconds.get(),
    })
}

/// `kphi bench --job PHASE`: prints the window's figures, `particle_steps_per_s=<value>` last.
pub fn run(
    preset_name: &str,
    phase: JobPhase,
    steps: u64,
    threads: usize,
    export: Option<&Path>,
    field_frames: bool,
) -> anyhow::Result<i32> {
    if preset(preset_name).is_none() {
        eprintln!(
            "error: --preset `{preset_name}` is not a preset (allowed: {})",
            crate::dem::scene::PRESET_NAMES.join(", ")
        );
        return Ok(2);
    }
    if phase == JobPhase::Whole {
        return super::bench_whole_job::run(preset_name, threads, export);
    }
    if phase == JobPhase::Lattice {
        if export.is_some() {
            eprintln!("error: --export-lammps does not apply to --job lattice");
            return Ok(2);
        }
        return super::bench_lattice::run(preset_name, steps, threads);
    }
    if field_frames && phase != JobPhase::Penetrate {
        eprintln!("error: --field-frames applies to --job penetrate only");
        return Ok(2);
    }
    let rate = time_window(preset_name, phase, steps, threads, export, field_frames)?;
    println!(
        "bench --job {}: preset {preset_name} (relative-cdt rolling), {} grains, {} steps, {threads} thread(s)",
        phase.name(),
        rate.grains,
        rate.steps
    );
    if let Some(dir) = export {
        println!(
            "state written to {}/{}.data and .vars",
            dir.display(),
            phase.name()
        );
    }
    println!("wall_seconds={:.3}", rate.seconds);
    println!(
        "sections: {}",
        super::bench::section_shares(&rate.sections, rate.seconds)
    );
    println!("neighbour_rebuilds={}", rate.neighbour_rebuilds);
    if field_frames {
        let stepping = rate.seconds - rate.field_frame_seconds;
        println!(
            "field_frames={} in {:.3} s ({:.3} s a frame): {:.1} % of the stepping's {:.3} s",
            rate.field_frames,
            rate.field_frame_seconds,
            rate.field_frame_seconds / rate.field_frames.max(1) as f64,
            100.0 * rate.field_frame_seconds / stepping,
            stepping
        );
    }
    println!("particle_steps_per_s={:.0}", rate.particle_steps_per_s);
    Ok(0)
}
