//! The pair pass four contacts at a time (AVX2 f64×4) for beds of identical grains: the same
//! contact law, each lane doing the scalar law's operations in the scalar law's order, so every
//! bit is the scalar pass's. IEEE addition, multiplication, division and square root are
//! correctly rounded in a vector lane as in a scalar register; no multiply is fused with an add
//! (Rust never contracts, and no FMA intrinsic is used). The relative-CDT rolling torque, the
//! books' stored-energy terms and the overlap statistic are lane arithmetic too (the scalar
//! bookkeeping spent ≈ 10–13 % of a penetration step on them); what is summed or stored — outputs,
//! energy sums, statistics — runs per contact in pair order after each group of four, as the
//! scalar pass does it, so the sums see the same terms in the same order.
//!
//! Pairs apart are handled as they come; pairs in contact wait in a group of four, so the
//! lanes hold contacts only. The last group of a chunk is padded with copies of its first
//! contact, whose results are dropped.

use super::super::hertz_mindlin::ContactForce;
use super::super::parallel::{map_chunks, DisjointSlice, TrustedSlice};
use super::super::vec3::{self, Vec3};
use super::*;
use std::arch::x86_64::*;

/// The law's constants for identical grains, computed by the formulas of the scalar path this
/// pass stands in for (the uniform path's `0.5 r`, or the general path's `r r / (r + r)` when
/// rolling is `relative-cdt`), so that they are that path's bits.
#[derive(Clone, Copy)]
struct EqualGrainLaw {
    reach: f64,
    radius: f64,
    effective_radius: f64,
    effective_mass: f64,
    /// 1 / (1/I + 1/I), as the scalar pass forms it per pair.
    effective_inertia: f64,
    inverse_radius: f64,
    /// The general path's statistics divide by the smaller radius; the uniform path multiplies
    /// by the inverse radius.
    general_path: bool,
}

/// Up to four contacts waiting for the vector law.
struct Group {
    len: usize,
    pair: [usize; 4],
    first: [usize; 4],
    second: [usize; 4],
    d: [[f64; 4]; 3],
    dist2: [f64; 4],
}

/// What the vector law gives back, lane by lane.
#[derive(Default)]
struct LaneResults {
    overlap: [f64; 4],
    lever: [f64; 4],
    overlap_fraction: [f64; 4],
    history: [[f64; 4]; 3],
    normal_force: [f64; 4],
    elastic_normal_force: [f64; 4],
    normal_stiffness: [f64; 4],
    tangential_stiffness: [f64; 4],
    sliding: [f64; 4],
    tangential_force: [[f64; 4]; 3],
    force: [[f64; 4]; 3],
    moment: [[f64; 4]; 3],
    /// The CDT rolling torque (when the law is asked for it).
    rolling: [[f64; 4]; 3],
    /// The books' stored-energy terms (when asked for): 0.4 F_el δ, the spring's energy after
    /// the step, its change, and the stiffness-change term with the lanes where it applies.
    elastic_energy: [f64; 4],
    spring_energy: [f64; 4],
    spring_energy_change: [f64; 4],
    stiffness_change: [f64; 4],
    stiffness_change_applies: [f64; 4],
    /// The books' tangential dissipative force (`PairDissipation::of`).
    dissipation_tangential: [[f64; 4]; 3],
}

type V = __m256d;
type V3 = [V; 3];

