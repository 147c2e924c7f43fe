//! Normal impacts against Hertz theory and the restitution of the clamp convention.
//!
//! δ_max = (15 m* v² / (16 E* √R*))^{2/5}, t_c = 2.868 (m*² / (R* E*² v))^{1/5} (elastic), and
//! e_out for the documented convention (total normal force clamped at zero): 0.39714, 0.55028,
//! 0.80810, 0.95051 for e_in = 0.3, 0.5, 0.8, 0.95 (continuous-time values, precision-notes §2.3).

mod common;
use common::*;
use kphi::dem::hertz_mindlin::RESTITUTION_WITH_CLAMP;
use kphi::dem::timestep::{hertz_collision_time, hertz_max_overlap, rayleigh_time};
use kphi::dem::*;

const RADIUS: f64 = 0.5e-3;

struct Impact {
    max_overlap: f64,
    contact_time: f64,
    restitution: f64,
}

/// One normal impact at `speed`, sphere–wall or sphere–sphere, with `steps_per_contact`.
fn impact(speed: f64, restitution: f64, sphere_sphere: bool, steps_per_contact: f64) -> Impact {
    let mat = material(1.0e6, restitution);
    let mass = 2500.0 * 4.0 / 3.0 * std::f64::consts::PI * RADIUS.powi(3);
    let (m_star, r_star, e_star) = if sphere_sphere {
        (mass / 2.0, RADIUS / 2.0, mat.effective_youngs_grain_grain())
    } else {
        (mass, RADIUS, mat.effective_youngs_grain_rigid())
    };
    let t_c = hertz_collision_time(m_star, r_star, e_star, speed);
    let dt = t_c / steps_per_contact;
    let mut sim = simulation(contact(mat, 0.0, 0.0), dt, [0.0; 3], 0.2 * RADIUS);
    let gap = 0.5 * speed * dt * 5.0;
    if sphere_sphere {
        sim.add_sphere([-RADIUS - gap, 0.0, 0.0], [0.5 * speed, 0.0, 0.0], RADIUS);
        sim.add_sphere([RADIUS + gap, 0.0, 0.0], [-0.5 * speed, 0.0, 0.0], RADIUS);
    } else {
        sim.add_wall(floor());
        sim.add_sphere([0.0, 0.0, RADIUS + gap], [0.0, 0.0, -speed], RADIUS);
    }
    let overlap = |sim: &Simulation| {
        let p = sim.particles().position();
        if sphere_sphere {
            2.0 * RADIUS - (p[1][0] - p[0][0])
        } else {
            RADIUS - p[0][2]
        }
    };
    let mut previous = overlap(&sim);
    let mut start = None;
    let mut end = None;
    let mut max_overlap = 0.0f64;
    for _ in 0..(20.0 * steps_per_contact) as usize {
        sim.step().unwrap();
        let now = overlap(&sim);
        let t = sim.time();
        max_overlap = max_overlap.max(now);
        if previous <= 0.0 && now > 0.0 {
            start = Some(t - dt * now / (now - previous));
        }
        if previous > 0.0 && now <= 0.0 {
            end = Some(t - dt * now / (now - previous));
            break;
        }
        previous = now;
    }
    // A few steps of free flight so the velocity is final.
    for _ in 0..3 {
        sim.step().unwrap();
    }
    let outgoing = if sphere_sphere {
        sim.particles().velocity()[1][0] - sim.particles().velocity()[0][0]
    } else {
        sim.particles().velocity()[0][2]
    };
    Impact {
        max_overlap,
        contact_time: end.unwrap() - start.unwrap(),
        restitution: outgoing / speed,
    }
}

