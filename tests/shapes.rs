//! Grain shapes and sizes against analytic values (precision notes §5): clump volumes and
//! principal moments (exact fractions to 1e-9 and Monte Carlo within 3 standard errors), the
//! torque-free precession of a dimer (energy to 1e-6 over 10⁵ steps at |ω|dt = 1e-3, precession
//! rate |L|/I_⊥), and truncated-Gaussian diameters at cuts of ±1σ and ±2σ.

use kphi::dem::rigid_body::{angular_velocity, free_rotation, rotational_energy, Quaternion};
use kphi::dem::shapes::{mass_properties, GrainShape};
use kphi::dem::size_distribution::SizeDistribution;
use kphi::dem::vec3;
use rand::{Rng, SeedableRng};

const PI: f64 = std::f64::consts::PI;

#[test]
fn clump_volumes_and_moments_equal_the_exact_fractions() {
    let r = 1.3e-3;
    let density = 2500.0;
    for (shape, volume, axis, perpendicular, aspect) in [
        (GrainShape::Dimer, 9.0 / 4.0, 17.0 / 40.0, 59.0 / 80.0, 1.5),
        (
            GrainShape::Trimer,
            19.0 / 6.0,
            331.0 / 760.0,
            1877.0 / 1520.0,
            2.0,
        ),
        (GrainShape::Sphere, 4.0 / 3.0, 0.4, 0.4, 1.0),
    ] {
        let m = mass_properties(shape, r, density);
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
        assert!(
            rel(m.volume, volume * PI * r.powi(3)) < 1e-12,
            "{shape:?} V"
        );
        assert!(m.centre.abs() < 1e-15 * r, "{shape:?} symmetric");
        assert!(
            rel(m.inertia[2], axis * m.mass * r * r) < 1e-9,
            "{shape:?} I_axis {}",
            m.inertia[2] / (m.mass * r * r)
        );
        assert!(
            rel(m.inertia[0], perpendicular * m.mass * r * r) < 1e-9,
            "{shape:?} I_⊥ {}",
            m.inertia[0] / (m.mass * r * r)
        );
        assert_eq!(shape.aspect_ratio(), aspect);
    }
}

#[test]
fn clump_moments_agree_with_monte_carlo() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let r = 1.0;
    for shape in [GrainShape::Dimer, GrainShape::Trimer] {
        let centres = shape.member_offsets(r);
        let half_length = centres.last().unwrap() + r;
        let box_volume = 2.0 * r * 2.0 * r * 2.0 * half_length;
        let n = 4_000_000;
        let (mut hits, mut axis, mut perp) = (0u64, 0.0, 0.0);
        let (mut axis2, mut perp2) = (0.0, 0.0);
        for _ in 0..n {
            let p = [
                rng.gen_range(-r..r),
                rng.gen_range(-r..r),
                rng.gen_range(-half_length..half_length),
            ];
            if centres
                .iter()
                .any(|c| p[0] * p[0] + p[1] * p[1] + (p[2] - c) * (p[2] - c) < r * r)
            {
                hits += 1;
                let a = p[0] * p[0] + p[1] * p[1];
                let b = p[1] * p[1] + p[2] * p[2];
                axis += a;
                perp += b;
                axis2 += a * a;
                perp2 += b * b;
            }
        }
        let m = mass_properties(shape, r, 1.0);
        let p_hit = hits as f64 / n as f64;
        let volume = box_volume * p_hit;
        let volume_se = box_volume * (p_hit * (1.0 - p_hit) / n as f64).sqrt();
        assert!(
            (volume - m.volume).abs() < 3.0 * volume_se,
            "{shape:?} V {volume} vs {}",
            m.volume
        );
        // Moments per unit mass (mean of the squared distances over the points inside).
        let h = hits as f64;
        let (mean_a, mean_b) = (axis / h, perp / h);
        let se_a = ((axis2 / h - mean_a * mean_a) / h).sqrt();
        let se_b = ((perp2 / h - mean_b * mean_b) / h).sqrt();
        assert!(
            (mean_a - m.inertia[2] / m.mass).abs() < 3.0 * se_a,
            "{shape:?} I_axis"
        );
        assert!(
            (mean_b - m.inertia[0] / m.mass).abs() < 3.0 * se_b,
            "{shape:?} I_⊥"
        );
    }
}

