//! Bed-scale kernel checks: weight balance, determinism across thread counts, bitwise restart
//! from a checkpoint in a new process, stability at MAX_DT_FRACTION, neighbour-list
//! completeness and energy conservation of an elastic gas.

mod common;
use common::*;
use kphi::dem::penetration::{Phase, RunControl, RunStatus, SceneRun};
use kphi::dem::scene::preset;
use kphi::dem::timestep::{rayleigh_time, MAX_DT_FRACTION};
use kphi::dem::*;
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize};
use std::sync::OnceLock;

fn advance(
    run: &mut SceneRun,
    steps: u64,
    threads: usize,
    checkpoint: Option<&Path>,
) -> Option<Box<kphi::dem::penetration::JobResult>> {
    let cancel = AtomicBool::new(false);
    let threads = AtomicUsize::new(threads);
    let mut progress = |_: &kphi::dem::penetration::Progress| {};
    let mut control = RunControl {
        checkpoint: checkpoint.map(|p| (p, std::time::Duration::from_secs(3600))),
        stop_after_steps: Some(steps),
        ..RunControl::new(&cancel, &threads, &mut progress)
    };
    match run.run(&mut control).expect("run") {
        RunStatus::Finished(r) => Some(r),
        RunStatus::Interrupted | RunStatus::BedReady(_) => None,
    }
}

/// The smoke bed, poured and settled once per test binary, as a checkpoint file.
fn prepared_smoke_bed() -> PathBuf {
    static BED: OnceLock<PathBuf> = OnceLock::new();
    BED.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("kphi-test-bed-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("smoke-bed.ckpt");
        let mut run = SceneRun::new(preset("smoke").unwrap());
        while run.phase != Phase::Penetrate {
            assert!(advance(&mut run, 500, 2, None).is_none());
        }
        run.save(&path).unwrap();
        path
    })
    .clone()
}

/// The kernel state and the energy books (open during penetration), bit for bit.
fn state_bytes(sim: &Simulation) -> Vec<u8> {
    let account = sim
        .energy_account()
        .expect("the penetration keeps energy books");
    assert!(account.start.is_some());
    let mut bytes = sim.encode_state();
    bytes.extend_from_slice(&kphi::dem::checkpoint::encode(account));
    bytes
}

#[test]
fn settled_bed_is_carried_by_floor_wall_and_intruder() {
    let mut run = SceneRun::load(&prepared_smoke_bed()).unwrap();
    let bed = run.bed.clone().unwrap();
    assert!(bed.settle_converged, "settling must reach KE < 1e-7 KE_ref");
    let psi = bed.measurement.psi_core;
    assert!(
        (0.55..=0.64).contains(&psi),
        "ψ_core {psi} outside 0.55–0.64"
    );
    // The grain count is adjusted until the surface is 2–3 d above the intruder bottom.
    assert!(
        (2.0..=3.0).contains(&bed.immersion),
        "immersion {} d",
        bed.immersion
    );
    let sim = &mut run.sim;
    sim.intruder_mut().unwrap().velocity = [0.0; 3];
    sim.set_intruder_motion(None);
    let weight = sim.particles().total_mass() * 9.81;
    let steps = 2000;
    let mut vertical = 0.0;
    for _ in 0..steps {
        sim.step().unwrap();
        let walls = sim.wall_force_totals();
        vertical += walls[0][2] + walls[1][2] - sim.intruder_load().total_force[2];
    }
    let mean = vertical / steps as f64;
    assert!(
        relative_error(mean, weight) < 1e-3,
        "boundaries carry {mean} N of {weight} N"
    );
    // The fixed intruder presses on the grains jammed under it while the bed compacts, so the
    // floor carries more than the weight; the balance holds only with every boundary counted.
}

