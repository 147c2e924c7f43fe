//! The energy ledger against hand-derived numbers: a normal collision dissipates
//! (1 − e²)·½ m* v² with the realised e; an elastic frictionless one dissipates nothing; the
//! residual R of a frictional, rolling, intruder-driven pack is a small fraction of the
//! intruder's work and shrinks when dt is halved (it is integration error, not bookkeeping), and
//! a pushed pack of dimers balances its books too.

mod common;
use common::*;
use kphi::dem::rigid_body::Quaternion;
use kphi::dem::shapes::GrainShape;
use kphi::dem::timestep::hertz_collision_time;
use kphi::dem::*;

const RADIUS: f64 = 0.5e-3;

fn sphere_mass() -> f64 {
    2500.0 * 4.0 / 3.0 * std::f64::consts::PI * RADIUS.powi(3)
}

/// A head-on sphere–sphere collision at `speed`; returns (balance, realised restitution).
fn head_on(restitution: f64, friction: f64, steps_per_contact: f64) -> (EnergyBalance, f64) {
    let speed = 0.1;
    let mat = material(1.0e6, restitution);
    let t_c = hertz_collision_time(
        sphere_mass() / 2.0,
        RADIUS / 2.0,
        mat.effective_youngs_grain_grain(),
        speed,
    );
    let dt = t_c / steps_per_contact;
    let mut sim = simulation(contact(mat, friction, 0.0), dt, [0.0; 3], 0.2 * RADIUS);
    let gap = 2.0 * speed * dt;
    sim.add_sphere([-RADIUS - gap, 0.0, 0.0], [0.5 * speed, 0.0, 0.0], RADIUS);
    sim.add_sphere([RADIUS + gap, 0.0, 0.0], [-0.5 * speed, 0.0, 0.0], RADIUS);
    sim.start_energy_accounting();
    for _ in 0..(4.0 * steps_per_contact) as usize {
        sim.step().unwrap();
    }
    let v = sim.particles().velocity();
    let e = (v[1][0] - v[0][0]) / speed;
    (sim.energy_balance().unwrap(), e)
}

#[test]
fn a_normal_collision_dissipates_one_minus_e_squared_of_its_relative_kinetic_energy() {
    let m_star = sphere_mass() / 2.0;
    let incoming = 0.5 * m_star * 0.1f64.powi(2);
    for restitution in [0.3, 0.8] {
        let (balance, e) = head_on(restitution, 0.0, 200.0);
        assert!(e > 0.2 && e < 1.0, "realised e {e}");
        let expected = (1.0 - e * e) * incoming;
        let booked = balance.terms.normal_damping;
        assert!(
            relative_error(booked, expected) < 2e-3,
            "e_in {restitution}: booked {booked:e} J, (1 − e²)·½m*v² = {expected:e} J"
        );
        assert!(relative_error(-balance.kinetic_change, expected) < 2e-3);
        assert_eq!(balance.terms.sliding, 0.0);
        assert_eq!(balance.terms.tangential_damping, 0.0);
        assert!(
            balance.residual.abs() < 2e-3 * expected,
            "R = {:e}",
            balance.residual
        );
    }
}

#[test]
fn an_elastic_frictionless_collision_dissipates_nothing() {
    let (balance, e) = head_on(1.0, 0.0, 200.0);
    assert!(relative_error(e, 1.0) < 1e-3, "e = {e}");
    assert_eq!(balance.terms.dissipated(), 0.0, "{balance:?}");
    let incoming = 0.5 * sphere_mass() / 2.0 * 0.1f64.powi(2);
    assert!(balance.kinetic_change.abs() < 1e-3 * incoming);
    assert!(balance.residual.abs() < 1e-3 * incoming);
}

/// A small box of spheres settled under gravity, then pushed 0.6 d by the intruder at 2 cm/s; the
/// balance over the push. Friction, tangential damping, sliding, rolling resistance and the
/// stiffness term all take part.
fn pushed_pack(dt_scale: f64, rolling_model: RollingModel) -> EnergyBalance {
    pushed_pack_of(dt_scale, rolling_model, 0.1, None)
}

