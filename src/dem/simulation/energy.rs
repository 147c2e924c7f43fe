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
//! Every velocity-dependent term is weighted by the velocities and spins the step's second
//! half kick leaves. In velocity Verlet a force F_{n+1} acts on the half steps either side of
//! step n+1, and ½m(v_{n+3/2}² − v_{n+1/2}²)-type sums telescope to F_{n+1} · v_{n+1} dt exactly,
//! so each dissipative force is booked with exactly the kinetic energy it removes. A listed
//! pair's dissipative forces ([`ContactDissipation`]) come from a 32-byte record its pair pass
//! leaves ([`PairDissipation`]: the normal damping force and the tangential dissipative force)
//! and whether it slid, and are booked by a pass of their own over the pairs once every grain and
//! body is kicked
//! ([`Simulation::book_pair_dissipation`]): each contact once, its data read in pair order. A
//! boundary contact and a grain's rolling torque are summed per grain as the coefficients of its
//! velocity and spin ([`DissipationWeights`]) and booked after its kick (clump members after
//! their body's). What is left, R, is the elastic
//! forces' work less ΔU (the integrator's error, and the stored energy of contacts that open
//! between two steps) and must shrink as dt does.
//!
//! Off by default: the books cost a few flops per contact, paid only by runs that start them.

use super::super::hertz_mindlin::ContactForce;
use super::super::parallel::{map_chunks, TrustedSlice, REDUCTION_CHUNK};
use super::super::vec3::{self, Vec3};
use super::pair_contacts::TrustedParticles;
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
    /// Books what one contact evaluation stores, whatever the velocities: its elastic energy,
    /// the stiffness-change term and a sliding spring's change. `previous_overlap` is the
    /// overlap one step earlier, `spring_before2` the squared spring force after rotation and
    /// before the update, `spring_after` the stored spring force. The work of its dissipative
    /// forces is booked after the kick ([`DissipationWeights::book`]).
    #[inline(always)]
    pub(super) fn contact_stored(
        &mut self,
        cf: &ContactForce,
        overlap: f64,
        previous_overlap: f64,
        spring_before2: f64,
        spring_after: Vec3,
    ) {
        self.elastic += 0.4 * cf.elastic_normal_force * overlap;
        let half_compliance = 0.5 / cf.tangential_stiffness;
        let stored_before = spring_before2 * half_compliance;
        let stored_after = vec3::norm2(spring_after) * half_compliance;
        self.elastic += stored_after;
        if cf.sliding {
            // The capped force's work less the spring's change is what leaves a sliding contact.
            self.terms.sliding -= stored_after - stored_before;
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

/// What the books take from a listed contact's pair pass, in half a cache line: F_n − F_el, and
/// the tangential force less the spring after the step (damping while sticking) or, while
/// sliding, the capped force itself — computed there as `(n̂ × F_t) × n̂` from the stored moment
/// and spring, exactly as the books once did after reading back the pair's output line and
/// history (96 bytes a contact, most of the books' time in cache misses). The pair pass packs
/// the records contact after contact from its chunk's first slot, so the books stream them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(32))]
pub(super) struct PairDissipation {
    pub tangential: Vec3,
    pub normal_damping: f64,
}

impl PairDissipation {
    /// From what the pair pass stores: the moment n̂ × F_t, the spring after the step, the
    /// normal, F_n − F_el and whether the contact slid.
    #[inline(always)]
    pub(super) fn of(
        moment: Vec3,
        normal: Vec3,
        spring_after: Vec3,
        normal_damping: f64,
        sliding: bool,
    ) -> Self {
        // F_t ⟂ n̂, so (n̂ × F_t) × n̂ = F_t: exactly zero where the law gave none.
        let tangential_force = vec3::cross(moment, normal);
        PairDissipation {
            tangential: if sliding {
                tangential_force
            } else {
                vec3::sub(tangential_force, spring_after)
            },
            normal_damping,
        }
    }
}

/// The dissipative forces of one contact, on its first grain \[N\]: normal damping
/// (F_n − F_el) n̂; the tangential force less the spring's (damping while sticking) or, while
/// sliding, the capped force itself; and n̂ × that tangential force, which each grain's spin
/// meets with its own lever.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct ContactDissipation {
    pub normal: Vec3,
    pub tangential: Vec3,
    pub moment: Vec3,
    pub sliding: bool,
}

impl ContactDissipation {
    /// A listed pair's, from the record its pair pass left and its normal (recomputed exactly
    /// as the pair pass did).
    #[inline(always)]
    pub(super) fn of_pair(record: &PairDissipation, normal: Vec3, sliding: bool) -> Self {
        ContactDissipation {
            normal: vec3::scale(normal, record.normal_damping),
            tangential: record.tangential,
            moment: vec3::cross(normal, record.tangential),
            sliding,
        }
    }

    #[inline(always)]
    pub(super) fn of(cf: &ContactForce, normal: Vec3, spring_after: Vec3) -> ContactDissipation {
        let tangential = if cf.sliding {
            cf.tangential_force
        } else {
            vec3::sub(cf.tangential_force, spring_after)
        };
        ContactDissipation {
            normal: vec3::scale(normal, cf.normal_force - cf.elastic_normal_force),
            tangential,
            moment: vec3::cross(normal, tangential),
            sliding: cf.sliding,
        }
    }
}

/// One grain's share of the step's dissipation, per kind, as the coefficients of its
/// end-of-step velocity v and spin ω: the kind books −(F · v + M · ω) dt. A contact's relative
/// velocity is v_i − v_j − (l_i ω_i + l_j ω_j) × n̂ (less a surface's velocity), so its force f
/// enters grain i as F = f, M = −l_i n̂ × f and grain j as F = −f, M = −l_j n̂ × f.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct DissipationWeights {
    normal_force: Vec3,
    tangential_force: Vec3,
    tangential_moment: Vec3,
    sliding_force: Vec3,
    sliding_moment: Vec3,
    rolling_moment: Vec3,
}

