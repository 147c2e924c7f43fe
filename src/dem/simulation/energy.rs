//! The energy ledger: where the work done on the grains goes, so a run can show that its
//! integrator kept the books.
//!
//! ```text
//! W_int + W_walls + W_g = ΔK + ΔU + D + R
//! ```
//!
//! W_int and W_walls are the work of the moving intruder and walls (F_on_grain · v_surface dt),
//! W_g = −ΔPE, K translational plus rotational (clumps as rigid bodies), U the elastic energy of
//! every contact: (2/5) F_el δ = (8/15) E* √R* δ^{5/2} (Hertz, exact) plus |F_t^el|²/(2 k_t) of the
//! tangential spring. D is booked per contact and step from the contact law itself:
//!
//! - normal damping −(F_n − F_el) v_n dt (with the F_n ≥ 0 clamp this includes the elastic
//!   energy the clamp withholds on separation);
//! - tangential damping γ_t |v_t|² dt while the spring sticks;
//! - sliding: the capped force's work −F_t · v_t dt less the spring's change, so a sliding contact
//!   books exactly what leaves it;
//! - rolling resistance −M · ω dt (own-spin, per grain or clump) or −M · (ω_i − ω_j) dt (CDT);
//! - the incremental spring's stiffness change: k_t ∝ √δ changes at fixed spring force, which
//!   moves U_t by −U_t (dk_t/k_t) = −U_t δ̇/(2δ) dt without any work; booked, not an error, and of
//!   either sign.
//!
//! The rates use the step's half-kicked velocities (those the contact law sees), so every term is
//! a midpoint rule; what is left, R, is the integrator's error (and the stored energy of contacts
//! that open between two steps) and must shrink as dt does.
//!
//! Off by default: the books cost a few flops per contact, paid only by runs that start them.

use super::super::hertz_mindlin::ContactForce;
use super::super::parallel::{map_chunks, DisjointSlice};
use super::super::rigid_body::angular_velocity;
use super::super::vec3::{self, Vec3};
use super::Simulation;
use serde::{Deserialize, Serialize};

/// Energy put in or lost, summed over steps \[J\].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EnergyTerms {
    pub intruder_work: f64,
    pub wall_work: f64,
    pub normal_damping: f64,
    pub tangential_damping: f64,
    pub sliding: f64,
    pub rolling: f64,
    pub stiffness_change: f64,
}

impl EnergyTerms {
    pub(super) fn add(&mut self, other: &EnergyTerms) {
        self.intruder_work += other.intruder_work;
        self.wall_work += other.wall_work;
        self.normal_damping += other.normal_damping;
        self.tangential_damping += other.tangential_damping;
        self.sliding += other.sliding;
        self.rolling += other.rolling;
        self.stiffness_change += other.stiffness_change;
    }

    /// D: everything booked as lost (stiffness change included).
    pub fn dissipated(&self) -> f64 {
        self.normal_damping
            + self.tangential_damping
            + self.sliding
            + self.rolling
            + self.stiffness_change
    }
}

/// One step's booked terms and the elastic energy of its contacts, summed per chunk.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct StepEnergy {
    pub terms: EnergyTerms,
    pub elastic: f64,
}