#[inline(always)]
unsafe fn splat(x: f64) -> V {
    _mm256_set1_pd(x)
}
#[inline(always)]
unsafe fn load(a: &[f64; 4]) -> V {
    _mm256_loadu_pd(a.as_ptr())
}
#[inline(always)]
unsafe fn store(a: &mut [f64; 4], v: V) {
    _mm256_storeu_pd(a.as_mut_ptr(), v)
}
#[inline(always)]
unsafe fn load3(a: &[[f64; 4]; 3]) -> V3 {
    [load(&a[0]), load(&a[1]), load(&a[2])]
}
#[inline(always)]
unsafe fn store3(a: &mut [[f64; 4]; 3], v: V3) {
    store(&mut a[0], v[0]);
    store(&mut a[1], v[1]);
    store(&mut a[2], v[2]);
}
/// Exact negation (the sign bit), as scalar `-x`.
#[inline(always)]
unsafe fn neg(x: V) -> V {
    _mm256_xor_pd(x, splat(-0.0))
}
/// `vec3::dot`: (a₀b₀ + a₁b₁) + a₂b₂.
#[inline(always)]
unsafe fn dot(a: V3, b: V3) -> V {
    _mm256_add_pd(
        _mm256_add_pd(_mm256_mul_pd(a[0], b[0]), _mm256_mul_pd(a[1], b[1])),
        _mm256_mul_pd(a[2], b[2]),
    )
}
/// `vec3::cross`.
#[inline(always)]
unsafe fn cross(a: V3, b: V3) -> V3 {
    [
        _mm256_sub_pd(_mm256_mul_pd(a[1], b[2]), _mm256_mul_pd(a[2], b[1])),
        _mm256_sub_pd(_mm256_mul_pd(a[2], b[0]), _mm256_mul_pd(a[0], b[2])),
        _mm256_sub_pd(_mm256_mul_pd(a[0], b[1]), _mm256_mul_pd(a[1], b[0])),
    ]
}
/// `vec3::axpy`: a + s b.
#[inline(always)]
unsafe fn axpy(a: V3, s: V, b: V3) -> V3 {
    [
        _mm256_add_pd(a[0], _mm256_mul_pd(s, b[0])),
        _mm256_add_pd(a[1], _mm256_mul_pd(s, b[1])),
        _mm256_add_pd(a[2], _mm256_mul_pd(s, b[2])),
    ]
}
#[inline(always)]
unsafe fn scale(a: V3, s: V) -> V3 {
    [
        _mm256_mul_pd(a[0], s),
        _mm256_mul_pd(a[1], s),
        _mm256_mul_pd(a[2], s),
    ]
}
#[inline(always)]
unsafe fn sub3(a: V3, b: V3) -> V3 {
    [
        _mm256_sub_pd(a[0], b[0]),
        _mm256_sub_pd(a[1], b[1]),
        _mm256_sub_pd(a[2], b[2]),
    ]
}
/// Lane-wise `if mask { yes } else { no }`.
#[inline(always)]
unsafe fn select(mask: V, yes: V, no: V) -> V {
    _mm256_blendv_pd(no, yes, mask)
}
#[inline(always)]
unsafe fn select3(mask: V, yes: V3, no: V3) -> V3 {
    [
        select(mask, yes[0], no[0]),
        select(mask, yes[1], no[1]),
        select(mask, yes[2], no[2]),
    ]
}

/// Gathers grain vectors of the group's lanes into lane-major form.
#[inline(always)]
unsafe fn lanes_of(values: &TrustedSlice<'_, Vec3>, grains: &[usize; 4]) -> V3 {
    let (a, b, c, d) = (
        values[grains[0]],
        values[grains[1]],
        values[grains[2]],
        values[grains[3]],
    );
    [
        _mm256_set_pd(d[0], c[0], b[0], a[0]),
        _mm256_set_pd(d[1], c[1], b[1], a[1]),
        _mm256_set_pd(d[2], c[2], b[2], a[2]),
    ]
}

