//! The distributions of contact overlaps δ/r and of the stiffness numbers dt·ω per contact class,
//! sampled on the diagnostic steps: what the overlap guard, its warning band and the dt·ω warning
//! are set from. Log-binned by the bits of the f64 (64 bins per octave, 1.1 % wide), so a sample
//! costs a shift, not a logarithm.
//!
//! dt·ω of a contact (precision-notes §2.1): normal dt √(S_n/m*), S_n = 2E*a; tangential–rotational
//! dt √(k_t (1/m_i + 1/m_j + l_i²/I_i + l_j²/I_j)), k_t = 8G*a, l the levers (a boundary is
//! rigid: its terms vanish) — the quantities whose largest value the step loop keeps.

use super::super::parallel::map_collect;
use super::Simulation;

/// Contact classes, in the order of [`OverlapHistogram::classes`].
pub const CONTACT_CLASSES: [&str; 3] = ["grain-grain", "grain-wall", "grain-intruder"];

const BINS_PER_OCTAVE_BITS: u32 = 6;
const BINS_PER_OCTAVE: usize = 1 << BINS_PER_OCTAVE_BITS;
/// Smallest binned δ/r is 2^-LOWEST_OCTAVE (smaller overlaps fall in bin 0).
const LOWEST_OCTAVE: i64 = 24;
/// δ/r of 2 and above fall in the last bin.
const OCTAVES: usize = LOWEST_OCTAVE as usize + 1;
const BINS: usize = OCTAVES * BINS_PER_OCTAVE;

fn bin_of(fraction: f64) -> usize {
    let bits = fraction.to_bits();
    let exponent = ((bits >> 52) & 0x7ff) as i64 - 1023;
    if exponent < -LOWEST_OCTAVE {
        return 0;
    }
    let octave = (exponent + LOWEST_OCTAVE) as usize;
    if octave >= OCTAVES {
        return BINS - 1;
    }
    octave * BINS_PER_OCTAVE
        + ((bits >> (52 - BINS_PER_OCTAVE_BITS)) as usize & (BINS_PER_OCTAVE - 1))
}

/// Upper edge of a bin in δ/r.
fn upper_edge(bin: usize) -> f64 {
    let octave = (bin / BINS_PER_OCTAVE) as i32 - LOWEST_OCTAVE as i32;
    let sub = (bin % BINS_PER_OCTAVE) as f64 + 1.0;
    2f64.powi(octave) * (1.0 + sub / BINS_PER_OCTAVE as f64)
}

/// Counts of sampled contacts per δ/r bin, per class.
#[derive(Clone, Debug, PartialEq)]
pub struct OverlapHistogram {
    counts: [Vec<u64>; 3],
}

impl Default for OverlapHistogram {
    fn default() -> Self {
        OverlapHistogram {
            counts: [vec![0; BINS], vec![0; BINS], vec![0; BINS]],
        }
    }
}

/// The sampled dt·ω distributions, normal and tangential–rotational, per contact class.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StiffnessHistograms {
    pub normal: OverlapHistogram,
    pub tangential: OverlapHistogram,
}

/// Percentiles of one class's sampled overlaps (upper bin edges: at most 1.1 % high).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OverlapSummary {
    pub samples: u64,
    pub median: f64,
    pub p99: f64,
    pub p999: f64,
    /// Fraction of the samples above `OVERLAP_WARNING` of the radius.
    pub above_warning: f64,
}

impl OverlapHistogram {
    pub(super) fn add(&mut self, class: usize, fraction: f64) {
        if fraction > 0.0 {
            self.counts[class][bin_of(fraction)] += 1;
        }
    }

    fn merge(&mut self, other: &OverlapHistogram) {
        for (mine, theirs) in self.counts.iter_mut().zip(&other.counts) {
            for (m, t) in mine.iter_mut().zip(theirs) {
                *m += t;
            }
        }
    }

    /// The summary of each class in [`CONTACT_CLASSES`] order.
    pub fn classes(&self, warning: f64) -> [OverlapSummary; 3] {
        let summary = |counts: &Vec<u64>| {
            let samples: u64 = counts.iter().sum();
            if samples == 0 {
                return OverlapSummary::default();
            }
            let quantile = |q: f64| {
                let target = (q * samples as f64).ceil().max(1.0) as u64;
                let mut seen = 0;
                for (bin, c) in counts.iter().enumerate() {
                    seen += c;
                    if seen >= target {
                        return upper_edge(bin);
                    }
                }
                upper_edge(BINS - 1)
            };
            let above: u64 = counts
                .iter()
                .enumerate()
                .filter(|(bin, _)| upper_edge(*bin) > warning * (1.0 + 1.0 / 64.0))
                .map(|(_, c)| c)
                .sum();
            OverlapSummary {
                samples,
                median: quantile(0.5),
                p99: quantile(0.99),
                p999: quantile(0.999),
                above_warning: above as f64 / samples as f64,
            }
        };
        [
            summary(&self.counts[0]),
            summary(&self.counts[1]),
            summary(&self.counts[2]),
        ]
    }
}