impl DissipationWeights {
    /// Adds a contact seen from one of its grains: `sign` +1 for the force's own grain, −1 for
    /// the other; `lever` that grain's distance from its centre to the contact.
    #[inline(always)]
    pub(super) fn add_contact(&mut self, d: &ContactDissipation, sign: f64, lever: f64) {
        self.normal_force = vec3::axpy(self.normal_force, sign, d.normal);
        if d.sliding {
            self.sliding_force = vec3::axpy(self.sliding_force, sign, d.tangential);
            self.sliding_moment = vec3::axpy(self.sliding_moment, -lever, d.moment);
        } else {
            self.tangential_force = vec3::axpy(self.tangential_force, sign, d.tangential);
            self.tangential_moment = vec3::axpy(self.tangential_moment, -lever, d.moment);
        }
    }

    /// A rolling torque applied to the grain (own-spin or its share of CDT pairs).
    #[inline(always)]
    pub(super) fn add_rolling(&mut self, torque: Vec3) {
        vec3::add_assign(&mut self.rolling_moment, torque);
    }

    /// Books the grain's dissipation with the velocity and spin its kick left.
    #[inline(always)]
    pub(super) fn book(&self, velocity: Vec3, spin: Vec3, dt: f64, terms: &mut EnergyTerms) {
        terms.normal_damping -= vec3::dot(self.normal_force, velocity) * dt;
        terms.tangential_damping -= (vec3::dot(self.tangential_force, velocity)
            + vec3::dot(self.tangential_moment, spin))
            * dt;
        terms.sliding -=
            (vec3::dot(self.sliding_force, velocity) + vec3::dot(self.sliding_moment, spin)) * dt;
        terms.rolling -= vec3::dot(self.rolling_moment, spin) * dt;
    }
}

