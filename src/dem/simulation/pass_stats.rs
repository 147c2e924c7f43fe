//! What the pair pass and the gather report besides forces: the largest overlap and stiffness
//! number, contact and slip counts and the stored-energy terms, per chunk and combined in chunk
//! order.

use super::energy;

#[derive(Clone, Copy, Debug)]
pub(super) struct PassStats {
    pub(super) max_overlap_fraction: f64,
    pub(super) max_overlap_particle: usize,
    pub(super) max_stiffness2: f64,
    pub(super) contacts: u64,
    pub(super) sliding: u64,
    pub(super) energy: energy::StepEnergy,
}

impl Default for PassStats {
    fn default() -> Self {
        PassStats {
            max_overlap_fraction: 0.0,
            max_overlap_particle: 0,
            max_stiffness2: 0.0,
            contacts: 0,
            sliding: 0,
            energy: energy::StepEnergy::default(),
        }
    }
}

impl PassStats {
    #[inline(always)]
    pub(super) fn count(&mut self, particle: usize, overlap_fraction: f64, sliding: bool) {
        if overlap_fraction > self.max_overlap_fraction {
            self.max_overlap_fraction = overlap_fraction;
            self.max_overlap_particle = particle;
        }
        self.contacts += 1;
        self.sliding += sliding as u64;
    }
    #[inline(always)]
    pub(super) fn stiffness(&mut self, normal2: f64, tangential2: f64) {
        self.max_stiffness2 = self.max_stiffness2.max(normal2).max(tangential2);
    }
    pub(super) fn combine(parts: impl IntoIterator<Item = PassStats>) -> PassStats {
        let mut total = PassStats::default();
        for p in parts {
            if p.max_overlap_fraction > total.max_overlap_fraction {
                total.max_overlap_fraction = p.max_overlap_fraction;
                total.max_overlap_particle = p.max_overlap_particle;
            }
            total.max_stiffness2 = total.max_stiffness2.max(p.max_stiffness2);
            total.contacts += p.contacts;
            total.sliding += p.sliding;
            total.energy.add(&p.energy);
        }
        total
    }
}