impl Simulation {
    /// Overlaps sampled since the state was loaded or the histogram reset (not checkpointed).
    pub fn overlap_histogram(&self) -> &OverlapHistogram {
        &self.overlap_histogram
    }

    /// dt·ω sampled with the overlaps (same steps, same contacts; not checkpointed).
    pub fn stiffness_histograms(&self) -> &StiffnessHistograms {
        &self.stiffness_histograms
    }

    pub fn reset_overlap_histogram(&mut self) {
        self.overlap_histogram = OverlapHistogram::default();
        self.stiffness_histograms = StiffnessHistograms::default();
    }

    /// Adds the current step's contacts to the histogram: pairs from the pair pass's overlaps,
    /// boundary contacts evaluated again (a few per cent of the contacts). Parts of the pairs and
    /// grains are counted in parallel; counts are integers, so the merged histogram is the same
    /// whatever the split.
    pub(super) fn sample_overlaps(&mut self) {
        const PARTS: usize = 8;
        let (n_pairs, n) = (self.pair_overlap.len(), self.particles.len());
        let part_of = |len: usize, part: usize| len * part / PARTS..len * (part + 1) / PARTS;
        let parts = map_collect(PARTS, |part| {
            self.sample_part(part_of(n_pairs, part), part_of(n, part))
        });
        for (overlaps, stiffness) in parts {
            self.overlap_histogram.merge(&overlaps);
            self.stiffness_histograms.normal.merge(&stiffness.normal);
            self.stiffness_histograms
                .tangential
                .merge(&stiffness.tangential);
        }
    }

    /// The samples of the listed pairs `pairs` and of the boundary contacts of `grains`.
    fn sample_part(
        &self,
        pairs: std::ops::Range<usize>,
        grains: std::ops::Range<usize>,
    ) -> (OverlapHistogram, StiffnessHistograms) {
        let k = self.precomputed();
        let dt2 = k.dt * k.dt;
        let p = &self.particles;
        let radius = &p.radius;
        let nl = &self.neighbours;
        let mut histogram = OverlapHistogram::default();
        let mut stiffness = StiffnessHistograms::default();
        for q in pairs {
            let overlap = self.pair_overlap[q];
            if overlap > 0.0 {
                let (i, j) = (nl.pair_first[q] as usize, nl.pair_second[q] as usize);
                let (ri, rj) = (radius[i], radius[j]);
                histogram.add(0, overlap / ri.min(rj));
                let contact_radius = (ri * rj / (ri + rj) * overlap).sqrt();
                let inv_m = 1.0 / p.mass[i] + 1.0 / p.mass[j];
                let (li, lj) = (ri - 0.5 * overlap, rj - 0.5 * overlap);
                stiffness
                    .normal
                    .add(0, (dt2 * 2.0 * k.youngs_gg * contact_radius * inv_m).sqrt());
                stiffness.tangential.add(
                    0,
                    (dt2 * 8.0
                        * k.shear_gg
                        * contact_radius
                        * (inv_m + li * li / p.inertia[i] + lj * lj / p.inertia[j]))
                        .sqrt(),
                );
            }
        }
        for i in grains {
            let (x, r) = (p.position[i], radius[i]);
            if !p.mass[i].is_finite() {
                continue;
            }
            let mut sample = |class: usize, overlap: f64| {
                histogram.add(class, overlap / r);
                let contact_radius = (r * overlap).sqrt();
                let lever = r - overlap;
                stiffness.normal.add(
                    class,
                    (dt2 * 2.0 * k.youngs_rigid * contact_radius / p.mass[i]).sqrt(),
                );
                stiffness.tangential.add(
                    class,
                    (dt2 * 8.0
                        * k.shear_rigid
                        * contact_radius
                        * (1.0 / p.mass[i] + lever * lever / p.inertia[i]))
                        .sqrt(),
                );
            };
            for wall in &self.walls {
                if let Some(c) = wall.contact(x, r) {
                    sample(1, c.overlap);
                }
            }
            if let Some((c, _)) = self.intruder.as_ref().and_then(|b| b.contact(x, r)) {
                sample(2, c.overlap);
            }
        }
        (histogram, stiffness)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_are_ordered_and_narrow() {
        let mut last = 0;
        for k in 0..2000 {
            let x = 1e-6 * 1.01f64.powi(k);
            let b = bin_of(x);
            assert!(b >= last);
            last = b;
            if x < 1.9 && x > 1e-6 {
                let hi = upper_edge(b);
                assert!(hi >= x && hi <= x * 1.0157, "{x}: edge {hi}");
            }
        }
    }

    #[test]
    fn percentiles_of_a_known_sample() {
        let mut h = OverlapHistogram::default();
        for k in 1..=1000 {
            h.add(0, 0.001 * k as f64);
        }
        let [s, walls, _] = h.classes(0.1);
        assert_eq!(s.samples, 1000);
        assert_eq!(walls.samples, 0);
        assert!((s.median / 0.5 - 1.0).abs() < 0.016, "{}", s.median);
        assert!((s.p99 / 0.99 - 1.0).abs() < 0.016, "{}", s.p99);
        assert!((s.above_warning - 0.9).abs() < 0.005, "{}", s.above_warning);
    }
}
