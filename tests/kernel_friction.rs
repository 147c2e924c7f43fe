//! Tangential and rolling contact against rigid-body mechanics (precision-notes §2.4–2.6, 2.10).

mod common;
use common::*;
use kphi::dem::hertz_mindlin::{hertz_mindlin, rotate_history, ContactProperties};
use kphi::dem::timestep::{hertz_collision_time, rayleigh_time};
use kphi::dem::vec3;
use kphi::dem::*;

const R: f64 = 0.5e-3;
const G: f64 = 9.81;

fn sphere_mass() -> f64 {
    2500.0 * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3)
}

/// Realised restitution of the clamp convention at e_in = 0.8.
const E_CONV_08: f64 = 0.80810;

#[test]
fn oblique_impact_on_a_wall_in_gross_sliding() {
    let mu = 0.3;
    let v_n = 0.05;
    let threshold = 3.5 * mu * (1.0 + E_CONV_08);
    for factor in [2.0, 4.0] {
        let v_t = factor * threshold * v_n;
        let mat = material(1.0e6, 0.8);
        let t_c = hertz_collision_time(sphere_mass(), R, mat.effective_youngs_grain_rigid(), v_n);
        let dt = t_c / 200.0;
        let mut sim = simulation(contact(mat, mu, 0.0), dt, [0.0; 3], 0.2 * R);
        sim.add_wall(floor());
        sim.add_sphere([0.0, 0.0, R + 2.0 * v_n * dt], [v_t, 0.0, -v_n], R);
        let mut touched = false;
        for _ in 0..4000 {
            sim.step().unwrap();
            let gap = sim.particles().position()[0][2] - R;
            touched |= gap < 0.0;
            if touched && gap > R * 0.01 {
                break;
            }
        }
        let v = sim.particles().velocity()[0];
        let w = sim.particles().angular_velocity()[0];
        let e = v[2] / v_n;
        assert!(
            relative_error(e, E_CONV_08) < 0.01,
            "normal restitution {e}"
        );
        let expected_vt = v_t - mu * (1.0 + e) * v_n;
        let expected_spin = 2.5 * mu * (1.0 + e) * v_n / R;
        assert!(
            relative_error(v[0], expected_vt) < 0.01,
            "v_t' {} vs {expected_vt}",
            v[0]
        );
        // n̂ = +z, t̂ = +x: the spin is along n̂ × t̂ = +y.
        assert!(
            relative_error(w[1], expected_spin) < 0.01,
            "ω' {} vs {expected_spin}",
            w[1]
        );
        assert!(w[0].abs() < 1e-9 * expected_spin && w[2].abs() < 1e-9 * expected_spin);
        let energy_after = 0.5 * sphere_mass() * vec3::norm2(v)
            + 0.5 * sim.particles().inertia()[0] * vec3::norm2(w);
        assert!(energy_after < 0.5 * sphere_mass() * (v_t * v_t + v_n * v_n));
    }
}

#[test]
fn oblique_impact_of_two_stiff_spheres() {
    let mu = 0.3;
    let v_n = 0.05;
    // Twice the gross-sliding threshold: far enough to slide throughout, close enough that the
    // normal barely turns while the spheres slide past each other.
    let v_t = 2.0 * 3.5 * mu * (1.0 + E_CONV_08) * v_n;
    let mat = material(10.0e9, 0.8);
    let t_c = hertz_collision_time(
        sphere_mass() / 2.0,
        R / 2.0,
        mat.effective_youngs_grain_grain(),
        v_n,
    );
    let dt = t_c / 200.0;
    let mut sim = simulation(contact(mat, mu, 0.0), dt, [0.0; 3], 0.2 * R);
    sim.add_sphere([-2.0 * R - 2.0 * v_n * dt, 0.0, 0.0], [v_n, v_t, 0.0], R);
    sim.add_sphere([0.0, 0.0, 0.0], [0.0; 3], R);
    let mut touched = false;
    for _ in 0..4000 {
        sim.step().unwrap();
        let p = sim.particles().position();
        let gap = vec3::norm(vec3::sub(p[1], p[0])) - 2.0 * R;
        touched |= gap < 0.0;
        if touched && gap > 0.01 * R {
            break;
        }
    }
    let v = sim.particles().velocity();
    let w = sim.particles().angular_velocity();
    let e = (v[1][0] - v[0][0]) / v_n;
    assert!(relative_error(e, E_CONV_08) < 0.01, "restitution {e}");
    let relative_tangential = v[0][1] - v[1][1];
    assert!(
        relative_error(v_t - relative_tangential, mu * (1.0 + e) * v_n) < 0.01,
        "Δv_t,rel {}",
        v_t - relative_tangential
    );
    let expected = 1.25 * mu * (1.0 + e) * v_n / R;
    #[allow(clippy::needless_range_loop)] // k names the sphere in the message
    for k in 0..2 {
        assert!(
            relative_error(w[k][2].abs(), expected) < 0.01,
            "sphere {k}: ω r {} vs {}",
            w[k][2] * R,
            expected * R
        );
    }
    assert!(w[0][2] * w[1][2] > 0.0, "both spheres spin the same way");
}

