//! Bench beds above 10⁵ grains, tiled rather than settled. Settling a 10⁶-grain bed from a
//! lattice costs about 2 × 10¹⁰ particle-steps (hours here); the kernel's throughput at that size
//! needs only a dense, touching bed in the same container aspect. So the settled 10⁵ bed's
//! interior is cut into a square prism, copied side by side and in layers into the larger
//! cylinder with a one-diameter gap at every seam (no copy overlaps another), and the result is
//! relaxed under gravity for `RELAX_STEPS` steps so the seams close. It is a packing with seams,
//! stated wherever its figures are: a throughput bed, not a physical preparation.

use super::bench::{bench_container, bench_container_diameter, settled_bed, BENCH_DIAMETER};
use crate::dem::shapes::GrainShape;
use crate::dem::{RollingModel, Simulation};
use std::time::Instant;

/// Sphere beds above this many grains are tiled.
pub const TILE_ABOVE: usize = 200_000;
/// The settled bed the tiles are cut from.
pub const TILE_SOURCE_GRAINS: usize = 100_000;
/// Steps of relaxation after tiling (0.1 s at the bench's dt: a grain falls one diameter in
/// 0.025 s).
pub const RELAX_STEPS: u64 = 2_000;

/// A bed of `grains` spheres in the bench container for that count, tiled from the settled
/// 10⁵ bed (prepared first if it is not cached) and relaxed.
pub fn tiled_bed(grains: usize, rolling: RollingModel) -> anyhow::Result<Simulation> {
    let started = Instant::now();
    let (source, _) = settled_bed(TILE_SOURCE_GRAINS, rolling, GrainShape::Sphere, false)?;
    let (mut sim, tiles, per_tile) = tile(&source, grains)?;
    sim.set_threads(
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
    );
    for _ in 0..RELAX_STEPS {
        sim.step()
            .map_err(|e| anyhow::anyhow!("relaxing the tiled bench bed: {e}"))?;
    }
    eprintln!(
        "tiled bed: {grains} grains from {tiles} tiles of {per_tile} grains cut from the settled {TILE_SOURCE_GRAINS}-grain bed, relaxed {RELAX_STEPS} steps ({:.0} s)",
        started.elapsed().as_secs_f64()
    );
    Ok(sim)
}

/// `grains` spheres at rest in the bench container for that count, copied from `source`'s
/// interior prism; also the number of tiles used and the grains a tile holds.
fn tile(source: &Simulation, grains: usize) -> anyhow::Result<(Simulation, usize, usize)> {
    let d = BENCH_DIAMETER;
    let source_positions = source.particles().position();
    let radius = source.particles().radius()[0];
    let top = source_positions
        .iter()
        .map(|x| x[2])
        .fold(f64::NEG_INFINITY, f64::max);
    // The prism: off the cylinder wall's ordered layers and below the loose surface.
    let side =
        bench_container_diameter(source.particles().len()) / std::f64::consts::SQRT_2 - 2.0 * d;
    let height = top - 1.5 * d;
    let tile: Vec<[f64; 3]> = source_positions
        .iter()
        .filter(|x| x[0].abs() < 0.5 * side && x[1].abs() < 0.5 * side && x[2] < height)
        .copied()
        .collect();
    let diameter = bench_container_diameter(grains);
    let inside = 0.5 * diameter - radius - 0.1 * d;
    let pitch = (side + d, height + d);
    let across = (0.5 * diameter / pitch.0).ceil() as i64;
    let mut candidates: Vec<[f64; 3]> = Vec::new();
    let mut layer = 0;
    while candidates.len() < grains {
        for bx in -across..=across {
            for by in -across..=across {
                for x in &tile {
                    let placed = [
                        x[0] + bx as f64 * pitch.0,
                        x[1] + by as f64 * pitch.0,
                        x[2] + layer as f64 * pitch.1,
                    ];
                    if placed[0].hypot(placed[1]) <= inside {
                        candidates.push(placed);
                    }
                }
            }
        }
        layer += 1;
        anyhow::ensure!(
            layer < 1_000,
            "tiling {grains} grains: the tiles hold no grains"
        );
    }
    // The lowest `grains` centres, so the bed is whole layers and one partial top.
    candidates.sort_by(|a, b| a[2].total_cmp(&b[2]).then(a[0].total_cmp(&b[0])));
    candidates.truncate(grains);
    let mut sim = bench_container(diameter);
    for x in &candidates {
        sim.add_sphere(*x, [0.0; 3], radius);
    }
    let tiles = candidates.len().div_ceil(tile.len().max(1));
    Ok((sim, tiles, tile.len()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The copies fill the larger cylinder without touching one another or its wall.
    #[test]
    fn tiles_fill_the_container_without_overlaps() {
        let (source, _) =
            settled_bed(2_000, RollingModel::OwnSpin, GrainShape::Sphere, false).unwrap();
        let (mut sim, tiles, per_tile) = tile(&source, 12_000).unwrap();
        let p = sim.particles();
        assert_eq!(p.len(), 12_000);
        assert!(tiles >= 12_000 / per_tile, "{tiles} tiles of {per_tile}");
        let wall = 0.5 * bench_container_diameter(12_000);
        let r = p.radius()[0];
        let x = p.position();
        assert!(x
            .iter()
            .all(|x| x[0].hypot(x[1]) + r <= wall && x[2] >= r * 0.9));
        // Within a tile the settled bed's own overlaps remain (< 1 % of d here); across seams
        // there are none, so no pair is closer than the source's closest.
        let closest = |x: &[[f64; 3]]| {
            let mut best = f64::INFINITY;
            for i in 0..x.len() {
                for j in i + 1..x.len() {
                    let d2 = (0..3).map(|k| (x[i][k] - x[j][k]).powi(2)).sum::<f64>();
                    best = best.min(d2);
                }
            }
            best.sqrt()
        };
        let source_closest = closest(source.particles().position());
        assert!(closest(x) >= source_closest * (1.0 - 1e-12));
        for _ in 0..50 {
            sim.step().unwrap();
        }
    }
}