/// `rotate_history`, `normal_law` and `hertz_mindlin` of the scalar pass on four contacts.
#[inline(always)]
unsafe fn contact_law<const CDT: bool, const ENERGY: bool>(
    law: &EqualGrainLaw,
    k: &Precomputed,
    group: &Group,
    velocity: &TrustedSlice<'_, Vec3>,
    spin: &TrustedSlice<'_, Vec3>,
    history: &[Vec3; 4],
    out: &mut LaneResults,
) {
    let dt = splat(k.dt);
    let zero = _mm256_setzero_pd();
    let d = load3(&group.d);
    let dist = _mm256_sqrt_pd(load(&group.dist2));
    let overlap = _mm256_sub_pd(splat(law.reach), dist);
    let normal = scale(d, _mm256_div_pd(splat(1.0), dist));
    let lever = _mm256_sub_pd(splat(law.radius), _mm256_mul_pd(splat(0.5), overlap));
    let (wi, wj) = (lanes_of(spin, &group.first), lanes_of(spin, &group.second));
    let spin_sum = [
        _mm256_add_pd(_mm256_mul_pd(wi[0], lever), _mm256_mul_pd(wj[0], lever)),
        _mm256_add_pd(_mm256_mul_pd(wi[1], lever), _mm256_mul_pd(wj[1], lever)),
        _mm256_add_pd(_mm256_mul_pd(wi[2], lever), _mm256_mul_pd(wj[2], lever)),
    ];
    let velocity_difference = sub3(
        lanes_of(velocity, &group.first),
        lanes_of(velocity, &group.second),
    );
    let relative = sub3(velocity_difference, cross(spin_sum, normal));
    // rotate_history(h, n, twist), twist = ½ (ω_i + ω_j)·n dt.
    let spin_total = [
        _mm256_add_pd(wi[0], wj[0]),
        _mm256_add_pd(wi[1], wj[1]),
        _mm256_add_pd(wi[2], wj[2]),
    ];
    let twist = _mm256_mul_pd(_mm256_mul_pd(splat(0.5), dot(spin_total, normal)), dt);
    let h0: V3 = [
        _mm256_set_pd(history[3][0], history[2][0], history[1][0], history[0][0]),
        _mm256_set_pd(history[3][1], history[2][1], history[1][1], history[0][1]),
        _mm256_set_pd(history[3][2], history[2][2], history[1][2], history[0][2]),
    ];
    let length2 = dot(h0, h0);
    let mut projected = axpy(h0, neg(dot(h0, normal)), normal);
    let twisted = axpy(projected, twist, cross(normal, projected));
    projected = select3(
        _mm256_cmp_pd::<_CMP_NEQ_UQ>(twist, zero),
        twisted,
        projected,
    );
    let projected_length2 = dot(projected, projected);
    let rescaled = scale(
        projected,
        _mm256_sqrt_pd(_mm256_div_pd(length2, projected_length2)),
    );
    let rotated = select3(
        _mm256_cmp_pd::<_CMP_GT_OQ>(projected_length2, zero),
        rescaled,
        [zero; 3],
    );
    let h = select3(_mm256_cmp_pd::<_CMP_EQ_OQ>(length2, zero), h0, rotated);
    // normal_law.
    let contact_radius = _mm256_sqrt_pd(_mm256_mul_pd(splat(law.effective_radius), overlap));
    let elastic_normal_force = _mm256_mul_pd(
        _mm256_mul_pd(splat(4.0 / 3.0 * k.youngs_gg), contact_radius),
        overlap,
    );
    let normal_stiffness = _mm256_mul_pd(splat(2.0 * k.youngs_gg), contact_radius);
    let tangential_stiffness = _mm256_mul_pd(splat(8.0 * k.shear_gg), contact_radius);
    let root_mass_radius = _mm256_sqrt_pd(_mm256_mul_pd(splat(law.effective_mass), contact_radius));
    let gamma_n = _mm256_mul_pd(splat(k.damping_gg.0), root_mass_radius);
    let normal_velocity = dot(relative, normal);
    let normal_force = _mm256_max_pd(
        _mm256_sub_pd(
            elastic_normal_force,
            _mm256_mul_pd(gamma_n, normal_velocity),
        ),
        zero,
    );
    // hertz_mindlin's tangential half.
    let gamma_t = _mm256_mul_pd(splat(k.damping_gg.1), root_mass_radius);
    let tangential_velocity = axpy(relative, neg(normal_velocity), normal);
    let elastic = axpy(
        h,
        _mm256_mul_pd(neg(tangential_stiffness), dt),
        tangential_velocity,
    );
    let trial = axpy(elastic, neg(gamma_t), tangential_velocity);
    let cap = _mm256_mul_pd(splat(k.grain_grain.sliding), normal_force);
    let magnitude2 = dot(trial, trial);
    let sliding = _mm256_cmp_pd::<_CMP_GT_OQ>(magnitude2, _mm256_mul_pd(cap, cap));
    let magnitude = _mm256_sqrt_pd(magnitude2);
    let capped = select3(
        _mm256_cmp_pd::<_CMP_GT_OQ>(magnitude, zero),
        scale(trial, _mm256_div_pd(cap, magnitude)),
        [zero; 3],
    );
    let tangential_force = select3(sliding, capped, trial);
    let new_history = select3(sliding, capped, elastic);

    store(&mut out.overlap, overlap);
    store(&mut out.lever, lever);
    // The scalar pass's statistic: the general path divides by the smaller radius, the
    // uniform path multiplies by the inverse radius.
    let overlap_fraction = if law.general_path {
        _mm256_div_pd(overlap, splat(law.radius.min(law.radius)))
    } else {
        _mm256_mul_pd(overlap, splat(law.inverse_radius))
    };
    store(&mut out.overlap_fraction, overlap_fraction);
    store3(&mut out.history, new_history);
    store(&mut out.normal_force, normal_force);
    store(&mut out.elastic_normal_force, elastic_normal_force);
    store(&mut out.normal_stiffness, normal_stiffness);
    store(&mut out.tangential_stiffness, tangential_stiffness);
    store(&mut out.sliding, sliding);
    store3(&mut out.tangential_force, tangential_force);
    store3(&mut out.force, axpy(tangential_force, normal_force, normal));
    let moment = cross(normal, tangential_force);
    store3(&mut out.moment, moment);
    if CDT {
        // The scalar pass's relative-CDT torque: −min(μ_r F_el R*, I* |ω_t| / dt) ω̂_t, zero
        // where ω_t is (I* is the same for every pair of identical grains).
        let w_rel = sub3(wi, wj);
        let w_t = axpy(w_rel, neg(dot(w_rel, normal)), normal);
        let w_t_len = _mm256_sqrt_pd(dot(w_t, w_t));
        let capacity = _mm256_mul_pd(
            _mm256_mul_pd(splat(k.grain_grain.rolling), elastic_normal_force),
            splat(law.effective_radius),
        );
        let stopping = _mm256_div_pd(_mm256_mul_pd(splat(law.effective_inertia), w_t_len), dt);
        let magnitude = min_as_scalar(capacity, stopping);
        let torque = scale(w_t, _mm256_div_pd(neg(magnitude), w_t_len));
        store3(
            &mut out.rolling,
            select3(
                _mm256_cmp_pd::<_CMP_GT_OQ>(w_t_len, zero),
                torque,
                [zero; 3],
            ),
        );
    }
    if ENERGY {
        // `PairDissipation::of`: (n̂ × F_t) × n̂, less the spring unless the contact slid.
        let stored_tangential = cross(moment, normal);
        store3(
            &mut out.dissipation_tangential,
            select3(
                sliding,
                stored_tangential,
                sub3(stored_tangential, new_history),
            ),
        );
        // `StepEnergy::contact_stored`'s per-contact values; the sums stay per contact, in order.
        let approach = dot(velocity_difference, normal);
        let previous_overlap = _mm256_add_pd(overlap, _mm256_mul_pd(dt, approach));
        store(
            &mut out.elastic_energy,
            _mm256_mul_pd(_mm256_mul_pd(splat(0.4), elastic_normal_force), overlap),
        );
        let half_compliance = _mm256_div_pd(splat(0.5), tangential_stiffness);
        // |h|² of the rotated spring, before the step's increment.
        let stored_before = _mm256_mul_pd(dot(h, h), half_compliance);
        let stored_after = _mm256_mul_pd(dot(new_history, new_history), half_compliance);
        store(&mut out.spring_energy, stored_after);
        store(
            &mut out.spring_energy_change,
            _mm256_sub_pd(stored_after, stored_before),
        );
        store(
            &mut out.stiffness_change,
            _mm256_mul_pd(
                stored_before,
                _mm256_sub_pd(
                    _mm256_sqrt_pd(_mm256_div_pd(overlap, previous_overlap)),
                    splat(1.0),
                ),
            ),
        );
        store(
            &mut out.stiffness_change_applies,
            _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_GT_OQ>(previous_overlap, zero),
                _mm256_cmp_pd::<_CMP_GT_OQ>(stored_before, zero),
            ),
        );
    }
}

