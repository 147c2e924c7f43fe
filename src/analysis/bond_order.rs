//! Crystallinity of a packing: Steinhardt's bond-orientational order Q₆ (Steinhardt, Nelson &
//! Ronchetti, Phys. Rev. B 28, 784 (1983)). Bonds join grain centres closer than a cutoff;
//! Q_6m = ⟨Y_6m(b̂)⟩ over bonds and Q₆ = (4π/13 Σ_m |Q_6m|²)^{1/2}. A perfect fcc lattice gives
//! 0.575, simple cubic 0.354, an isotropic random packing ≈ 0 (of order 1/√bonds). The mean of
//! the per-grain q₆ (the same sum over one grain's bonds) is reported beside it: ≈ 0.37 in random
//! dense packings, 0.575 in fcc, so it shows local order that the global average may cancel.

use std::collections::HashMap;

/// Q₆ of all bonds, and the mean per-grain q₆ over grains with at least one bond.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BondOrder {
    pub global_q6: f64,
    pub mean_local_q6: f64,
    pub bonds: usize,
}

/// Real and imaginary parts of Y_6m(θ, ϕ) for m = 0..=6 (the m < 0 terms have equal moduli).
fn spherical_harmonics_6(direction: [f64; 3]) -> [(f64, f64); 7] {
    const L: usize = 6;
    let r = (direction[0].powi(2) + direction[1].powi(2) + direction[2].powi(2)).sqrt();
    let x = direction[2] / r;
    let azimuth = direction[1].atan2(direction[0]);
    let sin_theta = (1.0 - x * x).max(0.0).sqrt();
    let mut out = [(0.0, 0.0); 7];
    for (m, slot) in out.iter_mut().enumerate() {
        // Associated Legendre P_6^m(x) by the standard upward recurrence in l.
        let mut p_mm = 1.0;
        for k in 0..m {
            p_mm *= -((2 * k + 1) as f64) * sin_theta;
        }
        let p_l = if m == L {
            p_mm
        } else {
            let mut previous = p_mm;
            let mut current = x * (2 * m + 1) as f64 * p_mm;
            for l in m + 2..=L {
                let next = ((2 * l - 1) as f64 * x * current - (l + m - 1) as f64 * previous)
                    / (l - m) as f64;
                previous = current;
                current = next;
            }
            current
        };
        let ratio: f64 = ((L - m + 1)..=(L + m)).map(|k| k as f64).product();
        let norm = ((2 * L + 1) as f64 / (4.0 * std::f64::consts::PI) / ratio).sqrt();
        let angle = m as f64 * azimuth;
        *slot = (norm * p_l * angle.cos(), norm * p_l * angle.sin());
    }
    out
}

fn q6_of(sum: &[(f64, f64); 7], bonds: usize) -> f64 {
    let n = bonds as f64;
    let mut total = (sum[0].0 / n).powi(2) + (sum[0].1 / n).powi(2);
    for s in &sum[1..] {
        total += 2.0 * ((s.0 / n).powi(2) + (s.1 / n).powi(2));
    }
    (4.0 * std::f64::consts::PI / 13.0 * total).sqrt()
}