/// Settles a sphere on the floor and returns the simulation.
fn resting_sphere(mu: f64, mu_r: f64, gravity: [f64; 3]) -> Simulation {
    let mat = material(1.0e6, 0.5);
    let dt = 0.2 * rayleigh_time(R, 2500.0, 1.0e6, 0.3);
    let mut sim = simulation(contact(mat, mu, mu_r), dt, [0.0, 0.0, -G], 0.2 * R);
    sim.add_wall(floor());
    sim.add_sphere([0.0, 0.0, R * 0.9995], [0.0; 3], R);
    for _ in 0..20_000 {
        sim.step().unwrap();
    }
    sim.numerics_mut().gravity = gravity;
    sim
}

/// First time the contact-point slip v_x − ω_y r changes sign, interpolated.
fn slip_to_roll(mu: f64, mu_r: f64) -> (f64, f64) {
    let v0 = 0.1;
    let mut sim = resting_sphere(mu, mu_r, [0.0, 0.0, -G]);
    sim.set_velocity(0, [v0, 0.0, 0.0]);
    sim.set_angular_velocity(0, [0.0; 3]);
    let t0 = sim.time();
    let slip = |s: &Simulation| {
        s.particles().velocity()[0][0]
            - s.particles().angular_velocity()[0][1] * (R - (R - s.particles().position()[0][2]))
    };
    let mut previous = slip(&sim);
    for _ in 0..10_000 {
        sim.step().unwrap();
        let now = slip(&sim);
        if now <= 0.0 {
            let t = sim.time() - sim.numerics().dt * now / (now - previous) - t0;
            return (t, sim.particles().velocity()[0][0]);
        }
        previous = now;
    }
    panic!("never rolled");
}

#[test]
fn slip_to_roll_time_and_speed() {
    let v0 = 0.1;
    let mu = 0.3;
    let (t, v) = slip_to_roll(mu, 0.0);
    let dt = 0.2 * rayleigh_time(R, 2500.0, 1.0e6, 0.3);
    let expected_t = 2.0 * v0 / (7.0 * mu * G);
    assert!(
        (t - expected_t).abs() < (0.01 * expected_t).max(2.0 * dt),
        "t* {t} vs {expected_t}"
    );
    assert!(
        relative_error(v, 5.0 * v0 / 7.0) < 5e-3,
        "v {v} vs {}",
        5.0 * v0 / 7.0
    );
    // With the paper's rolling torque acting while sliding.
    let mu_r = 0.05;
    let (t, v) = slip_to_roll(mu, mu_r);
    let expected_t = 2.0 * v0 / ((7.0 * mu - 5.0 * mu_r) * G);
    let expected_v = 5.0 * v0 * (mu - mu_r) / (7.0 * mu - 5.0 * mu_r);
    assert!(
        (t - expected_t).abs() < (0.01 * expected_t).max(2.0 * dt),
        "t* {t} vs {expected_t} (μ_r)"
    );
    assert!(
        relative_error(v, expected_v) < 5e-3,
        "v {v} vs {expected_v} (μ_r)"
    );
}

#[test]
fn rolling_resistance_decelerates_at_five_sevenths_mu_r_g() {
    let mu_r = 0.05;
    let v0 = 0.05;
    let mut sim = resting_sphere(0.5, mu_r, [0.0, 0.0, -G]);
    sim.set_velocity(0, [v0, 0.0, 0.0]);
    sim.set_angular_velocity(0, [0.0, v0 / R, 0.0]);
    let expected = 5.0 / 7.0 * mu_r * G;
    // Let the tangential spring load, then measure over 0.05 s.
    for _ in 0..200 {
        sim.step().unwrap();
    }
    let (t1, v1) = (sim.time(), sim.particles().velocity()[0][0]);
    let x_start = sim.particles().position()[0][0];
    while sim.time() < t1 + 0.05 {
        sim.step().unwrap();
    }
    let deceleration = (v1 - sim.particles().velocity()[0][0]) / (sim.time() - t1);
    assert!(
        relative_error(deceleration, expected) < 0.01,
        "deceleration {deceleration} vs {expected}"
    );
    // Stop distance 7 v²/(10 μ_r g) from the speed at t1.
    let mut steps = 0;
    while sim.particles().velocity()[0][0] > 1e-6 && steps < 1_000_000 {
        sim.step().unwrap();
        steps += 1;
    }
    let distance = sim.particles().position()[0][0] - x_start;
    let expected_distance = 7.0 * v1 * v1 / (10.0 * mu_r * G);
    assert!(
        relative_error(distance, expected_distance) < 0.01,
        "stop distance {distance} vs {expected_distance}"
    );
}