#[test]
fn a_torque_free_dimer_keeps_its_energy_and_precesses_about_l_at_l_over_i_perp() {
    let m = mass_properties(GrainShape::Dimer, 1.0, 1.0);
    let inertia = m.inertia;
    let omega_size = 1.0;
    let dt = 1e-3 / omega_size;
    // ω₀ = (0.3, 0, 1)|ω| in body axes, not along a principal axis.
    let w0 = vec3::scale([0.3, 0.0, 1.0], omega_size / (1.09f64).sqrt());
    let mut q = Quaternion::from_axis_angle([1.0, 2.0, 0.5], 0.7);
    let momentum = q.rotate([inertia[0] * w0[0], inertia[1] * w0[1], inertia[2] * w0[2]]);
    let e0 = rotational_energy(q, momentum, inertia);
    let axis0 = q.rotate([0.0, 0.0, 1.0]);
    let l_hat = vec3::scale(momentum, 1.0 / vec3::norm(momentum));
    // The symmetry axis keeps a fixed angle to L and turns about it at Ω_p = |L|/I_⊥.
    let perp = |a: [f64; 3]| vec3::axpy(a, -vec3::dot(a, l_hat), l_hat);
    let p0 = perp(axis0);
    let omega_p = vec3::norm(momentum) / inertia[0];
    let steps = 100_000;
    let mut worst: f64 = 0.0;
    let mut turned = 0.0;
    let mut previous = p0;
    let mut body_turned = 0.0;
    let mut previous_body = w0;
    for _ in 0..steps {
        q = free_rotation(q, momentum, inertia, dt);
        let e = rotational_energy(q, momentum, inertia);
        worst = worst.max(((e - e0) / e0).abs());
        let p = perp(q.rotate([0.0, 0.0, 1.0]));
        // Accumulate the signed angle turned about L.
        let sin = vec3::dot(vec3::cross(previous, p), l_hat);
        let cos = vec3::dot(previous, p);
        turned += sin.atan2(cos);
        previous = p;
        // ω in the body frame turns about the body z axis.
        let wb = q.rotate_inverse(angular_velocity(q, momentum, inertia));
        let sin = previous_body[0] * wb[1] - previous_body[1] * wb[0];
        let cos = previous_body[0] * wb[0] + previous_body[1] * wb[1];
        body_turned += sin.atan2(cos);
        previous_body = wb;
    }
    let expected = omega_p * dt * steps as f64;
    println!("max |ΔE/E| = {worst:.2e}; precession {turned:.9} rad vs |L|/I⊥·t = {expected:.9}");
    assert!(worst < 1e-6, "energy drift {worst}");
    assert!(((turned - expected) / expected).abs() < 1e-5);
    // In the body frame, ω turns about the symmetry axis at ω₃(I_axis − I_⊥)/I_⊥.
    let w = angular_velocity(q, momentum, inertia);
    let w_body = q.rotate_inverse(w);
    // ω₃ is a constant of the exact motion; the splitting keeps it to O((|ω|dt)²).
    assert!(
        (w_body[2] - w0[2]).abs() < 1e-6 * omega_size,
        "ω₃ drifted: {} vs {}",
        w_body[2],
        w0[2]
    );
    let body_rate = w0[2] * (inertia[2] - inertia[0]) / inertia[0];
    let expected_body = body_rate * dt * steps as f64;
    println!("body-frame turn {body_turned:.9} rad vs ω₃(I_axis − I⊥)/I⊥·t = {expected_body:.9}");
    assert!(((body_turned - expected_body) / expected_body).abs() < 1e-5);
}

