//! Tanh–sinh (double-exponential) quadrature that hands the integrand its distance to *both*
//! endpoints, each computed without cancellation.
//!
//! Written here rather than taken from a crate because the MALT integrand (eq 11) has a
//! near-singular corner at θ → 0 when η → 0: its denominator is ≈ η sin β + c θ, so θ itself must
//! be known to full relative precision at nodes 1e-100 from the endpoint — an integrand that
//! receives only x = a + … has already lost it.

/// ∫ₐᵇ f dx with `f(distance_from_a, distance_from_b)`, refined level by level until two
/// successive estimates agree to `relative_tolerance` (or the level limit is reached).
/// Returns (integral, estimated relative error).
pub fn tanh_sinh<F: Fn(f64, f64) -> f64>(
    f: F,
    a: f64,
    b: f64,
    relative_tolerance: f64,
) -> (f64, f64) {
    let width = b - a;
    let half_pi = std::f64::consts::FRAC_PI_2;
    // Beyond |t| = 6.56 the weights underflow; nodes closer than the smallest normal are skipped.
    let t_max = 6.5;
    let node = |t: f64| -> Option<(f64, f64, f64)> {
        let u = half_pi * t.sinh();
        let weight = half_pi * t.cosh() / (u.cosh() * u.cosh());
        // Distances from the endpoints, each accurate when tiny.
        let from_a = width / (1.0 + (-2.0 * u).exp());
        let from_b = width / (1.0 + (2.0 * u).exp());
        if !(from_a > 0.0 && from_b > 0.0 && weight.is_finite() && weight > 0.0) {
            return None;
        }
        Some((from_a, from_b, 0.5 * width * weight))
    };
    let mut h = 1.0;
    let mut sum = 0.0;
    // Level 0: all integer t.
    let mut j = 0i64;
    loop {
        let t = j as f64 * h;
        if t > t_max {
            break;
        }
        for s in if j == 0 { vec![0.0] } else { vec![t, -t] } {
            if let Some((da, db, w)) = node(s) {
                sum += w * f(da, db);
            }
        }
        j += 1;
    }
    let mut estimate = sum * h;
    let mut error = f64::INFINITY;
    for _level in 1..12 {
        h *= 0.5;
        // Add the odd multiples of the new h.
        let mut k = 1i64;
        loop {
            let t = k as f64 * h;
            if t > t_max {
                break;
            }
            for s in [t, -t] {
                if let Some((da, db, w)) = node(s) {
                    sum += w * f(da, db);
                }
            }
            k += 2;
        }
        let next = sum * h;
        error = ((next - estimate) / next).abs();
        estimate = next;
        if error < relative_tolerance {
            break;
        }
    }
    (estimate, error)
}

/// 24-point Gauss–Legendre nodes (positive half) and weights on [−1, 1]. The kernel keeps its
/// own copy in `dem::measure` so that `dem` depends on nothing else in the crate.
const GAUSS_24: [(f64, f64); 12] = [
    (0.0640568928626056, 0.1279381953467522),
    (0.1911188674736163, 0.1258374563468283),
    (0.3150426796961634, 0.1216704729278034),
    (0.4337935076260451, 0.1155056680537256),
    (0.5454214713888396, 0.1074442701159656),
    (0.6480936519369755, 0.0976186521041139),
    (0.7401241915785544, 0.0861901615319533),
    (0.820_001_985_973_903, 0.0733464814110803),
    (0.8864155270044011, 0.0592985849154368),
    (0.9382745520027328, 0.0442774388174198),
    (0.9747285559713095, 0.0285313886289337),
    (0.9951872199970213, 0.0123412297999872),
];

/// ∫ₐᵇ f by 24-point Gauss–Legendre: exact for polynomials of degree 47, for smooth integrands
/// on short intervals.
pub fn gauss_legendre_24<F: Fn(f64) -> f64>(f: F, a: f64, b: f64) -> f64 {
    let mid = 0.5 * (a + b);
    let half = 0.5 * (b - a);
    let mut total = 0.0;
    for &(x, w) in &GAUSS_24 {
        total += w * (f(mid - half * x) + f(mid + half * x));
    }
    total * half
}
