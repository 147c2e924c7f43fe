//! `kphi bench`: kernel throughput on a settled bed in the cylinder, with the materials of the
//! LIGGGHTS comparison (d = 3 mm, ρ = 2500 kg/m³, G = 1 MPa, ν = 0.3, e = 0.8, μ = 0.5,
//! μ_r = 0.01, dt = 5e-5 s, skin 1.5 mm in LIGGGHTS; here 0.15 d = 0.45 mm, kphi's default).
//! The settled bed is cached as a checkpoint under `target/kphi-bench/`, so only the first run
//! of a size pays for settling. The last line is `particle_steps_per_s=<value>`.

use crate::dem::checkpoint;
use crate::dem::rigid_body::Quaternion;
use crate::dem::shapes::GrainShape;
use crate::dem::{
    ContactParams, GrainMaterial, NumericsParams, RollingModel, Simulation, SurfaceFriction, Wall,
};
use rand::{Rng, SeedableRng};
use std::path::PathBuf;
use std::time::Instant;

pub const BENCH_DIAMETER: f64 = 3.0e-3;
pub const BENCH_DT: f64 = 5.0e-5;

fn contact(rolling: RollingModel) -> ContactParams {
    ContactParams {
        material: GrainMaterial {
            density: 2500.0,
            shear_modulus: 1.0e6,
            poisson_ratio: 0.3,
            restitution: 0.8,
        },
        grain_grain: SurfaceFriction {
            sliding: 0.5,
            rolling: 0.01,
        },
        grain_intruder: SurfaceFriction {
            sliding: 0.3,
            rolling: 0.01,
        },
        grain_wall: SurfaceFriction {
            sliding: 0.3,
            rolling: 0.01,
        },
        rolling_model: rolling,
    }
}

/// Container diameter for `grains` at H = 2D/3 and ψ ≈ 0.6 (the `reduced` aspect).
pub fn bench_container_diameter(grains: usize) -> f64 {
    let v = std::f64::consts::PI / 6.0 * BENCH_DIAMETER.powi(3);
    (grains as f64 * v / (0.6 * std::f64::consts::PI / 4.0 * 2.0 / 3.0)).cbrt()
}

/// The bench's floor and cylinder of `diameter`, with its materials and numerics, empty.
pub(super) fn bench_container(diameter: f64) -> Simulation {
    let numerics = NumericsParams {
        dt: BENCH_DT,
        skin: 0.15 * BENCH_DIAMETER,
        gravity: [0.0, 0.0, -9.81],
        max_overlap_fraction: crate::dem::params::DEFAULT_MAX_OVERLAP_FRACTION,
        max_speed: 50.0,
        spatial_sort_min_grains: crate::dem::params::DEFAULT_SPATIAL_SORT_MIN_GRAINS,
    };
    let mut sim = Simulation::new(contact(RollingModel::OwnSpin), numerics);
    for wall in Wall::cylindrical_container(0.5 * diameter) {
        sim.add_wall(wall);
    }
    sim
}

/// Builds (or loads from the cache) a settled bed of `grains` spheres — for clumps, of
/// `grains` member spheres (grains / members clumps) in the container of the same sphere count.
/// With `polydisperse`, sphere diameters are Gaussian (sd 0.1 d, cut at ±2σ), which takes the
/// kernel off its uniform-grain fast path. Sphere beds above `bench_tiled::TILE_ABOVE` grains
/// are tiled from the settled 10⁵ bed instead of settled from a lattice (see `bench_tiled.rs`).
pub fn settled_bed(
    grains: usize,
    rolling: RollingModel,
    shape: GrainShape,
    polydisperse: bool,
) -> anyhow::Result<(Simulation, bool)> {
    let cache = PathBuf::from("target/kphi-bench").join(match (shape, polydisperse) {
        (GrainShape::Sphere, false) => format!("bed-{grains}.ckpt"),
        (GrainShape::Sphere, true) => format!("bed-{grains}-poly.ckpt"),
        (other, _) => format!("bed-{grains}-{}.ckpt", other.name()),
    });
    if let Ok((_, payload, format)) = checkpoint::read_file(&cache, crate::dem::MODEL_VERSION) {
        // A cache from an older build that no longer parses is simply rebuilt.
        if let Ok(mut sim) = Simulation::load_payload(&payload, format) {
            sim.contact_mut().rolling_model = rolling;
            return Ok((sim, true));
        }
    }
    let mut sim = if shape == GrainShape::Sphere
        && !polydisperse
        && grains > super::bench_tiled::TILE_ABOVE
    {
        super::bench_tiled::tiled_bed(grains, rolling)?
    } else {
        settle_from_lattice(grains, shape, polydisperse)?
    };
    checkpoint::write_file(
        &cache,
        "bench-bed",
        crate::dem::MODEL_VERSION,
        &sim.encode_state(),
    )?;
    sim.contact_mut().rolling_model = rolling;
    Ok((sim, false))
}