#[test]
fn penetration_is_bitwise_identical_for_1_2_and_4_threads() {
    let mut states = Vec::new();
    for threads in [1, 2, 4] {
        let mut run = SceneRun::load(&prepared_smoke_bed()).unwrap();
        // Exercise the spatial re-sorting too: it runs on every 20th rebuild, so start the
        // counter on a multiple of 20.
        run.sim.numerics_mut().spatial_sort_min_grains = 0;
        run.sim
            .set_neighbour_builds(run.sim.neighbours().builds.div_ceil(20) * 20);
        let sorts = run.sim.diagnostics().spatial_sorts;
        let builds = run.sim.neighbours().builds;
        let mut sliding = 0;
        let mut rim = 0;
        for _ in 0..8 {
            advance(&mut run, 100, threads, None);
            sliding += run.sim.diagnostics().sliding_last_step;
            rim += run.sim.intruder_load().contacts_per_part[2];
        }
        assert!(
            run.sim.neighbours().builds - builds >= 2,
            "need ≥ 2 rebuilds, got {}",
            run.sim.neighbours().builds - builds
        );
        assert!(
            sliding > 0 && rim > 0,
            "sliding {sliding}, rim contacts {rim}"
        );
        assert!(
            run.sim.diagnostics().spatial_sorts > sorts,
            "the grains were never re-sorted"
        );
        states.push((state_bytes(&run.sim), run.fdr.clone()));
    }
    assert!(states[0] == states[1], "1 vs 2 threads differ");
    assert!(states[0] == states[2], "1 vs 4 threads differ");
}

const CHILD_ENV: &str = "KPHI_TEST_CHECKPOINT_CHILD";
const CONTINUE_STEPS: u64 = 1500;

/// The second half of `restart_from_checkpoint_in_a_new_process_is_bitwise_identical`: runs only
/// when that test spawns this binary with the checkpoint path in the environment.
#[test]
fn checkpoint_child_process() {
    let Ok(path) = std::env::var(CHILD_ENV) else {
        return;
    };
    let mut run = SceneRun::load(Path::new(&path)).unwrap();
    advance(&mut run, CONTINUE_STEPS, 2, None);
    let mut out = state_bytes(&run.sim);
    for s in &run.fdr {
        out.extend_from_slice(&s.force.to_bits().to_le_bytes());
        out.extend_from_slice(&s.depth.to_bits().to_le_bytes());
    }
    std::fs::write(format!("{path}.child"), out).unwrap();
}

#[test]
fn restart_from_checkpoint_in_a_new_process_is_bitwise_identical() {
    let mut run = SceneRun::load(&prepared_smoke_bed()).unwrap();
    run.sim.numerics_mut().spatial_sort_min_grains = 0;
    // Stop at a step that is not a rebuild step, mid FDR bin, with sliding contacts.
    advance(&mut run, 337, 1, None);
    let mut builds = run.sim.neighbours().builds;
    loop {
        advance(&mut run, 1, 1, None);
        let rebuilt = run.sim.neighbours().builds != builds;
        builds = run.sim.neighbours().builds;
        if !rebuilt && run.sim.diagnostics().sliding_last_step > 0 {
            break;
        }
    }
    let dir = std::env::temp_dir().join(format!("kphi-test-restart-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("mid.ckpt");
    run.save(&path).unwrap();
    let builds_at_stop = run.sim.neighbours().builds;
    advance(&mut run, CONTINUE_STEPS, 2, None);
    assert!(
        run.sim.neighbours().builds - builds_at_stop >= 2,
        "need ≥ 2 rebuilds after the restart point"
    );
    let mut expected = state_bytes(&run.sim);
    for s in &run.fdr {
        expected.extend_from_slice(&s.force.to_bits().to_le_bytes());
        expected.extend_from_slice(&s.depth.to_bits().to_le_bytes());
    }
    let status = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "checkpoint_child_process", "--test-threads", "1"])
        .env(CHILD_ENV, &path)
        .status()
        .unwrap();
    assert!(status.success());
    let child = std::fs::read(format!("{}.child", path.display())).unwrap();
    assert!(
        child == expected,
        "restarted run differs from the uninterrupted one"
    );
}

#[test]
fn loaded_bed_is_stable_at_the_largest_accepted_step() {
    let mut scene = preset("smoke").unwrap();
    scene.dt_fraction = MAX_DT_FRACTION;
    scene.target_depth = 0.006;
    let mut run = SceneRun::new(scene);
    let mut result = None;
    for _ in 0..200 {
        if let Some(r) = advance(&mut run, 2000, 2, None) {
            result = Some(r);
            break;
        }
    }
    let result = result.expect("finished");
    assert!(
        result.max_overlap_fraction < 0.3,
        "overlap {}",
        result.max_overlap_fraction
    );
    assert!(result.fdr.iter().all(|s| s.force.is_finite()));
    assert!(
        result.max_stiffness_number < 2.0,
        "stiffness number {}",
        result.max_stiffness_number
    );
}

