//! What a run tells its user when it stops on a numerical failure: where, how hard the
//! integration was pushed, and which knob to change.

use super::*;

impl SceneRun {
    /// What a user needs to act on a numerical failure: where it happened, how hard the
    /// integration was pushed, and which knob addresses it. Never retried as is: the physics is
    /// deterministic, so the same inputs fail the same way.
    pub(super) fn failure_context(&self, abort: &KernelAbort) -> String {
        let where_ = match self.phase {
            Phase::Penetrate | Phase::Done => format!(
                "in penetration at {:.2} mm of {:.1} mm",
                1e3 * self.depth(),
                1e3 * self.scene.target_depth
            ),
            phase => format!(
                "in phase {} with {} grains",
                phase.name(),
                self.sim.particles.len()
            ),
        };
        let stiffness = self.sim.diagnostics.max_stiffness_number;
        let bound = super::super::timestep::verlet_bound(self.scene.material.restitution);
        let [pairs, walls, intruder] = self
            .sim
            .overlap_histogram()
            .classes(super::super::params::HERTZ_STRETCHED_FRACTION);
        let remedy = match abort {
            KernelAbort::Overlap { .. } => {
                "the grains are too soft for the load here: raise grain.shear_modulus, or lower intruder.speed or the packing fraction"
            }
            KernelAbort::NonFinite { .. } | KernelAbort::EnergyJump { .. } => {
                "the integration lost stability: lower numerics.dt_fraction (dt·ω must stay well below the damped Verlet bound)"
            }
            KernelAbort::Speed { .. } => {
                "a grain was launched: lower numerics.dt_fraction or intruder.speed"
            }
        };
        format!(
            "{where_}; largest dt·√(k/m*) {stiffness:.2} (damped Verlet bound {bound:.2}); 99.9th-percentile overlaps {:.3} r grain–grain, {:.3} r grain–wall, {:.3} r grain–intruder; {remedy}",
            pairs.p999, walls.p999, intruder.p999
        )
    }
}

impl SceneRun {
    /// Whether a failure is a numerical blow-up — the integration lost stability — rather than
    /// a load the grains cannot bear: a non-finite state or an energy jump, or an overlap or
    /// speed abort while dt·ω exceeded the damped Verlet bound. Only these may be run again at a
    /// smaller step (`numerics.on_blowup = "halve-dt"`).
    pub fn blew_up(&self, failure: &RunFailure) -> bool {
        match failure {
            RunFailure::Kernel {
                abort: KernelAbort::NonFinite { .. } | KernelAbort::EnergyJump { .. },
                ..
            } => true,
            RunFailure::Kernel { .. } => {
                self.sim.diagnostics.max_stiffness_number
                    > super::super::timestep::verlet_bound(self.scene.material.restitution)
            }
            _ => false,
        }
    }
}
