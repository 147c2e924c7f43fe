//! The gather's pair sums without a branch per pair (AVX2). A grain visits its pairs in the
//! scalar gather's order — its CSR row, then its transposed pairs — and each pair's terms are
//! computed whether or not the pair touches; a lane blend on `overlap > 0` then keeps the sum
//! with the term or the sum without it. Each kept sum is the scalar loop's own `x + y` (IEEE
//! addition and multiplication round alike in a lane and in a scalar register; no FMA), so the
//! results are bitwise the scalar loop's, while the contact test — as unpredictable as the
//! bed's contacts (64 % of listed pairs touch) and 39 % of the step's mispredicted branches
//! (callgrind `--branch-sim`, 10 000-grain bench bed, 2026-12-25) — no longer steers the loop.
//! Clump members keep the scalar loop: their rolling lever needs the partner's position.

use super::super::parallel::TrustedSlice;
use super::super::vec3::Vec3;
use super::PairOutput;
use std::arch::x86_64::*;

/// One grain's sums over its pairs, as the scalar gather accumulates them.
pub(super) struct PairSums {
    pub force: Vec3,
    pub torque: Vec3,
    pub rolling_capacity: f64,
    pub cdt_torque: Vec3,
}

/// The running sums: lanes force x, y, z and the rolling capacity; torque x, y, z (lane 3
/// unused); CDT torque x, y, z (lane 3 unused).
struct Sums {
    force_capacity: __m256d,
    torque: __m256d,
    cdt: __m256d,
}

/// Adds pair `q`'s terms (force times `sign`, −lever × moment, μ_r F_el lever, the CDT torque
/// times `sign`) where its overlap is positive, as `gather`'s `pair_term!`.
#[inline(always)]
unsafe fn add_pair<const CDT: bool>(
    sums: &mut Sums,
    q: usize,
    sign: f64,
    radius: f64,
    rolling_friction: f64,
    outputs: TrustedSlice<PairOutput>,
    rolling_pairs: TrustedSlice<Vec3>,
) {
    let out = &outputs[q] as *const PairOutput as *const f64;
    // PairOutput is eight f64 in one line: force, moment, elastic normal force, overlap.
    let force_moment_x = _mm256_load_pd(out);
    let moment_elastic = _mm256_loadu_pd(out.add(3));
    let elastic_normal_force = *out.add(6);
    let overlap = *out.add(7);
    let touching = _mm256_cmp_pd::<_CMP_GT_OQ>(_mm256_set1_pd(overlap), _mm256_setzero_pd());
    let lever = radius - 0.5 * overlap;
    let capacity = rolling_friction * elastic_normal_force * lever;
    let force_term = _mm256_blend_pd::<0b1000>(
        _mm256_mul_pd(force_moment_x, _mm256_set1_pd(sign)),
        _mm256_set1_pd(capacity),
    );
    let force_capacity = _mm256_add_pd(sums.force_capacity, force_term);
    sums.force_capacity = _mm256_blendv_pd(sums.force_capacity, force_capacity, touching);
    let torque = _mm256_add_pd(
        sums.torque,
        _mm256_mul_pd(_mm256_set1_pd(-lever), moment_elastic),
    );
    sums.torque = _mm256_blendv_pd(sums.torque, torque, touching);
    if CDT {
        let t = rolling_pairs[q];
        let cdt = _mm256_add_pd(
            sums.cdt,
            _mm256_mul_pd(_mm256_set_pd(0.0, t[2], t[1], t[0]), _mm256_set1_pd(sign)),
        );
        sums.cdt = _mm256_blendv_pd(sums.cdt, cdt, touching);
    }
}

/// Sums grain `i`'s pair terms: the pairs of `row` (i first) then those listed in
/// `transposed_pairs[transposed]` (i second, terms with the opposite sign).
///
/// # Safety
/// Every pair index used must be below the length of `outputs`, and of `rolling_pairs` when
/// `CDT` (the step checked the list against its pairs and sized the buffers to them).
#[inline(always)]
pub(super) unsafe fn sum_pairs<const CDT: bool>(
    radius: f64,
    rolling_friction: f64,
    outputs: TrustedSlice<PairOutput>,
    rolling_pairs: TrustedSlice<Vec3>,
    row: std::ops::Range<usize>,
    transposed_pairs: TrustedSlice<u32>,
    transposed: std::ops::Range<usize>,
) -> PairSums {
    let mut sums = Sums {
        force_capacity: _mm256_setzero_pd(),
        torque: _mm256_setzero_pd(),
        cdt: _mm256_setzero_pd(),
    };
    for q in row {
        add_pair::<CDT>(
            &mut sums,
            q,
            1.0,
            radius,
            rolling_friction,
            outputs,
            rolling_pairs,
        );
    }
    for t in transposed {
        add_pair::<CDT>(
            &mut sums,
            transposed_pairs[t] as usize,
            -1.0,
            radius,
            rolling_friction,
            outputs,
            rolling_pairs,
        );
    }
    let mut force_capacity = [0.0; 4];
    let mut torque = [0.0; 4];
    let mut cdt = [0.0; 4];
    _mm256_storeu_pd(force_capacity.as_mut_ptr(), sums.force_capacity);
    _mm256_storeu_pd(torque.as_mut_ptr(), sums.torque);
    _mm256_storeu_pd(cdt.as_mut_ptr(), sums.cdt);
    PairSums {
        force: [force_capacity[0], force_capacity[1], force_capacity[2]],
        torque: [torque[0], torque[1], torque[2]],
        rolling_capacity: force_capacity[3],
        cdt_torque: [cdt[0], cdt[1], cdt[2]],
    }
}
