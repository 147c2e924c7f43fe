//! Preparation after the pour: settling to the kinetic-energy criterion, the packing search
//! over μ_prep, immersion control, containment checks, the insertion protocol and the bed
//! summary.

use super::super::boundaries::Intruder;
use super::super::measure::{check_immersion, measure_bed, BedMeasurement};
use super::super::scene::{Protocol, SceneDescription, SettleEnergy};
use super::*;

/// How a settling stage that hit its time cap is reported (and recognised).
const SETTLE_CAPPED: &str = "settling stopped at the";

impl SceneRun {
    pub(super) fn measure(&self) -> BedMeasurement {
        let scale = self.sim.volume_scale();
        let mut m = measure_bed(
            &self.sim.particles,
            0.5 * self.scene.container_diameter,
            self.scene.intruder_radius(),
            self.sim.intruder.as_ref().map(|b| b.bottom_centre[2]),
            self.scene.grain_diameter,
            scale.as_deref(),
        );
        m.grains = self.sim.grain_count();
        m
    }

    /// Checks that no grain is outside the container or resting on the intruder's top.
    pub(super) fn check_containment(&self) -> Result<(), RunFailure> {
        let container_radius = 0.5 * self.scene.container_diameter;
        let mut outside = 0usize;
        let mut on_top = 0usize;
        for (i, p) in self.sim.particles.position.iter().enumerate() {
            let rho = (p[0] * p[0] + p[1] * p[1]).sqrt();
            if rho > container_radius || p[2] < 0.0 || p[2] > self.scene.container_height {
                outside += 1;
            }
            if let Some(body) = &self.sim.intruder {
                if rho < body.radius + self.sim.particles.radius[i]
                    && p[2] > body.bottom_centre[2] + body.length
                {
                    on_top += 1;
                }
            }
        }
        if outside + on_top > 0 {
            return Err(RunFailure::Preparation(format!(
                "{outside} grains ended outside the container and {on_top} on the intruder's top"
            )));
        }
        Ok(())
    }

    /// Phase logic executed before each step.
    pub(super) fn before_step(&mut self) -> Result<(), RunFailure> {
        match self.phase {
            Phase::Pour => {
                if self.sim.step_count >= self.next_batch_step {
                    if self.sim.grain_count() < self.grains_target {
                        if self.insert_batch() {
                            self.next_batch_step =
                                self.sim.step_count + self.batch_interval_steps();
                        } else {
                            self.next_batch_step =
                                self.sim.step_count + self.batch_interval_steps() / 4 + 1;
                            if self.sim.step_count
                                > 50 * self.batch_interval_steps()
                                    * (self.grains_target as u64 / 100 + 1)
                            {
                                return Err(RunFailure::Preparation(
                                    "the container is too short to pour the bed in layers".into(),
                                ));
                            }
                        }
                    } else {
                        if self.kinetic_reference == 0.0 {
                            self.kinetic_reference = self.settle_kinetic().max(f64::MIN_POSITIVE);
                        }
                        self.settle_start_step = self.sim.step_count;
                        self.phase = Phase::Settle;
                    }
                }
            }
            Phase::Settle => {
                let elapsed = self.sim.step_count - self.settle_start_step;
                if elapsed.is_multiple_of(SETTLE_CHECK_INTERVAL) && elapsed > 0 {
                    let kinetic = self.settle_kinetic();
                    let converged =
                        kinetic < self.scene.settle_energy_ratio * self.kinetic_reference;
                    let capped =
                        elapsed as f64 * self.sim.numerics.dt >= self.scene.settle_time_cap;
                    if converged || capped {
                        self.settle_converged = converged;
                        if capped && !converged {
                            self.warnings.push(format!(
                                "{SETTLE_CAPPED} {:.2} s cap with kinetic energy {:.2e} of its post-pour value (criterion {:.0e})",
                                self.scene.settle_time_cap,
                                kinetic / self.kinetic_reference,
                                self.scene.settle_energy_ratio
                            ));
                        }
                        self.finish_settling(kinetic)?;
                    }
                }
            }
            Phase::Lower => match &self.sim.intruder {
                None => self.place_intruder_for_insertion(),
                Some(body) => {
                    if body.bottom_centre[2] <= self.intruder_start {
                        self.begin_penetration();
                    }
                }
            },
            Phase::Penetrate | Phase::Done => {}
        }
        Ok(())
    }

    /// The kinetic energy the settle criterion reads (and the post-pour reference is of).
    pub(super) fn settle_kinetic(&self) -> f64 {
        match self.scene.settle_energy {
            SettleEnergy::Total => self.sim.kinetic_energy(),
            SettleEnergy::Translational => self.sim.translational_kinetic_energy(),
        }
    }