#[test]
fn neighbour_list_holds_every_contact_and_matches_brute_force_after_rebuilds() {
    let mat = material(1.0e6, 0.5);
    let r = 0.5e-3;
    let dt = 0.2 * rayleigh_time(r, 2500.0, 1.0e6, 0.3);
    let skin = 0.2 * r;
    let mut sim = simulation(contact(mat, 0.5, 0.01), dt, [0.0, 0.0, -9.81], skin);
    sim.add_wall(floor());
    sim.add_wall(Wall {
        shape: WallShape::CylinderInner {
            axis_xy: [0.0, 0.0],
            radius: 6e-3,
        },
        material: WallMaterial::Container,
        velocity: [0.0; 3],
    });
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut placed = 0;
    'outer: for layer in 0..20 {
        for ix in -4i32..=4 {
            for iy in -4i32..=4 {
                let (x, y) = (ix as f64 * 1.15e-3, iy as f64 * 1.15e-3);
                if (x * x + y * y).sqrt() < 5.3e-3 {
                    let radius = r * rng.gen_range(0.8..1.0);
                    sim.add_sphere(
                        [x, y, 0.6e-3 + layer as f64 * 1.15e-3],
                        [rng.gen_range(-0.05..0.05), rng.gen_range(-0.05..0.05), 0.0],
                        radius,
                    );
                    placed += 1;
                    if placed == 600 {
                        break 'outer;
                    }
                }
            }
        }
    }
    let mut builds = 0;
    let mut rebuilds_checked = 0;
    for _ in 0..3000 {
        sim.step().unwrap();
        let p = sim.particles();
        let listed: std::collections::HashSet<(u32, u32)> = sim
            .neighbours()
            .pair_first
            .iter()
            .zip(&sim.neighbours().pair_second)
            .map(|(&a, &b)| (a, b))
            .collect();
        let rebuilt = sim.neighbours().builds != builds;
        builds = sim.neighbours().builds;
        for i in 0..p.len() {
            for j in i + 1..p.len() {
                let d =
                    kphi::dem::vec3::norm(kphi::dem::vec3::sub(p.position()[i], p.position()[j]));
                if d < p.radius()[i] + p.radius()[j] {
                    assert!(
                        listed.contains(&(i as u32, j as u32)),
                        "contact {i}-{j} missing from the list"
                    );
                }
                if rebuilt {
                    let within = d < p.radius()[i] + p.radius()[j] + skin;
                    assert_eq!(
                        within,
                        listed.contains(&(i as u32, j as u32)),
                        "pair {i}-{j} after rebuild"
                    );
                }
            }
        }
        rebuilds_checked += rebuilt as u32;
    }
    assert!(
        rebuilds_checked >= 5,
        "only {rebuilds_checked} rebuilds exercised"
    );
}