#[test]
fn elastic_impact_matches_hertz_overlap_and_contact_time() {
    for sphere_sphere in [false, true] {
        let mass = 2500.0 * 4.0 / 3.0 * std::f64::consts::PI * RADIUS.powi(3);
        let mat = material(1.0e6, 1.0);
        let (m_star, r_star, e_star) = if sphere_sphere {
            (mass / 2.0, RADIUS / 2.0, mat.effective_youngs_grain_grain())
        } else {
            (mass, RADIUS, mat.effective_youngs_grain_rigid())
        };
        for speed in [0.01, 0.1] {
            let result = impact(speed, 1.0, sphere_sphere, 400.0);
            let expected_overlap = hertz_max_overlap(m_star, r_star, e_star, speed);
            let expected_time = hertz_collision_time(m_star, r_star, e_star, speed);
            assert!(
                relative_error(result.max_overlap, expected_overlap) < 2e-3,
                "δ_max {} vs {} (sphere_sphere {sphere_sphere}, v {speed})",
                result.max_overlap,
                expected_overlap
            );
            assert!(
                relative_error(result.contact_time, expected_time) < 1e-2,
                "t_c {} vs {}",
                result.contact_time,
                expected_time
            );
            assert!(
                relative_error(result.restitution, 1.0) < 1e-3,
                "elastic e = {}",
                result.restitution
            );
        }
        // t_c ∝ v^{-1/5}
        let slow = impact(0.01, 1.0, sphere_sphere, 400.0).contact_time;
        let fast = impact(0.1, 1.0, sphere_sphere, 400.0).contact_time;
        assert!(
            relative_error(slow / fast, 10f64.powf(0.2)) < 5e-3,
            "t_c ratio {}",
            slow / fast
        );
    }
}

#[test]
fn restitution_matches_the_clamped_convention_at_every_speed() {
    for sphere_sphere in [false, true] {
        for &(e_in, e_conv) in &RESTITUTION_WITH_CLAMP {
            let mut measured = Vec::new();
            for speed in [0.01, 0.1, 1.0] {
                let e = impact(speed, e_in, sphere_sphere, 200.0).restitution;
                assert!(relative_error(e, e_conv) < 0.01, "e_in {e_in}: measured {e} vs {e_conv} (v {speed}, sphere_sphere {sphere_sphere})");
                measured.push(e);
            }
            let spread = measured.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
                - measured.iter().cloned().fold(f64::INFINITY, f64::min);
            assert!(
                spread / e_conv < 3e-3,
                "restitution depends on speed: {measured:?}"
            );
        }
    }
}

/// Recorded, not asserted: the restitution error at the production step (0.2 T_R), printed for
/// the README (`cargo test --release --test kernel_impact -- --nocapture production`).
#[test]
fn production_step_restitution_error_is_reported() {
    let t_r = rayleigh_time(RADIUS, 2500.0, 1.0e6, 0.3);
    for &(e_in, e_conv) in &RESTITUTION_WITH_CLAMP {
        for speed in [0.1, 1.0] {
            let mass = 2500.0 * 4.0 / 3.0 * std::f64::consts::PI * RADIUS.powi(3);
            let e_star = material(1.0e6, e_in).effective_youngs_grain_rigid();
            let t_c = hertz_collision_time(mass, RADIUS, e_star, speed);
            let steps = t_c / (0.2 * t_r);
            let e = impact(speed, e_in, false, steps).restitution;
            println!("production dt: e_in {e_in} v {speed} m/s: {steps:.1} steps/contact, e = {e:.4} ({:+.2} % vs {e_conv})", 100.0 * (e / e_conv - 1.0));
            assert!(e > 0.0 && e < 1.0);
        }
    }
}

#[test]
fn rayleigh_time_matches_reference_values() {
    // precision-notes §2.1: ρ = 2500, G = 1 MPa, ν = 0.3.
    assert!(relative_error(rayleigh_time(0.5e-3, 2500.0, 1e6, 0.3), 8.486e-5) < 1e-3);
    assert!(relative_error(rayleigh_time(1.5e-3, 2500.0, 1e6, 0.3), 2.546e-4) < 1e-3);
    // The paper's diameter form is the same number.
    let paper = std::f64::consts::PI * 1e-3 * (2500.0f64 / 1e6).sqrt() / (0.3262 * 0.3 + 1.7532);
    assert!(relative_error(rayleigh_time(0.5e-3, 2500.0, 1e6, 0.3), paper) < 1e-12);
}
