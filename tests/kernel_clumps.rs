//! Rigid clumps in the kernel (issue #6, precision notes §5): a torque-free dimer stepped by the
//! kernel keeps its energy; a dimer falling on its end has the Hertz contact time of m* = the
//! clump's mass and R* = the member radius; a dimer lying on the floor carries its weight; a bed
//! of dimers and trimers gives the same bits for 1 and 2 threads and across a checkpoint; a
//! clump's members never touch each other.

mod common;
use common::*;
use kphi::dem::rigid_body::Quaternion;
use kphi::dem::shapes::{mass_properties, GrainShape};
use kphi::dem::timestep::hertz_collision_time;
use kphi::dem::*;

const R: f64 = 1.0e-3;

#[test]
fn a_free_dimer_stepped_by_the_kernel_keeps_its_energy_and_never_touches_itself() {
    let mat = material(1.0e6, 0.8);
    let omega = 50.0;
    let dt = 1e-3 / omega;
    let mut sim = simulation(contact(mat, 0.5, 0.01), dt, [0.0; 3], 0.2 * R);
    let body = sim.add_clump(
        [0.0; 3],
        Quaternion::from_axis_angle([1.0, 0.3, 0.0], 0.4),
        GrainShape::Dimer,
        R,
    );
    let w_body = vec3::scale([0.3, 0.0, 1.0], omega / 1.09f64.sqrt());
    let q = sim.clumps().unwrap().orientation()[body];
    sim.set_clump_motion(body, [0.0; 3], q.rotate(w_body));
    let e0 = sim.kinetic_energy();
    let mut worst: f64 = 0.0;
    for _ in 0..100_000 {
        sim.step().unwrap();
        worst = worst.max((sim.kinetic_energy() / e0 - 1.0).abs());
        assert_eq!(
            sim.diagnostics().contacts_last_step,
            0,
            "members of one clump touched"
        );
    }
    println!("kernel-stepped free dimer: max |ΔE/E| = {worst:.2e}");
    assert!(worst < 1e-6, "{worst}");
}

#[test]
fn a_dimer_falling_on_its_end_has_the_contact_time_of_the_clump_mass() {
    let mat = material(1.0e6, 1.0);
    let props = mass_properties(GrainShape::Dimer, R, 2500.0);
    let speed = 0.1;
    let t_c = hertz_collision_time(props.mass, R, mat.effective_youngs_grain_rigid(), speed);
    let dt = t_c / 400.0;
    let mut sim = simulation(contact(mat.clone(), 0.0, 0.0), dt, [0.0; 3], 0.2 * R);
    sim.add_wall(floor());
    // Axis vertical: the lower member's centre is R/2 below the centre of mass.
    let height = 0.5 * R + R + 2.0 * speed * dt;
    let body = sim.add_clump(
        [0.0, 0.0, height],
        Quaternion::IDENTITY,
        GrainShape::Dimer,
        R,
    );
    sim.set_clump_motion(body, [0.0, 0.0, -speed], [0.0; 3]);
    let (mut start, mut end) = (None, None);
    for step in 0..4000 {
        sim.step().unwrap();
        let touching = sim.diagnostics().contacts_last_step > 0;
        let t = (step + 1) as f64 * dt;
        if touching && start.is_none() {
            start = Some(t);
        }
        if !touching && start.is_some() && end.is_none() {
            end = Some(t);
        }
    }
    let measured = end.unwrap() - start.unwrap();
    let sphere_mass = 2500.0 * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
    let with_sphere_mass =
        hertz_collision_time(sphere_mass, R, mat.effective_youngs_grain_rigid(), speed);
    println!("contact time {measured:.4e} s; Hertz with m* = M {t_c:.4e}, with a sphere's mass {with_sphere_mass:.4e}");
    assert!(relative_error(measured, t_c) < 1e-2);
    let v = sim.clumps().unwrap().velocity()[body];
    assert!(relative_error(v[2], speed) < 1e-3, "elastic rebound {v:?}");
}

#[test]
fn a_dimer_lying_on_the_floor_carries_its_weight() {
    let mat = material(1.0e6, 0.5);
    let dt = 2e-6;
    let mut sim = simulation(contact(mat, 0.5, 0.01), dt, [0.0, 0.0, -9.81], 0.2 * R);
    sim.add_wall(floor());
    // Axis horizontal (body z along world x), resting just above the floor, slightly tilted.
    let q = Quaternion::from_axis_angle([0.0, 1.0, 0.0], std::f64::consts::FRAC_PI_2 + 0.05);
    let body = sim.add_clump([0.0, 0.0, 1.05 * R], q, GrainShape::Dimer, R);
    for _ in 0..150_000 {
        sim.step().unwrap();
    }
    let mass = sim.clumps().unwrap().mass()[body];
    let floor_force = sim.wall_force_totals()[0];
    println!(
        "floor carries {:.6e} N, weight {:.6e} N",
        floor_force[2],
        mass * 9.81
    );
    assert!(relative_error(floor_force[2], mass * 9.81) < 1e-4);
    let c = sim.clumps().unwrap();
    let axis = c.orientation()[body].rotate([0.0, 0.0, 1.0]);
    assert!(
        axis[2].abs() < 1e-3,
        "came to rest lying flat: axis {axis:?}"
    );
    assert!(vec3::norm(c.velocity()[body]) < 1e-4);
}