/// Member radius of the clump pack over RADIUS: a dimer (3 member radii long) fits its lattice
/// cell whichever way it is turned.
const MEMBER: f64 = 0.42;

/// The pack of spheres, or of clumps of `shape` (members of MEMBER × RADIUS, turned at random,
/// stepped at `dt_scale` × 0.2 of the member's Rayleigh time and pushed as far in member radii).
fn pushed_pack_of(
    dt_scale: f64,
    rolling_model: RollingModel,
    rolling_friction: f64,
    shape: Option<GrainShape>,
) -> EnergyBalance {
    let dt_scale = if shape.is_some() {
        MEMBER * dt_scale
    } else {
        dt_scale
    };
    let mat = material(1.0e6, 0.6);
    let mut c = contact(mat, 0.5, rolling_friction);
    c.rolling_model = rolling_model;
    let d = 2.0 * RADIUS;
    let t_r = kphi::dem::timestep::rayleigh_time(RADIUS, 2500.0, 1.0e6, 0.3);
    let dt = 0.2 * t_r * dt_scale;
    let mut sim = simulation(c, dt, [0.0, 0.0, -9.81], 0.3 * RADIUS);
    let half = 3.0 * d;
    sim.add_wall(floor());
    for (normal, at) in [
        ([1.0, 0.0, 0.0], [-half, 0.0, 0.0]),
        ([-1.0, 0.0, 0.0], [half, 0.0, 0.0]),
        ([0.0, 1.0, 0.0], [0.0, -half, 0.0]),
        ([0.0, -1.0, 0.0], [0.0, half, 0.0]),
    ] {
        sim.add_wall(Wall::plane(at, normal, WallMaterial::Container));
    }
    let mut k = 0u64;
    for layer in 0..5 {
        for ix in 0..5 {
            for iy in 0..5 {
                // A fixed pseudo-random offset so the pack is not a crystal.
                k = k
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let jitter = ((k >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 0.1 * d;
                let at = [
                    -half + (ix as f64 + 0.6) * 1.15 * d + jitter,
                    -half + (iy as f64 + 0.6) * 1.15 * d - jitter,
                    (layer as f64 + 0.6) * 1.1 * d,
                ];
                match shape {
                    None => {
                        sim.add_sphere(at, [0.0; 3], RADIUS * (1.0 + 0.1 * jitter / d));
                    }
                    Some(shape) => {
                        let axis = [jitter / d, 1.0 - jitter / d, 0.3 + jitter / d];
                        let turn = Quaternion::from_axis_angle(axis, 20.0 * jitter / d + 1.0);
                        sim.add_clump(at, turn, shape, MEMBER * RADIUS);
                    }
                }
            }
        }
    }
    let settle = (0.08 / dt) as usize;
    for _ in 0..settle {
        sim.step().unwrap();
    }
    let top = sim
        .particles()
        .position()
        .iter()
        .map(|x| x[2])
        .fold(0.0f64, f64::max);
    let top_radius = if shape.is_some() {
        MEMBER * RADIUS
    } else {
        RADIUS
    };
    sim.set_intruder(Intruder {
        bottom_centre: [0.0, 0.0, top + top_radius],
        radius: 1.5 * d,
        length: 4.0 * d,
        velocity: [0.0, 0.0, -0.02],
    });
    sim.start_intruder_motion();
    sim.start_energy_accounting();
    let push = if shape.is_some() { 0.03 * MEMBER } else { 0.03 };
    for _ in 0..(push / dt) as usize {
        sim.step().unwrap();
    }
    sim.energy_balance().unwrap()
}

#[test]
fn the_residual_of_a_pushed_pack_is_a_small_fraction_of_the_intruders_work() {
    for model in [RollingModel::OwnSpin, RollingModel::RelativeCdt] {
        // The pack is chaotic: two step sizes give two trajectories, so each is judged on its own.
        for dt_scale in [1.0, 0.5] {
            let b = pushed_pack(dt_scale, model);
            eprintln!(
                "{model:?} at {dt_scale} × 0.2 T_R: |R| / W_int = {:.2e}",
                b.relative_residual()
            );
            let t = &b.terms;
            assert!(
                t.intruder_work > 0.0,
                "{model:?}: the intruder pushes: {b:?}"
            );
            assert!(t.sliding > 0.0 && t.tangential_damping > 0.0 && t.normal_damping > 0.0);
            assert!(
                t.rolling > 0.0,
                "{model:?}: rolling resistance dissipates: {b:?}"
            );
            assert!(
                b.relative_residual() < 0.005,
                "{model:?} at {dt_scale} × 0.2 T_R: |R| / W_int = {:.2e} ({b:?})",
                b.relative_residual()
            );
        }
    }
}

#[test]
fn the_books_of_a_pushed_dimer_pack_balance() {
    // Members' contacts are booked with the velocities and spins their body's kick left them; a
    // contact booked with another leaves its dissipation in R. (With relative-cdt rolling
    // resistance on clumps the residual is large and shrinks with dt: see the README's
    // limitations; here the CDT model runs without it.)
    for (model, rolling_friction) in [
        (RollingModel::OwnSpin, 0.1),
        (RollingModel::RelativeCdt, 0.0),
    ] {
        let b = pushed_pack_of(1.0, model, rolling_friction, Some(GrainShape::Dimer));
        eprintln!(
            "dimers, {model:?}, μ_r {rolling_friction}: |R| / W_int = {:.2e}",
            b.relative_residual()
        );
        let t = &b.terms;
        assert!(t.intruder_work > 0.0, "the intruder pushes: {b:?}");
        assert!(t.sliding > 0.0 && t.tangential_damping > 0.0 && t.normal_damping > 0.0);
        assert_eq!(t.rolling > 0.0, rolling_friction > 0.0, "{b:?}");
        assert!(
            b.relative_residual() < 0.005,
            "dimers, {model:?}: |R| / W_int = {:.2e} ({b:?})",
            b.relative_residual()
        );
    }
}

/// An oblique frictional impact of a spinning sphere on a resting one, with rolling
/// resistance: sliding, sticking, damping and rolling in one deterministic event.
fn oblique_impact(steps_per_contact: f64, model: RollingModel) -> EnergyBalance {
    let speed = 0.1;
    let mat = material(1.0e6, 0.5);
    let mut c = contact(mat.clone(), 0.3, 0.2);
    c.rolling_model = model;
    let t_c = hertz_collision_time(
        sphere_mass() / 2.0,
        RADIUS / 2.0,
        mat.effective_youngs_grain_grain(),
        speed,
    );
    let dt = t_c / steps_per_contact;
    let mut sim = simulation(c, dt, [0.0; 3], 0.2 * RADIUS);
    let gap = 2.0 * speed * dt;
    let a = sim.add_sphere(
        [-2.0 * RADIUS - gap, 0.3 * RADIUS, 0.0],
        [speed, 0.0, 0.0],
        RADIUS,
    );
    sim.add_sphere([0.0; 3], [0.0; 3], RADIUS);
    sim.set_angular_velocity(a, [30.0, 0.0, 200.0]);
    sim.start_energy_accounting();
    for _ in 0..(3.0 * steps_per_contact) as usize {
        sim.step().unwrap();
    }
    sim.energy_balance().unwrap()
}

#[test]
fn the_residual_of_a_frictional_rolling_impact_shrinks_faster_than_dt() {
    for model in [RollingModel::OwnSpin, RollingModel::RelativeCdt] {
        let coarse = oblique_impact(50.0, model);
        let fine = oblique_impact(100.0, model);
        let t = &fine.terms;
        assert!(
            t.sliding > 0.0 && t.normal_damping > 0.0 && t.rolling > 0.0,
            "{fine:?}"
        );
        let loss = -fine.kinetic_change;
        assert!(
            fine.residual.abs() < 1e-3 * loss,
            "{model:?}: R = {:e} of a loss {loss:e}",
            fine.residual
        );
        let ratio = coarse.residual.abs() / fine.residual.abs();
        eprintln!(
            "{model:?}: R {:e} / {:e}, ratio {ratio:.2}, loss {loss:e}",
            coarse.residual, fine.residual
        );
        assert!(
            ratio > 2.5,
            "{model:?}: R {:e} J at 50 steps per contact, {:e} J at 100 (ratio {ratio:.2})",
            coarse.residual,
            fine.residual
        );
    }
}

#[test]
fn keeping_the_books_does_not_change_a_bit_of_the_trajectory() {
    let run = |books: bool| {
        let mat = material(1.0e6, 0.6);
        let dt = 0.2 * kphi::dem::timestep::rayleigh_time(RADIUS, 2500.0, 1.0e6, 0.3);
        let mut sim = simulation(contact(mat, 0.5, 0.1), dt, [0.0, 0.0, -9.81], 0.3 * RADIUS);
        sim.add_wall(floor());
        for k in 0..40 {
            let x = (k % 5) as f64 * 2.05 * RADIUS;
            let y = (k / 5 % 2) as f64 * 2.05 * RADIUS + 0.1 * RADIUS * (k % 3) as f64;
            let z = RADIUS * (1.2 + 2.1 * (k / 10) as f64);
            sim.add_sphere([x, y, z], [0.0; 3], RADIUS);
        }
        if books {
            sim.start_energy_accounting();
        }
        for _ in 0..3000 {
            sim.step().unwrap();
        }
        sim.encode_state()
    };
    assert!(run(true) == run(false));
}

/// Heavy damping (e_in = 0.05, damping ratio 0.63) at a production-like 20 steps per contact:
/// the collision is resolved (realised e within 1 % of 200 steps) and the booked damping is
/// the kinetic energy the damping force removed, because each force is weighted by the
/// velocity the step's second kick leaves. What is left, R, is the elastic force's discrete
/// work over the collision: under 0.5 % of the loss and second order (≥ 3× smaller at 40
/// steps). Books that weighted forces by a velocity extrapolated from the last step's forces
/// read 2.3 % here, the bulk of a heavily damped scene's |R| (README, "Stiff and extreme cases").
#[test]
fn heavy_damping_books_leave_only_the_trajectorys_second_order_error() {
    let m_star = sphere_mass() / 2.0;
    let incoming = 0.5 * m_star * 0.1f64.powi(2);
    let (_, e_fine) = head_on(0.05, 0.0, 200.0);
    let booking_error = |steps: f64| {
        let (b, e) = head_on(0.05, 0.0, steps);
        let loss = (1.0 - e * e) * incoming;
        (
            b.terms.normal_damping / loss - 1.0,
            b.residual / loss,
            -b.kinetic_change / loss - 1.0,
            e,
        )
    };
    let (coarse, residual, kinetic, e_coarse) = booking_error(20.0);
    let (finer, _, _, _) = booking_error(40.0);
    println!(
        "booked damping error: {coarse:.5} at 20 steps, {finer:.5} at 40; R/loss {residual:.5}; \
         e {e_coarse:.4} against {e_fine:.4}"
    );
    assert!(
        relative_error(e_coarse, e_fine) < 0.01,
        "e {e_coarse} vs {e_fine}"
    );
    // The realised e is read from the same velocities as ΔK: the two agree to rounding.
    assert!(kinetic.abs() < 1e-9, "ΔK against (1 − e²)·½m*v²: {kinetic}");
    assert!(coarse.abs() < 0.005, "booked damping off by {coarse}");
    assert!(
        (residual + coarse).abs() < 1e-9,
        "R {residual} is the books' gap {coarse}"
    );
    assert!(coarse.abs() / finer.abs() >= 3.0, "{coarse} → {finer}");
}