#[test]
fn a_sphere_on_a_slope_holds_below_mu_r_and_rolls_above() {
    let mu_r: f64 = 0.02;
    // tan θ = 0.5 μ_r: at rest, no chatter.
    let theta = (0.5 * mu_r).atan();
    let mut sim = resting_sphere(0.5, mu_r, [G * theta.sin(), 0.0, -G * theta.cos()]);
    let x0 = sim.particles().position()[0];
    let mut max_spin = 0.0f64;
    for _ in 0..100_000 {
        sim.step().unwrap();
        max_spin = max_spin.max(vec3::norm(sim.particles().angular_velocity()[0]));
    }
    let drift = vec3::norm(vec3::sub(sim.particles().position()[0], x0));
    assert!(drift < 1e-3 * R, "drifted {drift} m");
    assert!(max_spin < 1e-6 * 1e3, "spin reached {max_spin} rad/s");
    assert!(
        vec3::norm(sim.particles().angular_velocity()[0]) < 1e-6,
        "final spin {:?}",
        sim.particles().angular_velocity()[0]
    );
    // tan θ = 2 μ_r: rolls with a = (5/7) g (sin θ − μ_r cos θ).
    let theta = (2.0 * mu_r).atan();
    let mut sim = resting_sphere(0.5, mu_r, [G * theta.sin(), 0.0, -G * theta.cos()]);
    for _ in 0..2000 {
        sim.step().unwrap();
    }
    let (t1, v1) = (sim.time(), sim.particles().velocity()[0][0]);
    while sim.time() < t1 + 0.05 {
        sim.step().unwrap();
    }
    let a = (sim.particles().velocity()[0][0] - v1) / (sim.time() - t1);
    let expected = 5.0 / 7.0 * G * (theta.sin() - mu_r * theta.cos());
    assert!(relative_error(a, expected) < 0.01, "a {a} vs {expected}");
}

/// A sphere rolling on top of a fixed sphere feels a rolling torque with lever R₀ ≈ r (paper
/// eq 4), not R* = r/2 (LIGGGHTS cdt): the spin decay rate tells them apart.
#[test]
fn rolling_on_a_fixed_sphere_uses_the_contact_to_centre_lever() {
    let mu_r = 0.05;
    let mat = material(1.0e6, 0.5);
    let dt = 0.2 * rayleigh_time(R, 2500.0, 1.0e6, 0.3);
    for (model, lever_factor) in [
        (RollingModel::OwnSpin, 1.0),
        (RollingModel::RelativeCdt, 0.5),
    ] {
        let mut c = contact(mat.clone(), 0.0, mu_r);
        c.rolling_model = model;
        // Frictionless so only the rolling torque acts on the spin.
        let mut sim = simulation(c, dt, [0.0, 0.0, -G], 0.2 * R);
        sim.add_sphere([0.0, 0.0, 0.0], [0.0; 3], R);
        sim.fix_particle(0);
        sim.add_sphere([0.0, 0.0, 2.0 * R * 0.9997], [0.0; 3], R);
        for _ in 0..20_000 {
            sim.step().unwrap();
        }
        let spin0 = 50.0;
        sim.set_angular_velocity(1, [0.0, spin0, 0.0]);
        let t0 = sim.time();
        for _ in 0..500 {
            sim.step().unwrap();
        }
        let decay = (spin0 - sim.particles().angular_velocity()[1][1]) / (sim.time() - t0);
        let weight = sphere_mass() * G;
        let expected = mu_r * weight * lever_factor * R / sim.particles().inertia()[1];
        assert!(
            relative_error(decay, expected) < 0.01,
            "{model:?}: spin decay {decay} vs {expected}"
        );
    }
}

