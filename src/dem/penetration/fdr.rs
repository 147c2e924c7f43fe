//! The force–depth record: per-step intruder forces averaged into depth bins.

use super::*;

impl SceneRun {
    pub(super) fn record_step(&mut self) {
        let grains = self.sim.particles.len() as u64;
        self.particle_steps += grains;
        let phase = self.phase;
        match self.timings.last_mut() {
            Some((p, t)) if *p == phase => {
                t.steps += 1;
                t.particle_steps += grains;
            }
            _ => self.timings.push((
                phase,
                PhaseTiming {
                    steps: 1,
                    particle_steps: grains,
                    ..PhaseTiming::default()
                },
            )),
        }
    }

    pub(super) fn flush_bin(&mut self) {
        if self.bin_steps == 0 {
            return;
        }
        let n = self.bin_steps as f64;
        self.fdr.push(FdrSample {
            depth: (self.bin_index as f64 + 0.5) * self.scene.fdr_interval,
            force: self.bin_sums[0] / n,
            force_bottom: self.bin_sums[1] / n,
            force_side: self.bin_sums[2] / n,
            force_rim: self.bin_sums[3] / n,
            force_lateral: self.bin_sums[4] / n,
            steps: self.bin_steps,
        });
        self.bin_sums = [0.0; 5];
        self.bin_steps = 0;
    }

    /// The depth reached in penetration so far \[m\].
    pub fn depth(&self) -> f64 {
        if self.phase == Phase::Penetrate || self.phase == Phase::Done {
            (self.sim.step_count - self.penetration_start_step) as f64
                * self.sim.numerics.dt
                * self.scene.intruder_speed
        } else {
            0.0
        }
    }
}