/// `f64::min` of two numbers that are not NaN (a NaN state stops the run before it is
/// booked): `minpd` returns its second operand when the two compare equal, which for ±0 and a
/// positive number, the only ties here, is the same value.
#[inline(always)]
unsafe fn min_as_scalar(a: V, b: V) -> V {
    _mm256_min_pd(a, b)
}

#[inline(always)]
fn lane3(a: &[[f64; 4]; 3], l: usize) -> Vec3 {
    [a[0][l], a[1][l], a[2][l]]
}

impl Simulation {
    /// Whether [`Simulation::pair_pass_equal_grains`] stands in for the scalar pass: identical
    /// grains, a frictional grain–grain class, and the build's CPU level has AVX2.
    pub(super) fn vector_pair_pass_applies(&self, frictionless: bool) -> bool {
        self.vector_pair_pass && !frictionless && self.uniform_grains.is_some()
    }

    /// The scalar `pair_pass::<UNIFORM, DIAGNOSE, CDT, ENERGY, false>` (UNIFORM = !CDT, as the
    /// dispatch picks it) for identical grains, its law four contacts at a time.
    pub(super) fn pair_pass_equal_grains<
        const DIAGNOSE: bool,
        const CDT: bool,
        const ENERGY: bool,
    >(
        &mut self,
        k: &Precomputed,
    ) -> PassStats {
        let u = self.uniform_grains.expect("identical grains");
        let law = if CDT {
            // The general path's formulas (it runs CDT scenes), on equal radii and masses.
            let reach = u.radius + u.radius;
            EqualGrainLaw {
                reach,
                radius: u.radius,
                effective_radius: u.radius * u.radius / reach,
                effective_mass: 1.0 / (1.0 / u.mass + 1.0 / u.mass),
                effective_inertia: 1.0 / (1.0 / u.inertia + 1.0 / u.inertia),
                inverse_radius: 1.0 / u.radius,
                general_path: true,
            }
        } else {
            EqualGrainLaw {
                reach: 2.0 * u.radius,
                radius: u.radius,
                effective_radius: 0.5 * u.radius,
                effective_mass: 0.5 * u.mass,
                effective_inertia: 1.0 / (1.0 / u.inertia + 1.0 / u.inertia),
                inverse_radius: 1.0 / u.radius,
                general_path: false,
            }
        };
        let dt = k.dt;
        let n_pairs = self.neighbours.len();
        let particles = &self.particles;
        let nl = &mut self.neighbours;
        // SAFETY: the step checked this list (`check_indices`): members below the particle
        // count, pairs below the per-pair arrays' length.
        let (first, second, position, velocity, spin, mass, inertia) = unsafe {
            (
                TrustedSlice::new(&nl.pair_first),
                TrustedSlice::new(&nl.pair_second),
                TrustedSlice::new(&particles.position),
                TrustedSlice::new(&particles.velocity),
                TrustedSlice::new(&particles.angular_velocity),
                TrustedSlice::new(&particles.mass),
                TrustedSlice::new(&particles.inertia),
            )
        };
        let histories = DisjointSlice::new(&mut nl.history);
        let outputs = DisjointSlice::new(&mut self.pair_output);
        let overlaps = DisjointSlice::new(&mut self.pair_overlap);
        let rolling = DisjointSlice::new(&mut self.pair_rolling_torque);
        let slid = DisjointSlice::new(&mut self.pair_sliding);
        let dissipation = DisjointSlice::new(&mut self.pair_dissipation);
        let reach2 = law.reach * law.reach;
        let partial: Vec<PassStats> = map_chunks(n_pairs, |range| {
            let mut stats = PassStats::default();
            // The books' records are packed, contact after contact, from the chunk's first slot.
            let mut booked = range.start;
            let mut group = Group {
                len: 0,
                pair: [0; 4],
                first: [0; 4],
                second: [0; 4],
                d: [[0.0; 4]; 3],
                dist2: [0.0; 4],
            };
            let mut lanes = LaneResults::default();
            // The bookkeeping of the scalar pass, per contact in pair order.
            let mut finish = |group: &mut Group, stats: &mut PassStats, booked: &mut usize| {
                let real = group.len;
                for l in real..4 {
                    // Padding: a copy of the first contact, computed and dropped.
                    group.pair[l] = group.pair[0];
                    group.first[l] = group.first[0];
                    group.second[l] = group.second[0];
                    group.dist2[l] = group.dist2[0];
                    for a in 0..3 {
                        group.d[a][l] = group.d[a][0];
                    }
                }
                // SAFETY: each pair is handled by one chunk; the read copies are released
                // before the writes below.
                let springs: [Vec3; 4] =
                    std::array::from_fn(|l| unsafe { *histories.get_unchecked(group.pair[l]) });
                unsafe {
                    contact_law::<CDT, ENERGY>(
                        &law, k, group, &velocity, &spin, &springs, &mut lanes,
                    )
                };
                for l in 0..real {
                    let (q, i, j) = (group.pair[l], group.first[l], group.second[l]);
                    let overlap = lanes.overlap[l];
                    let cf = ContactForce {
                        normal_force: lanes.normal_force[l],
                        elastic_normal_force: lanes.elastic_normal_force[l],
                        tangential_force: lane3(&lanes.tangential_force, l),
                        normal_stiffness: lanes.normal_stiffness[l],
                        tangential_stiffness: lanes.tangential_stiffness[l],
                        sliding: lanes.sliding[l].to_bits() != 0,
                    };
                    let history = lane3(&lanes.history, l);
                    // SAFETY: pair q belongs to this chunk.
                    unsafe {
                        *histories.get_unchecked(q) = history;
                        *outputs.get_unchecked(q) = PairOutput {
                            force: lane3(&lanes.force, l),
                            moment: lane3(&lanes.moment, l),
                            elastic_normal_force: cf.elastic_normal_force,
                            overlap,
                        };
                        *overlaps.get_unchecked(q) = overlap;
                    }
                    if ENERGY {
                        // `StepEnergy::contact_stored`, its terms from the lanes.
                        let e = &mut stats.energy;
                        e.elastic += lanes.elastic_energy[l];
                        e.elastic += lanes.spring_energy[l];
                        if cf.sliding {
                            e.terms.sliding -= lanes.spring_energy_change[l];
                        }
                        if lanes.stiffness_change_applies[l].to_bits() != 0 {
                            e.terms.stiffness_change += lanes.stiffness_change[l];
                        }
                        unsafe {
                            *slid.get_unchecked(q) = cf.sliding;
                            *dissipation.get_unchecked(*booked) = energy::PairDissipation {
                                tangential: lane3(&lanes.dissipation_tangential, l),
                                normal_damping: cf.normal_force - cf.elastic_normal_force,
                            };
                        }
                    }
                    if ENERGY {
                        // The books' own contact test (`book_pair_dissipation`).
                        *booked += usize::from(!(overlap <= 0.0));
                    }
                    if CDT {
                        unsafe { *rolling.get_unchecked(q) = lane3(&lanes.rolling, l) };
                    }
                    stats.count(i, lanes.overlap_fraction[l], cf.sliding);
                    if DIAGNOSE {
                        let lever = lanes.lever[l];
                        let inv_m = 1.0 / mass[i] + 1.0 / mass[j];
                        stats.stiffness(
                            dt * dt * cf.normal_stiffness * inv_m,
                            dt * dt
                                * cf.tangential_stiffness
                                * (inv_m + lever * lever / inertia[i] + lever * lever / inertia[j]),
                        );
                    }
                }
                group.len = 0;
            };
            for q in range {
                let (i, j) = (first[q] as usize, second[q] as usize);
                let d = vec3::sub(position[i], position[j]);
                let dist2 = vec3::norm2(d);
                // Without a branch on the contact test (as unpredictable as the bed's contacts):
                // every pair is written into the group's next slot and the slot is kept (the
                // length grows) only for a contact; every pair's overlap is written 0 first, a
                // contact's then overwritten by `finish`. The same writes end in memory as with
                // the branch.
                let apart = dist2 >= reach2;
                let l = group.len;
                group.pair[l] = q;
                group.first[l] = i;
                group.second[l] = j;
                group.dist2[l] = dist2;
                for (lanes_of_axis, component) in group.d.iter_mut().zip(d) {
                    lanes_of_axis[l] = component;
                }
                group.len += usize::from(!apart);
                // SAFETY: pair q belongs to this chunk; `finish` reads its history only after
                // this reference is gone.
                unsafe {
                    *overlaps.get_unchecked(q) = 0.0;
                    outputs.get_unchecked(q).overlap = 0.0;
                    // A pair that has come apart forgets its spring: zeroed when apart and
                    // wound, kept otherwise (a −0 component of an apart pair included). The
                    // masked value is stored unconditionally: a plain store LLVM turns back
                    // into a branch on the contact test and a conditional store.
                    let history = histories.get_unchecked(q);
                    let wound = (history[0] != 0.0) | (history[1] != 0.0) | (history[2] != 0.0);
                    let keep = !(u64::from(apart & wound).wrapping_neg());
                    for component in history.iter_mut() {
                        let kept = f64::from_bits(component.to_bits() & keep);
                        std::ptr::write_volatile(component, kept);
                    }
                }
                if group.len == 4 {
                    finish(&mut group, &mut stats, &mut booked);
                }
            }
            if group.len > 0 {
                finish(&mut group, &mut stats, &mut booked);
            }
            stats
        });
        PassStats::combine(partial)
    }
}