#[test]
fn tangential_spring_loads_at_8_g_star_a_up_to_the_coulomb_plateau() {
    let mat = material(1.0e6, 1.0);
    let overlap = 1e-5;
    let props = ContactProperties::new(
        R,
        sphere_mass(),
        mat.effective_youngs_grain_rigid(),
        mat.effective_shear_grain_rigid(),
        0.0,
        0.4,
    );
    let normal = [0.0, 0.0, 1.0];
    let slope = 8.0 * props.effective_shear * (R * overlap).sqrt();
    let f_n = 4.0 / 3.0 * props.effective_youngs * (R * overlap).sqrt() * overlap;
    let plateau = props.friction * f_n;
    let dt = 1e-6;
    let speed = plateau / slope / dt / 100.0; // 100 steps to the plateau
    let mut history = [0.0; 3];
    let mut displacement = 0.0;
    let mut last = 0.0;
    for step in 0..200 {
        let cf = hertz_mindlin(&props, normal, overlap, [speed, 0.0, 0.0], &mut history, dt);
        displacement += speed * dt;
        let f = -cf.tangential_force[0];
        if step < 95 {
            assert!(
                relative_error(f, slope * displacement) < 1e-9,
                "loading slope at step {step}"
            );
        }
        if step > 105 {
            assert!(relative_error(f, plateau) < 1e-12, "plateau");
        }
        last = f;
        assert!((cf.normal_force - f_n).abs() < 1e-12 * f_n);
    }
    // Unloading from the plateau: the same slope.
    let cf = hertz_mindlin(
        &props,
        normal,
        overlap,
        [-speed, 0.0, 0.0],
        &mut history,
        dt,
    );
    let unloaded = -cf.tangential_force[0];
    assert!(
        relative_error(last - unloaded, slope * speed * dt) < 1e-9,
        "unloading slope"
    );
}

/// Rigidly rotating a loaded pair rotates its tangential force with it (one full turn), for
/// rotation axes perpendicular and parallel to the normal. For a rigid motion the relative
/// contact velocity is zero, so any change comes from the history rotation alone.
#[test]
fn tangential_force_is_objective_under_rigid_rotation() {
    let mat = material(1.0e6, 0.8);
    let props = ContactProperties::new(
        R / 2.0,
        sphere_mass() / 2.0,
        mat.effective_youngs_grain_grain(),
        mat.effective_shear_grain_grain(),
        mat.damping_beta().abs(),
        0.5,
    );
    let steps = 10_000;
    let dt = 1e-5;
    let omega_magnitude = 2.0 * std::f64::consts::PI / (steps as f64 * dt);
    let rotate = |v: [f64; 3], axis: [f64; 3], angle: f64| {
        // Rodrigues.
        let (s, c) = angle.sin_cos();
        let k = axis;
        vec3::add(
            vec3::add(vec3::scale(v, c), vec3::scale(vec3::cross(k, v), s)),
            vec3::scale(k, vec3::dot(k, v) * (1.0 - c)),
        )
    };
    for axis in [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]] {
        let n0 = [1.0, 0.0, 0.0];
        let initial_force = [0.0, 0.0, 3.0e-6];
        let mut history = initial_force;
        let omega = vec3::scale(axis, omega_magnitude);
        let overlap = 2e-5;
        let lever = R - overlap / 2.0;
        for k in 1..=steps {
            let n = rotate(n0, axis, omega_magnitude * k as f64 * dt);
            // Rigid motion: v_i − v_j = Ω × (x_i − x_j) = Ω × (2 lever n); spins equal Ω.
            let relative = vec3::sub(
                vec3::cross(omega, vec3::scale(n, 2.0 * lever)),
                vec3::cross(vec3::scale(omega, 2.0 * lever), n),
            );
            assert!(vec3::norm(relative) < 1e-15);
            let twist = 0.5 * vec3::dot(vec3::add(omega, omega), n) * dt;
            rotate_history(&mut history, n, twist);
            let cf = hertz_mindlin(&props, n, overlap, relative, &mut history, dt);
            assert!(vec3::dot(cf.tangential_force, n).abs() < 1e-12 * vec3::norm(initial_force));
        }
        let expected = rotate(initial_force, axis, omega_magnitude * steps as f64 * dt);
        let magnitude_error = relative_error(vec3::norm(history), vec3::norm(initial_force));
        let angle = (vec3::dot(history, expected) / (vec3::norm(history) * vec3::norm(expected)))
            .clamp(-1.0, 1.0)
            .acos();
        assert!(
            magnitude_error < 1e-6,
            "axis {axis:?}: |F_t| changed by {magnitude_error}"
        );
        assert!(
            angle < 1e-4,
            "axis {axis:?}: F_t direction off by {angle} rad"
        );
    }
}