/// Grains on a jittered lattice in the bench container, settled under gravity (own-spin
/// rolling).
fn settle_from_lattice(
    grains: usize,
    shape: GrainShape,
    polydisperse: bool,
) -> anyhow::Result<Simulation> {
    let sizes = crate::dem::size_distribution::SizeDistribution::TruncatedGaussian {
        mean: BENCH_DIAMETER,
        sd: 0.1 * BENCH_DIAMETER,
        min: 0.8 * BENCH_DIAMETER,
        max: 1.2 * BENCH_DIAMETER,
    };
    let d = BENCH_DIAMETER;
    let diameter = bench_container_diameter(grains);
    let mut sim = bench_container(diameter);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let extent = shape.aspect_ratio() * if polydisperse { 1.2 * d } else { d };
    let members = shape.member_offsets(1.0).len();
    let spacing = 1.1 * extent;
    let reach = 0.5 * diameter - 0.1 * d - 0.5 * extent;
    let across = (reach / spacing) as i64;
    let mut layer = 0;
    while sim.particles().len() + members <= grains {
        for iy in -across..=across {
            for ix in -across..=across {
                let x = ix as f64 * spacing + rng.gen_range(-0.04..0.04) * d;
                let y = iy as f64 * spacing + rng.gen_range(-0.04..0.04) * d;
                if (x * x + y * y).sqrt() <= reach && sim.particles().len() + members <= grains {
                    let z = 0.1 * d + 0.5 * extent + layer as f64 * spacing;
                    match shape {
                        GrainShape::Sphere => {
                            let diameter = if polydisperse {
                                sizes.sample(&mut rng)
                            } else {
                                d
                            };
                            sim.add_sphere([x, y, z], [0.0; 3], 0.5 * diameter);
                        }
                        shape => {
                            let axis = [
                                rng.gen_range(-1.0..1.0),
                                rng.gen_range(-1.0..1.0),
                                rng.gen_range(-1.0..1.0),
                            ];
                            let q = Quaternion::from_axis_angle(
                                axis,
                                rng.gen_range(0.0..std::f64::consts::PI),
                            );
                            sim.add_clump([x, y, z], q, shape, 0.5 * d);
                        }
                    }
                }
            }
        }
        layer += 1;
    }
    // Settle: at least 0.3 s, then until the kinetic energy is 1e-6 of its peak (cap 1.5 s).
    let mut peak = 0.0f64;
    for step in 0..(1.5 / BENCH_DT) as u64 {
        sim.step()
            .map_err(|e| anyhow::anyhow!("settling the bench bed: {e}"))?;
        if step % 100 == 0 {
            let k = sim.kinetic_energy();
            peak = peak.max(k);
            if step as f64 * BENCH_DT > 0.3 && k < 1e-6 * peak {
                break;
            }
        }
    }
    Ok(sim)
}

/// Writes the bed as a LAMMPS/LIGGGHTS `atom_style granular` data file (positions, velocities).
fn export_lammps(sim: &Simulation, path: &std::path::Path) -> anyhow::Result<()> {
    use std::fmt::Write;
    let diameter = bench_container_diameter(sim.particles().len());
    let top = sim
        .particles()
        .position()
        .iter()
        .map(|p| p[2])
        .fold(0.0, f64::max)
        + 10.0 * BENCH_DIAMETER;
    let mut out = String::new();
    writeln!(
        out,
        "kphi bench bed: {} grains, d = {BENCH_DIAMETER} m, container diameter {diameter} m\n",
        sim.particles().len()
    )?;
    writeln!(out, "{} atoms\n1 atom types\n", sim.particles().len())?;
    let half = 0.5 * diameter + BENCH_DIAMETER;
    writeln!(
        out,
        "{} {} xlo xhi\n{} {} ylo yhi\n{} {} zlo zhi\n",
        -half, half, -half, half, -BENCH_DIAMETER, top
    )?;
    write_lammps_grains(&mut out, sim.particles(), 2500.0)?;
    std::fs::write(path, out)?;
    Ok(())
}

/// The `Atoms` (granular: id, type 1, diameter, density, x y z) and `Velocities` (v, ω) sections
/// of a LAMMPS/LIGGGHTS data file, at full precision.
pub(super) fn write_lammps_grains(
    out: &mut String,
    p: &crate::dem::particles::Particles,
    density: f64,
) -> std::fmt::Result {
    use std::fmt::Write;
    writeln!(out, "Atoms\n")?;
    for i in 0..p.len() {
        let x = p.position()[i];
        writeln!(
            out,
            "{} 1 {:.17e} {density} {:.17e} {:.17e} {:.17e}",
            i + 1,
            2.0 * p.radius()[i],
            x[0],
            x[1],
            x[2]
        )?;
    }
    writeln!(out, "\nVelocities\n")?;
    for i in 0..p.len() {
        let (v, w) = (p.velocity()[i], p.angular_velocity()[i]);
        writeln!(
            out,
            "{} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e}",
            i + 1,
            v[0],
            v[1],
            v[2],
            w[0],
            w[1],
            w[2]
        )?;
    }
    Ok(())
}