/// Bond order of the grains at `positions`, bonds shorter than `cutoff` \[m\].
pub fn bond_order(positions: &[[f64; 3]], cutoff: f64) -> BondOrder {
    let cell_of = |x: &[f64; 3]| {
        (
            (x[0] / cutoff).floor() as i64,
            (x[1] / cutoff).floor() as i64,
            (x[2] / cutoff).floor() as i64,
        )
    };
    let mut cells: HashMap<(i64, i64, i64), Vec<usize>> = HashMap::new();
    for (i, x) in positions.iter().enumerate() {
        cells.entry(cell_of(x)).or_default().push(i);
    }
    let mut global = [(0.0, 0.0); 7];
    let mut local = vec![[(0.0, 0.0); 7]; positions.len()];
    let mut local_bonds = vec![0usize; positions.len()];
    let mut bonds = 0;
    for (i, x) in positions.iter().enumerate() {
        let (cx, cy, cz) = cell_of(x);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(members) = cells.get(&(cx + dx, cy + dy, cz + dz)) else {
                        continue;
                    };
                    for &j in members {
                        if j <= i {
                            continue;
                        }
                        let y = positions[j];
                        let b = [y[0] - x[0], y[1] - x[1], y[2] - x[2]];
                        if b[0] * b[0] + b[1] * b[1] + b[2] * b[2] >= cutoff * cutoff {
                            continue;
                        }
                        // Y_6m(−b̂) = Y_6m(b̂) for even l: one evaluation serves both grains.
                        let y6 = spherical_harmonics_6(b);
                        for (m, y) in y6.iter().enumerate() {
                            for sum in [&mut global[m], &mut local[i][m]] {
                                sum.0 += y.0;
                                sum.1 += y.1;
                            }
                            local[j][m].0 += y.0;
                            local[j][m].1 += y.1;
                        }
                        local_bonds[i] += 1;
                        local_bonds[j] += 1;
                        bonds += 1;
                    }
                }
            }
        }
    }
    let bonded: Vec<f64> = local
        .iter()
        .zip(&local_bonds)
        .filter(|(_, n)| **n > 0)
        .map(|(s, n)| q6_of(s, *n))
        .collect();
    BondOrder {
        global_q6: if bonds > 0 {
            q6_of(&global, bonds)
        } else {
            0.0
        },
        mean_local_q6: if bonded.is_empty() {
            0.0
        } else {
            bonded.iter().sum::<f64>() / bonded.len() as f64
        },
        bonds,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn fcc(cells: usize, a: f64) -> Vec<[f64; 3]> {
        let basis = [
            [0.0, 0.0, 0.0],
            [0.5, 0.5, 0.0],
            [0.5, 0.0, 0.5],
            [0.0, 0.5, 0.5],
        ];
        let mut out = Vec::new();
        for i in 0..cells {
            for j in 0..cells {
                for k in 0..cells {
                    for b in basis {
                        out.push([
                            (i as f64 + b[0]) * a,
                            (j as f64 + b[1]) * a,
                            (k as f64 + b[2]) * a,
                        ]);
                    }
                }
            }
        }
        out
    }

    #[test]
    fn lattices_have_their_published_order() {
        // fcc nearest neighbours at a/√2 = 1: cutoff between the first and second shells.
        let a = std::f64::consts::SQRT_2;
        let fcc = bond_order(&fcc(5, a), 1.2);
        assert!((fcc.global_q6 - 0.5745).abs() < 1e-3, "{fcc:?}");
        // Grains on the block's faces have fewer bonds, which moves their own q₆ a little.
        assert!((fcc.mean_local_q6 - 0.5745).abs() < 0.01, "{fcc:?}");
        let sc: Vec<[f64; 3]> = (0..216)
            .map(|s| [(s % 6) as f64, ((s / 6) % 6) as f64, (s / 36) as f64])
            .collect();
        let sc = bond_order(&sc, 1.2);
        assert!((sc.global_q6 - 0.3536).abs() < 1e-3, "{sc:?}");
    }

    #[test]
    fn an_ideal_gas_has_no_global_order() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let gas: Vec<[f64; 3]> = (0..4000)
            .map(|_| {
                [
                    rng.gen::<f64>() * 16.0,
                    rng.gen::<f64>() * 16.0,
                    rng.gen::<f64>() * 16.0,
                ]
            })
            .collect();
        let order = bond_order(&gas, 1.2);
        assert!(order.bonds > 5000);
        assert!(
            order.global_q6 < 5.0 / (order.bonds as f64).sqrt(),
            "{order:?}"
        );
        assert!(bond_order(&[[0.0; 3]], 1.0).bonds == 0);
    }
}