impl StepEnergy {
    /// Books one contact evaluation. `relative_velocity` is the contact point's relative
    /// velocity at the full step (see [`Simulation::estimate_full_step_velocities`]),
    /// `previous_overlap` the overlap one step earlier, `spring_before2` the squared spring
    /// force after rotation and before the update, `spring_after` the stored spring force.
    ///
    /// Why the full step: in velocity Verlet a force evaluated at step n+1 acts on the half
    /// steps before and after it, so its exact work is F_{n+1} · v_{n+1} dt; the contact law's
    /// half-step velocity would leave an O(dt) error in every damping term.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(super) fn contact(
        &mut self,
        cf: &ContactForce,
        normal: Vec3,
        overlap: f64,
        previous_overlap: f64,
        relative_velocity: Vec3,
        spring_before2: f64,
        spring_after: Vec3,
        dt: f64,
    ) {
        let normal_velocity = vec3::dot(relative_velocity, normal);
        let tangential_velocity = vec3::axpy(relative_velocity, -normal_velocity, normal);
        self.elastic += 0.4 * cf.elastic_normal_force * overlap;
        self.terms.normal_damping -=
            (cf.normal_force - cf.elastic_normal_force) * normal_velocity * dt;
        let half_compliance = 0.5 / cf.tangential_stiffness;
        let stored_before = spring_before2 * half_compliance;
        let stored_after = vec3::norm2(spring_after) * half_compliance;
        self.elastic += stored_after;
        let tangential_work = vec3::dot(cf.tangential_force, tangential_velocity) * dt;
        if cf.sliding {
            self.terms.sliding -= tangential_work + (stored_after - stored_before);
        } else {
            self.terms.tangential_damping -= vec3::dot(
                vec3::sub(cf.tangential_force, spring_after),
                tangential_velocity,
            ) * dt;
        }
        // The spring kept its force while k_t ∝ √δ moved from its previous value: U_t changed
        // by |F_t|²/2 (1/k_now − 1/k_before) = U_t (√(δ/δ_before) − 1) without work.
        if previous_overlap > 0.0 && stored_before > 0.0 {
            self.terms.stiffness_change +=
                stored_before * ((overlap / previous_overlap).sqrt() - 1.0);
        }
    }

    pub(super) fn add(&mut self, other: &StepEnergy) {
        self.terms.add(&other.terms);
        self.elastic += other.elastic;
    }
}

/// The energies of one state \[J\].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EnergySnapshot {
    pub kinetic: f64,
    /// −Σ m g · x over the movable grains (clumps at their centre of mass).
    pub gravitational: f64,
    /// U of the contacts of the step that produced the state.
    pub elastic: f64,
}

/// The running books of a simulation (checkpointed with the run).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EnergyAccount {
    /// The state after the first booked step; terms are summed from the next one.
    pub start: Option<EnergySnapshot>,
    pub start_step: u64,
    pub terms: EnergyTerms,
    /// U of the last step's contacts.
    pub elastic_now: f64,
}

/// The balance W_int + W_walls + W_g = ΔK + ΔU + D + R over the booked steps \[J\].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EnergyBalance {
    pub steps: u64,
    pub gravity_work: f64,
    pub kinetic_change: f64,
    pub elastic_change: f64,
    pub terms: EnergyTerms,
    /// R = W_int + W_walls + W_g − ΔK − ΔU − D.
    pub residual: f64,
}

impl EnergyBalance {
    /// |R| / |W_int| (the measure the run is flagged on); NaN without intruder work.
    pub fn relative_residual(&self) -> f64 {
        if self.terms.intruder_work != 0.0 {
            self.residual.abs() / self.terms.intruder_work.abs()
        } else {
            f64::NAN
        }
    }

    /// |R| over the largest term that moved energy in or out (a scale for runs without an
    /// intruder, such as a lone collision).
    pub fn residual_fraction_of_largest_term(&self) -> f64 {
        let t = &self.terms;
        let largest = [
            t.intruder_work,
            t.wall_work,
            self.gravity_work,
            self.kinetic_change,
            self.elastic_change,
            t.dissipated(),
        ]
        .iter()
        .fold(0.0f64, |m, x| m.max(x.abs()));
        self.residual.abs() / largest.max(f64::MIN_POSITIVE)
    }
}

impl Simulation {
    /// Starts the books at the next step (resets any earlier ones).
    pub fn start_energy_accounting(&mut self) {
        self.energy = Some(EnergyAccount::default());
    }

    pub fn stop_energy_accounting(&mut self) {
        self.energy = None;
        self.full_step_velocity = Vec::new();
        self.full_step_spin = Vec::new();
    }

    pub fn energy_account(&self) -> Option<&EnergyAccount> {
        self.energy.as_ref()
    }

    pub(crate) fn set_energy_account(&mut self, account: Option<EnergyAccount>) {
        self.energy = account;
    }