/// A boundary's share of a contact's dissipation that its own prescribed velocity u carries:
/// the relative velocity holds −u, so each kind books +f · u dt, known before the kick.
#[inline(always)]
pub(super) fn book_surface_velocity(
    d: &ContactDissipation,
    surface_velocity: Vec3,
    dt: f64,
    terms: &mut EnergyTerms,
) {
    if surface_velocity == vec3::ZERO {
        return;
    }
    terms.normal_damping += vec3::dot(d.normal, surface_velocity) * dt;
    let tangential = vec3::dot(d.tangential, surface_velocity) * dt;
    if d.sliding {
        terms.sliding += tangential;
    } else {
        terms.tangential_damping += tangential;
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
        self.pair_sliding = Vec::new();
        self.pair_dissipation = Vec::new();
        self.member_dissipation = Vec::new();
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

    /// Books every listed contact's dissipation with the velocities and spins the step's kicks
    /// left (run after the gather and the bodies' kick): the pair's forces f on its first grain
    /// a and −f on b meet v_a − v_b, and its moment n̂ × f_t meets −(l_a ω_a + l_b ω_b). Pairs in
    /// chunk order, so the sum is the same for any thread count.
    pub(super) fn book_pair_dissipation(&self, dt: f64) -> EnergyTerms {
        let nl = &self.neighbours;
        // SAFETY: the step checked this list's members against the particle count and sized
        // the per-pair buffers to its pairs before the pair pass wrote them.
        let (p, first, second, overlaps, slid, records) = unsafe {
            (
                TrustedParticles::of(&self.particles),
                TrustedSlice::new(&nl.pair_first),
                TrustedSlice::new(&nl.pair_second),
                TrustedSlice::new(&self.pair_overlap),
                TrustedSlice::new(&self.pair_sliding),
                TrustedSlice::new(&self.pair_dissipation),
            )
        };
        let partial: Vec<EnergyTerms> = map_chunks(nl.len(), |range| {
            // The chunk's records, packed from its first slot in this same order.
            let first_record = range.start;
            // The chunk's contacts first, in pair order and without a branch on the contact
            // test (as unpredictable as the bed's contacts): the pairs apart book nothing, so
            // the sums below see the same terms in the same order.
            let mut contacts = [0u32; REDUCTION_CHUNK];
            let mut count = 0;
            for q in range {
                contacts[count] = q as u32;
                count += usize::from(!(overlaps[q] <= 0.0));
            }
            let mut booked = EnergyTerms::default();
            for (c, &q) in contacts[..count].iter().enumerate() {
                let q = q as usize;
                let overlap = overlaps[q];
                let (a, b) = (first[q] as usize, second[q] as usize);
                // The pair pass's normal, bit for bit (first minus second member).
                let d = vec3::sub(p.position[a], p.position[b]);
                let normal = vec3::scale(d, 1.0 / vec3::norm2(d).sqrt());
                let dissipation =
                    ContactDissipation::of_pair(&records[first_record + c], normal, slid[q]);
                let relative = vec3::sub(p.velocity[a], p.velocity[b]);
                let spin_sum = vec3::add(
                    vec3::scale(p.angular_velocity[a], p.radius[a] - 0.5 * overlap),
                    vec3::scale(p.angular_velocity[b], p.radius[b] - 0.5 * overlap),
                );
                booked.normal_damping -= vec3::dot(dissipation.normal, relative) * dt;
                let tangential = (vec3::dot(dissipation.tangential, relative)
                    - vec3::dot(dissipation.moment, spin_sum))
                    * dt;
                // The kind the contact did not book takes x − 0 = x (bitwise, −0 and NaN
                // included), so choosing the term instead of the sum leaves both sums exact
                // and the loop without a branch on sliding.
                let (sliding, sticking) = if dissipation.sliding {
                    (tangential, 0.0)
                } else {
                    (0.0, tangential)
                };
                booked.sliding -= sliding;
                booked.tangential_damping -= sticking;
            }
            booked
        });
        let mut total = EnergyTerms::default();
        for part in &partial {
            total.add(part);
        }
        total
    }

    /// Books each clump member's dissipation with the velocity and spin its body's kick left
    /// (members in chunk order, so the sum is the same for any thread count).
    pub(super) fn book_members(&self, dt: f64, terms: &mut EnergyTerms) {
        let Some(c) = &self.clumps else {
            return;
        };
        let p = &self.particles;
        let weights = &self.member_dissipation;
        let partial: Vec<EnergyTerms> = map_chunks(p.len(), |range| {
            let mut booked = EnergyTerms::default();
            for m in range {
                if c.body_of[m] != super::super::clumps::NO_BODY {
                    weights[m].book(p.velocity[m], p.angular_velocity[m], dt, &mut booked);
                }
            }
            booked
        });
        for part in &partial {
            terms.add(part);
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