/// Kinetic + Hertz elastic energy of a frictionless elastic gas in a closed box.
fn energy_drift(dt_fraction: f64) -> (f64, u64) {
    let r = 0.5e-3;
    let mat = material(1.0e6, 1.0);
    let dt = dt_fraction * rayleigh_time(r, 2500.0, 1.0e6, 0.3);
    let mut sim = simulation(contact(mat, 0.0, 0.0), dt, [0.0; 3], 0.2 * r);
    let n = 200;
    let volume = n as f64 * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3) / 0.3;
    let side = volume.cbrt();
    for (point, normal) in [
        ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
        ([side, 0.0, 0.0], [-1.0, 0.0, 0.0]),
        ([0.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
        ([0.0, side, 0.0], [0.0, -1.0, 0.0]),
        ([0.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
        ([0.0, 0.0, side], [0.0, 0.0, -1.0]),
    ] {
        sim.add_wall(Wall::plane(point, normal, WallMaterial::Container));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let per_side = 6;
    let spacing = side / per_side as f64;
    let mut velocities = Vec::new();
    'fill: for ix in 0..per_side {
        for iy in 0..per_side {
            for iz in 0..per_side {
                if velocities.len() == n {
                    break 'fill;
                }
                let v = [
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                ];
                velocities.push(v);
                sim.add_sphere(
                    [
                        (ix as f64 + 0.5) * spacing,
                        (iy as f64 + 0.5) * spacing,
                        (iz as f64 + 0.5) * spacing,
                    ],
                    v,
                    r,
                );
            }
        }
    }
    let rms = (velocities
        .iter()
        .map(|v| kphi::dem::vec3::norm2(*v))
        .sum::<f64>()
        / n as f64)
        .sqrt();
    for (i, v) in velocities.iter().enumerate() {
        sim.set_velocity(i, kphi::dem::vec3::scale(*v, 0.1 / rms));
    }
    let energy = |s: &Simulation| s.particles().kinetic_energy() + s.elastic_energy();
    sim.step().unwrap();
    let e0 = energy(&sim);
    let mut touching: Vec<(usize, usize)> = Vec::new();
    let mut collisions = 0u64;
    let mut worst = 0.0f64;
    while collisions < 10_000 {
        sim.step().unwrap();
        let mut now: Vec<(usize, usize)> = sim.pair_contacts().map(|(i, j, _, _)| (i, j)).collect();
        now.sort_unstable();
        collisions += now
            .iter()
            .filter(|c| touching.binary_search(c).is_err())
            .count() as u64;
        touching = now;
        if sim.step_count().is_multiple_of(10) {
            worst = worst.max(((energy(&sim) - e0) / e0).abs());
        }
    }
    (worst, sim.step_count())
}

#[test]
fn elastic_gas_conserves_energy_to_second_order() {
    let (coarse, _) = energy_drift(0.2);
    let (half, _) = energy_drift(0.1);
    let (fine, _) = energy_drift(0.05);
    println!("max |ΔE/E| over 10⁴ collisions: {coarse:.2e} at 0.2 T_R, {half:.2e} at 0.1 T_R, {fine:.2e} at 0.05 T_R");
    assert!(coarse < 3e-3, "0.2 T_R: {coarse}");
    assert!(fine < 2e-4, "0.05 T_R: {fine}");
    assert!(half < coarse / 2.0, "halving dt: {coarse} → {half}");
}

/// The force passes index without bounds checks once `check_indices` has passed for a list:
/// a list that points past its particles or pairs must be refused, not stepped.
#[test]
fn check_indices_refuses_a_list_pointing_past_its_particles_or_pairs() {
    let mat = material(1.0e6, 0.5);
    let r = 0.5e-3;
    let dt = 0.2 * rayleigh_time(r, 2500.0, 1.0e6, 0.3);
    let mut sim = simulation(contact(mat, 0.5, 0.01), dt, [0.0, 0.0, -9.81], 0.2 * r);
    sim.add_wall(floor());
    for k in 0..40 {
        let (x, y, z) = ((k % 4) as f64, ((k / 4) % 4) as f64, (k / 16) as f64);
        sim.add_sphere(
            [x * 1.05e-3, y * 1.05e-3, 0.6e-3 + z * 0.98e-3],
            [0.0; 3],
            r,
        );
    }
    sim.step().unwrap();
    let n = sim.particles().len();
    let list = sim.neighbours().clone();
    assert!(list.len() > 10, "only {} pairs listed", list.len());
    list.check_indices(n);
    let refused = |corrupt: &dyn Fn(&mut kphi::dem::neighbours::NeighbourList)| {
        let mut bad = list.clone();
        corrupt(&mut bad);
        std::panic::catch_unwind(|| bad.check_indices(n)).is_err()
    };
    assert!(
        refused(&|l| l.pair_second[0] = n as u32),
        "member past the particles"
    );
    assert!(
        refused(&|l| l.pair_first[3] = u32::MAX),
        "first member past the particles"
    );
    assert!(
        refused(&|l| l.transposed_pairs[1] = l.len() as u32),
        "slot past the pairs"
    );
    assert!(refused(&|l| l.row_start[n] += 1), "rows past the pairs");
    assert!(
        refused(&|l| l.transposed_start.pop().map(|_| ()).unwrap()),
        "short index"
    );
    assert!(
        refused(&|l| l.history.truncate(2)),
        "history shorter than the pairs"
    );
    assert!(!refused(&|_| {}), "the list as built");
}