    /// The next μ_prep, or an error when the target cannot be reached.
    pub(super) fn next_packing_try(&self, target: f64) -> Result<f64, RunFailure> {
        let tries = &self.packing.tries;
        if tries.len() == 1 {
            return Ok(PACKING_FRICTION_MAX);
        }
        let psi_dense = tries[0].1;
        let psi_loose = tries[1].1;
        let describe = || {
            tries
                .iter()
                .map(|(m, p)| format!("μ_prep {m:.4} → ψ {p:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        if target > psi_dense + self.scene.packing_tolerance
            || target < psi_loose - self.scene.packing_tolerance
        {
            return Err(RunFailure::Preparation(format!(
                "packing fraction {target} is outside the reachable range [{psi_loose:.4}, {psi_dense:.4}] (μ_prep {PACKING_FRICTION_MAX} to 0; tries: {})",
                describe()
            )));
        }
        if tries.len() >= MAX_PACKING_TRIES {
            let best = tries
                .iter()
                .min_by(|a, b| {
                    (a.1 - target)
                        .abs()
                        .partial_cmp(&(b.1 - target).abs())
                        .unwrap()
                })
                .unwrap();
            return Err(RunFailure::Preparation(format!(
                "packing fraction {target} ± {} not reached in {MAX_PACKING_TRIES} preparations; closest ψ {:.4} at μ_prep {:.4} (tries: {})",
                self.scene.packing_tolerance,
                best.1,
                best.0,
                describe()
            )));
        }
        // Tightest bracket: the loosest try denser than the target and the densest looser one.
        // ψ(μ_prep) is steep near 0 and flat above ~0.5, roughly linear in s = √μ_prep: regula
        // falsi in s, with a bisection step whenever the last two tries fell on the same side.
        let above = tries
            .iter()
            .filter(|t| t.1 > target)
            .min_by(|a, b| a.1.partial_cmp(&b.1).unwrap())
            .copied()
            .unwrap_or(tries[0]);
        let below = tries
            .iter()
            .filter(|t| t.1 < target)
            .max_by(|a, b| a.1.partial_cmp(&b.1).unwrap())
            .copied()
            .unwrap_or(tries[1]);
        let (s_above, s_below) = (above.0.sqrt(), below.0.sqrt());
        let n = tries.len();
        let same_side = n >= 4 && (tries[n - 1].1 > target) == (tries[n - 2].1 > target);
        let s = if same_side {
            0.5 * (s_above + s_below)
        } else {
            let t = s_above + (target - above.1) * (s_below - s_above) / (below.1 - above.1);
            if t.is_finite() {
                t
            } else {
                0.5 * (s_above + s_below)
            }
        };
        let (lo, hi) = (s_above.min(s_below), s_above.max(s_below));
        Ok(s.clamp(lo + 0.02 * (hi - lo), hi - 0.02 * (hi - lo))
            .powi(2))
    }

    /// Starts a fresh preparation with pour friction `mu_prep`, keeping the search record,
    /// warnings and cost accounting.
    pub(super) fn restart_preparation(&mut self, mu_prep: f64) {
        let mut fresh = SceneRun::new(self.scene.clone());
        fresh.sim.set_threads(self.sim.threads());
        fresh.sim.contact.grain_grain.sliding = mu_prep;
        fresh.packing = PackingSearch {
            stage: 0,
            mu_prep,
            tries: std::mem::take(&mut self.packing.tries),
        };
        fresh.warnings = std::mem::take(&mut self.warnings);
        fresh.timings = std::mem::take(&mut self.timings);
        fresh.particle_steps = self.particle_steps;
        *self = fresh;
    }

    pub(super) fn finish_settling(&mut self, kinetic: f64) -> Result<(), RunFailure> {
        let d = self.scene.grain_diameter;
        let m = self.measure();
        if self.packing.stage == 0 {
            // Poured and settled with μ_prep: restore the job's friction and settle again.
            self.sim.contact.grain_grain.sliding = self.scene.friction_grain_grain;
            self.packing.stage = 1;
            self.settle_start_step = self.sim.step_count;
            self.phase = Phase::Settle;
            return Ok(());
        }
        if self.packing.stage == 1 {
            let target = self.scene.packing_fraction_target;
            self.packing.tries.push((self.packing.mu_prep, m.psi_core));
            if (m.psi_core - target).abs() <= self.scene.packing_tolerance {
                self.packing.stage = 2;
            } else {
                let next = self.next_packing_try(target)?;
                self.restart_preparation(next);
                return Ok(());
            }
        }
        match self.scene.protocol {
            Protocol::Paper => {
                let immersion = (m.surface_height - self.intruder_start) / d;
                let target = self.scene.immersion_target;
                if !(IMMERSION_ADJUST_BAND.0..=IMMERSION_ADJUST_BAND.1).contains(&immersion)
                    && self.adjustments < MAX_ADJUSTMENTS
                {
                    self.adjustments += 1;
                    if immersion < IMMERSION_ADJUST_BAND.0 {
                        let area = std::f64::consts::PI
                            * (0.25 * self.scene.container_diameter.powi(2)
                                - self.scene.intruder_radius().powi(2));
                        let grain_volume = self.scene.mean_grain_volume();
                        let extra = ((target - immersion) * d * area * m.psi_global.max(0.5)
                            / grain_volume)
                            .ceil() as usize;
                        self.grains_target = self.sim.grain_count() + extra.max(1);
                        self.next_batch_step = self.sim.step_count;
                        self.phase = Phase::Pour;
                    } else {
                        let cut = self.intruder_start + target * d;
                        let keep: Vec<bool> = self
                            .sim
                            .particles
                            .position
                            .iter()
                            .map(|p| p[2] <= cut)
                            .collect();
                        self.sim.retain_particles(&keep);
                        self.sim.invalidate_neighbours();
                        self.grains_target = self.sim.grain_count();
                        self.settle_start_step = self.sim.step_count;
                        self.phase = Phase::Settle;
                    }
                    return Ok(());
                }
                self.check_containment()?;
                let immersion = check_immersion(m.surface_height, self.intruder_start, d)
                    .map_err(RunFailure::Preparation)?;
                self.bed = Some(self.bed_summary(m, immersion, kinetic));
                self.begin_penetration();
            }
            Protocol::Insert => {
                // The intruder is placed at the first step of the Lower phase, from the job's own
                // scene: a shared bed ends here and is independent of the intruder.
                self.check_containment()?;
                self.bed = Some(self.bed_summary(m, self.scene.immersion_target, kinetic));
                self.phase = Phase::Lower;
                self.use_penetration_dt();
            }
        }
        Ok(())
    }

    /// Protocol `insert`: places the intruder half a grain above the settled surface, moving
    /// down at a quarter of the penetration speed towards the start immersion.
    pub(super) fn place_intruder_for_insertion(&mut self) {
        let d = self.scene.grain_diameter;
        let m = self.measure();
        self.intruder_start = m.surface_height - self.scene.immersion_target * d;
        // Above the highest grain top within the footprint (the rough surface's tallest grains
        // stand above the mean surface), plus half a grain, then lowered onto the bed.
        let radius = self.scene.intruder_radius();
        let highest = super::super::measure::highest_top_in_footprint(&self.sim.particles, radius)
            .unwrap_or(m.surface_height)
            .max(m.surface_height);
        self.sim.set_intruder(Intruder {
            bottom_centre: [0.0, 0.0, highest + 0.5 * d],
            radius: self.scene.intruder_radius(),
            length: self.scene.intruder_length,
            velocity: [0.0, 0.0, -0.25 * self.scene.intruder_speed],
        });
        self.sim.start_intruder_motion();
        if let Some(bed) = &mut self.bed {
            bed.measurement = m;
            bed.intruder_start = self.intruder_start;
        }
    }

    /// Continues a prepared bed (a checkpoint taken when preparation ended) as the job
    /// `scene`, which may differ from the bed's only in what does not shape the bed (speed,
    /// target depth, FDR interval; and for protocol `insert` the intruder and its friction).
    pub fn adopt_scene(&mut self, scene: SceneDescription) -> Result<(), String> {
        let at_start = self.phase == Phase::Lower && self.sim.intruder.is_none()
            || self.phase == Phase::Penetrate && self.sim.step_count == self.penetration_start_step;
        if !at_start {
            return Err(format!(
                "the bed checkpoint is in phase {}, not at the end of preparation",
                self.phase.name()
            ));
        }
        self.scene = scene;
        self.sim.numerics.max_speed = 20.0 + 10.0 * self.scene.intruder_speed;
        self.use_penetration_dt();
        match self.phase {
            Phase::Penetrate => {
                self.sim.contact.grain_intruder.sliding = self.scene.friction_grain_intruder;
                self.begin_penetration();
            }
            _ => {
                self.sim.intruder = None;
                self.sim.intruder_motion = None;
                self.sim.contact.grain_intruder.sliding = self.scene.friction_grain_intruder;
            }
        }
        Ok(())
    }

    pub(super) fn bed_summary(
        &self,
        measurement: BedMeasurement,
        immersion: f64,
        kinetic: f64,
    ) -> BedSummary {
        BedSummary {
            measurement,
            intruder_start: self.intruder_start,
            immersion,
            kinetic_reference: self.kinetic_reference,
            kinetic_final: kinetic,
            // Every stage (the first settling, and each after an immersion adjustment or a
            // packing try) must have met the criterion, not only the last.
            settle_converged: self.settle_converged
                && !self.warnings.iter().any(|w| w.starts_with(SETTLE_CAPPED)),
            adjustments: self.adjustments,
            packing_tries: self.packing.tries.clone(),
        }
    }

    /// Lowering and penetration run at the scene's penetration time step (the bed was prepared
    /// at `dt_fraction`).
    pub(super) fn use_penetration_dt(&mut self) {
        self.sim.numerics.dt = self.scene.penetration_dt();
    }

    pub(super) fn begin_penetration(&mut self) {
        self.use_penetration_dt();
        let speed = self.scene.intruder_speed;
        if let Some(body) = &mut self.sim.intruder {
            body.velocity = [0.0, 0.0, -speed];
            self.intruder_start = body.bottom_centre[2];
        }
        self.sim.start_intruder_motion();
        self.sim.start_energy_accounting();
        self.penetration_start_step = self.sim.step_count;
        self.phase = Phase::Penetrate;
    }
}