    /// −Σ m g · x over movable grains, clumps at their centre of mass.
    pub fn gravitational_energy(&self) -> f64 {
        let g = self.numerics.gravity;
        let p = &self.particles;
        let mut total = 0.0;
        let body_of = self.clumps.as_ref().map(|c| &c.body_of[..]);
        for i in 0..p.len() {
            let member = body_of
                .and_then(|b| b.get(i))
                .is_some_and(|&b| b != super::super::clumps::NO_BODY);
            if !member && p.mass[i].is_finite() {
                total -= p.mass[i] * vec3::dot(g, p.position[i]);
            }
        }
        if let Some(c) = &self.clumps {
            for b in 0..c.bodies() {
                total -= c.mass[b] * vec3::dot(g, c.position[b]);
            }
        }
        total
    }

    /// The balance from the first booked step to now, if the books are open and have started.
    pub fn energy_balance(&self) -> Option<EnergyBalance> {
        let account = self.energy.as_ref()?;
        let start = account.start?;
        let t = account.terms;
        let gravity_work = start.gravitational - self.gravitational_energy();
        let kinetic_change = self.kinetic_energy() - start.kinetic;
        let elastic_change = account.elastic_now - start.elastic;
        let residual = t.intruder_work + t.wall_work + gravity_work
            - kinetic_change
            - elastic_change
            - t.dissipated();
        Some(EnergyBalance {
            steps: self.step_count - account.start_step,
            gravity_work,
            kinetic_change,
            elastic_change,
            terms: t,
            residual,
        })
    }

    /// Each grain's velocity and spin at the end of the coming step, extrapolated from the
    /// half-kicked state with the last step's forces (an O(dt²) estimate of the second half
    /// kick): the weights of the booked work.
    pub(super) fn estimate_full_step_velocities(&mut self, dt: f64, gravity: Vec3) {
        let n = self.particles.len();
        let p = &self.particles;
        self.full_step_velocity.resize(n, vec3::ZERO);
        self.full_step_spin.resize(n, vec3::ZERO);
        let velocities = DisjointSlice::new(&mut self.full_step_velocity);
        let spins = DisjointSlice::new(&mut self.full_step_spin);
        map_chunks(n, |range| {
            for i in range {
                // SAFETY: grain i belongs to this chunk only.
                let (v, w) = unsafe { (velocities.get(i), spins.get(i)) };
                if p.mass[i].is_finite() {
                    let a = vec3::axpy(gravity, 1.0 / p.mass[i], p.force[i]);
                    *v = vec3::axpy(p.velocity[i], 0.5 * dt, a);
                    *w = vec3::axpy(p.angular_velocity[i], 0.5 * dt / p.inertia[i], p.torque[i]);
                } else {
                    *v = p.velocity[i];
                    *w = p.angular_velocity[i];
                }
            }
        });
        if let Some(c) = &self.clumps {
            for b in 0..c.bodies() {
                let a = vec3::axpy(gravity, 1.0 / c.mass[b], c.force[b]);
                let v = vec3::axpy(c.velocity[b], 0.5 * dt, a);
                let momentum = vec3::axpy(c.momentum[b], 0.5 * dt, c.torque[b]);
                let omega = angular_velocity(c.orientation[b], momentum, c.inertia[b]);
                let first = c.first_member[b] as usize;
                for m in first..first + c.member_count[b] as usize {
                    self.full_step_velocity[m] = vec3::add(v, vec3::cross(omega, c.arm[m]));
                    self.full_step_spin[m] = omega;
                }
            }
        }
    }

    /// Adds a booked step (or, for the first, takes the starting state).
    pub(super) fn book_step(&mut self, step: StepEnergy) {
        let starting = self.energy.as_ref().is_some_and(|a| a.start.is_none());
        let snapshot = starting.then(|| EnergySnapshot {
            kinetic: self.kinetic_energy(),
            gravitational: self.gravitational_energy(),
            elastic: step.elastic,
        });
        let step_count = self.step_count;
        let Some(account) = self.energy.as_mut() else {
            return;
        };
        if let Some(s) = snapshot {
            account.start = Some(s);
            account.start_step = step_count;
        } else {
            account.terms.add(&step.terms);
        }
        account.elastic_now = step.elastic;
    }
}