#[test]
fn truncated_gaussian_diameters_match_the_truncated_normal_moments() {
    let mean = 6.0e-3;
    let sd = 0.3e-3;
    for cut in [1.0, 2.0] {
        let dist = SizeDistribution::TruncatedGaussian {
            mean,
            sd,
            min: mean - cut * sd,
            max: mean + cut * sd,
        };
        dist.validate().unwrap();
        let (m_exact, s_exact) = dist.mean_and_sd();
        let ratio = s_exact / sd;
        let expected_ratio = if cut == 1.0 { 0.5396 } else { 0.8796 };
        assert!((ratio - expected_ratio).abs() < 1e-4, "sd ratio {ratio}");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 1_000_000;
        let samples: Vec<f64> = (0..n).map(|_| dist.sample(&mut rng)).collect();
        let m = samples.iter().sum::<f64>() / n as f64;
        let s = (samples.iter().map(|d| (d - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
        let se_mean = s_exact / (n as f64).sqrt();
        // sd of the sample sd ≈ σ √((κ − 1)/(4n)); for these light-tailed cuts κ < 3, so
        // σ/√(2n) bounds it.
        let se_sd = s_exact / (2.0 * n as f64).sqrt();
        assert!(
            (m - m_exact).abs() < 4.0 * se_mean,
            "cut ±{cut}σ: mean {m} vs {m_exact}"
        );
        assert!(
            (s - s_exact).abs() < 4.0 * se_sd,
            "cut ±{cut}σ: sd {s} vs {s_exact}"
        );
        assert!(samples
            .iter()
            .all(|d| *d >= mean - cut * sd && *d <= mean + cut * sd));
    }
    // Table 4's cut at ±4σ changes the sd by 0.054 % only; the volume-weighted mean is 6.045 mm.
    let table4 = SizeDistribution::TruncatedGaussian {
        mean,
        sd,
        min: 4.8e-3,
        max: 7.2e-3,
    };
    let (_, s4) = table4.mean_and_sd();
    assert!((s4 / sd - 0.99946).abs() < 5e-5, "{}", s4 / sd);
    let volume_weighted = table4.moment(4) / table4.moment(3);
    assert!(
        (volume_weighted - 6.045e-3).abs() < 1e-6,
        "{volume_weighted}"
    );
}

#[test]
fn bad_size_distributions_are_refused_with_the_reason() {
    let err = SizeDistribution::Discrete {
        diameters: vec![3e-3, 4e-3],
        fractions: vec![0.5, 0.4],
    }
    .validate()
    .unwrap_err();
    assert!(err.contains("sum to 0.9"), "{err}");
    let err = SizeDistribution::TruncatedGaussian {
        mean: 6e-3,
        sd: 3e-4,
        min: 7e-3,
        max: 6.5e-3,
    }
    .validate()
    .unwrap_err();
    assert!(err.contains("min < max"), "{err}");
}

#[test]
fn shape_and_sizes_enter_the_job_and_bed_keys_and_round_trip_through_the_parameters() {
    use kphi::dem::scene::preset;
    use kphi::sweep::params::{params_from_scene, scene_from_params};
    use kphi::sweep::{parse, ExpandOptions};
    let sweep = parse(
        "mem.toml",
        r#"
name = "k"
[base]
preset = "smoke"
[[study]]
name = "shape"
mode = "one-at-a-time"
[study.base]
grain.size_distribution.sd = "0.3 mm"
grain.size_distribution.min = "3.4 mm"
grain.size_distribution.max = "4.6 mm"
[study.vary]
"grain.shape" = ["dimer", "trimer"]
"grain.size_distribution.kind" = ["gaussian"]
"#,
        ExpandOptions::default(),
    )
    .unwrap();
    let jobs = &sweep.jobs;
    assert_eq!(jobs.len(), 4);
    let mut job_keys: Vec<&str> = jobs.iter().map(|j| j.key.as_str()).collect();
    job_keys.sort();
    job_keys.dedup();
    assert_eq!(job_keys.len(), 4);
    let mut bed_keys: Vec<String> = jobs.iter().map(|j| j.bed_key.clone()).collect();
    bed_keys.sort();
    bed_keys.dedup();
    assert_eq!(
        bed_keys.len(),
        4,
        "shape and size distribution shape the bed"
    );
    for job in jobs {
        let scene = scene_from_params(&job.params);
        assert_eq!(scene_from_params(&params_from_scene(&scene)), scene);
    }
    // The time step follows the smallest grain.
    let gaussian = jobs
        .iter()
        .map(|j| scene_from_params(&j.params))
        .find(|s| s.size_distribution.is_some())
        .unwrap();
    let mono = preset("smoke").unwrap();
    let ratio = gaussian.dt() / mono.dt();
    assert!((ratio - 3.4 / 4.0).abs() < 1e-12, "{ratio}");
}