fn clump_bed(threads: usize) -> Simulation {
    let mat = material(1.0e6, 0.5);
    let mut sim = simulation(contact(mat, 0.5, 0.05), 4e-6, [0.0, 0.0, -9.81], 0.3 * R);
    sim.add_wall(floor());
    sim.add_wall(Wall {
        shape: WallShape::CylinderInner {
            axis_xy: [0.0, 0.0],
            radius: 15.0 * R,
        },
        material: WallMaterial::Container,
        velocity: [0.0; 3],
    });
    sim.set_threads(threads);
    let mut k = 0;
    for layer in 0..6 {
        for ix in -2..=2 {
            for iy in -2..=2 {
                let shape = if (ix + iy + layer) % 2 == 0 {
                    GrainShape::Dimer
                } else {
                    GrainShape::Trimer
                };
                let angle = 0.37 * k as f64;
                let q = Quaternion::from_axis_angle(
                    [angle.cos(), angle.sin(), 0.5],
                    1.0 + 0.1 * k as f64,
                );
                let x = [
                    ix as f64 * 4.2 * R,
                    iy as f64 * 4.2 * R,
                    3.5 * R + layer as f64 * 4.2 * R,
                ];
                sim.add_clump(x, q, shape, R);
                k += 1;
            }
        }
    }
    sim
}

#[test]
fn a_clump_bed_is_bitwise_identical_for_any_thread_count_and_across_a_checkpoint() {
    let steps = 8000;
    let mut one = clump_bed(1);
    let mut two = clump_bed(2);
    for _ in 0..steps {
        one.step().unwrap();
        two.step().unwrap();
    }
    let bits = |s: &Simulation| -> Vec<u64> {
        let c = s.clumps().unwrap();
        c.position()
            .iter()
            .chain(c.velocity())
            .chain(c.momentum())
            .flat_map(|v| v.iter().map(|x| x.to_bits()))
            .chain(
                c.orientation()
                    .iter()
                    .flat_map(|q| [q.w, q.x, q.y, q.z].map(f64::to_bits)),
            )
            .collect()
    };
    assert_eq!(bits(&one), bits(&two));
    assert!(one.diagnostics().contacts_last_step > 0);
    let mut restored = Simulation::decode_state(&one.encode_state()).unwrap();
    for _ in 0..steps {
        one.step().unwrap();
        restored.step().unwrap();
    }
    assert_eq!(bits(&one), bits(&restored));
    assert_eq!(one.grain_count(), 150);
}

#[test]
fn a_clump_spinning_in_place_triggers_neighbour_rebuilds_through_its_members() {
    // Centre of mass at rest, spinning about an axis perpendicular to its own: only rotation
    // moves the members, by r/2 · ω · t.
    let mat = material(1.0e6, 0.8);
    let dt = 1e-5;
    let skin = 0.2 * R;
    let mut sim = simulation(contact(mat, 0.5, 0.0), dt, [0.0; 3], skin);
    let body = sim.add_clump([0.0; 3], Quaternion::IDENTITY, GrainShape::Dimer, R);
    // A far-away sphere so the list is not empty.
    sim.add_sphere([10.0 * R, 0.0, 0.0], [0.0; 3], R);
    let omega = 20.0;
    sim.set_clump_motion(body, [0.0; 3], [omega, 0.0, 0.0]);
    sim.step().unwrap();
    let builds = sim.neighbours().builds;
    // Half the skin of member travel takes (skin/2) / (ω r/2) seconds.
    let steps = ((0.5 * skin) / (omega * 0.5 * R) / dt).ceil() as usize + 2;
    for _ in 0..steps {
        sim.step().unwrap();
    }
    let c = sim.clumps().unwrap();
    assert_eq!(c.velocity()[body], [0.0; 3]);
    assert!(
        sim.neighbours().builds > builds,
        "rotation alone must trigger a rebuild"
    );
}

#[test]
fn rolling_resistance_of_a_clump_uses_the_lever_to_its_centre_of_mass() {
    // A dimer lying on a frictionless floor (μ = 0, so only rolling resistance acts), spun about
    // the vertical: each member's floor contact is R₀ = √((r/2)² + r²) from the centre of mass,
    // so the spin decays at μ_r M g R₀ / I_⊥ (I_⊥ = 59/80 M r² about the vertical through the
    // centre of mass). The member radius r as lever would give 1.118× less.
    let mat = material(1.0e6, 0.5);
    let rolling = 0.05;
    let dt = 2e-6;
    let mut sim = simulation(contact(mat, 0.0, rolling), dt, [0.0, 0.0, -9.81], 0.2 * R);
    sim.add_wall(floor());
    let q = Quaternion::from_axis_angle([0.0, 1.0, 0.0], std::f64::consts::FRAC_PI_2);
    let body = sim.add_clump([0.0, 0.0, 0.999 * R], q, GrainShape::Dimer, R);
    for _ in 0..100_000 {
        sim.step().unwrap();
    }
    let omega0 = 20.0;
    sim.set_clump_motion(body, [0.0; 3], [0.0, 0.0, omega0]);
    let seconds = 0.01;
    for _ in 0..(seconds / dt) as usize {
        sim.step().unwrap();
    }
    let c = sim.clumps().unwrap();
    let omega = c.angular_velocity(body)[2];
    let measured = (omega0 - omega) / seconds;
    let lever = (0.25f64 + 1.0).sqrt() * R;
    let expected = rolling * 9.81 * lever / (59.0 / 80.0 * R * R);
    println!(
        "spin decay {measured:.4} rad/s² (expected {expected:.4}, with lever r {:.4})",
        expected / 1.25f64.sqrt()
    );
    assert!(
        relative_error(measured, expected) < 0.02,
        "{measured} vs {expected}"
    );
}