/// What `kphi bench` steps and how.
pub struct BenchOptions<'a> {
    pub grains: usize,
    pub steps: u64,
    pub threads: usize,
    pub model: RollingModel,
    pub shape: GrainShape,
    pub polydisperse: bool,
    /// Keep the energy books during the timed steps.
    pub energy: bool,
    /// Grain–grain μ = 0 during the timed steps.
    pub frictionless: bool,
    /// Take the general contact path everywhere.
    pub general: bool,
    pub export: Option<&'a std::path::Path>,
}

pub fn run(options: BenchOptions) -> anyhow::Result<i32> {
    let BenchOptions {
        grains,
        steps,
        threads,
        model,
        shape,
        polydisperse,
        energy,
        frictionless,
        general,
        export,
    } = options;
    let rolling = match model {
        RollingModel::OwnSpin => "own-spin",
        RollingModel::RelativeCdt => "relative-cdt",
    };
    println!("bench: {grains} spheres ({}{}), {steps} steps, {threads} thread(s), rolling {rolling}, dt = {BENCH_DT:e} s{}", shape.name(), if polydisperse { ", Gaussian diameters sd 0.1 d" } else { "" }, if energy { ", energy books kept" } else { "" });
    if frictionless || general {
        println!(
            "grain–grain μ {} during the timed steps, {} contact path",
            if frictionless { "0" } else { "as prepared" },
            if general { "general" } else { "specialised" }
        );
    }
    let build = Instant::now();
    if polydisperse && shape != GrainShape::Sphere {
        eprintln!("error: --polydisperse is for spheres");
        return Ok(2);
    }
    let (mut sim, cached) = settled_bed(grains, model, shape, polydisperse)?;
    println!(
        "settled bed: container Ø{:.1} mm, {} ({:.1} s)",
        bench_container_diameter(grains) * 1e3,
        if cached {
            "from cache"
        } else {
            "prepared and cached"
        },
        build.elapsed().as_secs_f64()
    );
    if let Some(path) = export {
        export_lammps(&sim, path)?;
        println!(
            "bed written to {} (LIGGGHTS atom_style granular data file)",
            path.display()
        );
    }
    sim.set_threads(threads);
    // Warm-up: fill the caches and the neighbour list.
    for _ in 0..20 {
        sim.step().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    if energy {
        sim.start_energy_accounting();
    }
    if frictionless {
        sim.contact_mut().grain_grain.sliding = 0.0;
    }
    sim.set_contact_specialisation(!general);
    let builds_before = sim.neighbours().builds;
    let sections_before = sim.section_seconds();
    let start = Instant::now();
    for _ in 0..steps {
        sim.step().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let seconds = start.elapsed().as_secs_f64();
    let n = sim.particles().len();
    println!("wall_seconds={seconds:.3}");
    let sections = sim.section_seconds().since(&sections_before);
    println!("sections: {}", section_shares(&sections, seconds));
    println!(
        "contacts_per_grain={:.2}",
        sim.diagnostics().contacts_last_step as f64 / n as f64
    );
    println!(
        "neighbour_pairs_per_grain={:.2}",
        sim.neighbours().len() as f64 / n as f64
    );
    println!(
        "neighbour_rebuilds={}",
        sim.neighbours().builds - builds_before
    );
    println!(
        "memory_per_grain_bytes={:.0}",
        sim.memory_bytes() as f64 / n as f64
    );
    println!(
        "particle_steps_per_s={:.0}",
        n as f64 * steps as f64 / seconds
    );
    if let Some(b) = sim.energy_balance() {
        println!(
            "energy_residual_j={:.3e} (of largest term {:.2e})",
            b.residual,
            b.residual_fraction_of_largest_term()
        );
    }
    Ok(0)
}

/// Each kernel section's share of `seconds`, and what the step loop around the kernel took.
pub(super) fn section_shares(
    sections: &crate::dem::simulation::SectionSeconds,
    seconds: f64,
) -> String {
    let mut shares: Vec<String> = crate::dem::simulation::SectionSeconds::NAMES
        .iter()
        .zip(sections.values())
        .map(|(name, s)| format!("{name} {:.1} %", 100.0 * s / seconds))
        .collect();
    shares.push(format!(
        "outside the kernel {:.1} %",
        100.0 * (seconds - sections.total()) / seconds
    ));
    shares.join(", ")
}
