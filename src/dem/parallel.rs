//! Deterministic parallel helpers.
//!
//! Rayon's `sum`/`reduce` group floating-point additions differently from run to run (rayon#663),
//! so every global sum here goes through fixed-size chunks — their size never depends on the
//! thread count — combined serially in chunk order. Per-element writes use [`DisjointSlice`],
//! which hands out `&mut` to distinct indices from parallel tasks.

use rayon::prelude::*;

/// Chunk length of every deterministic reduction.
pub const REDUCTION_CHUNK: usize = 256;

/// Maps each fixed chunk of `0..n` (the index range of [`REDUCTION_CHUNK`] elements) to a value,
/// in parallel, and returns the values in chunk order: the scaffold of every per-grain, per-pair
/// and per-body pass whose partial results are combined serially afterwards.
pub fn map_chunks<T, F>(n: usize, body: F) -> Vec<T>
where
    T: Send,
    F: Fn(std::ops::Range<usize>) -> T + Sync + Send,
{
    (0..n.div_ceil(REDUCTION_CHUNK))
        .into_par_iter()
        .map(|c| body(c * REDUCTION_CHUNK..((c + 1) * REDUCTION_CHUNK).min(n)))
        .collect()
}

/// Sums `term(i)` over `0..n` in a thread-count–independent order.
pub fn deterministic_sum<const K: usize, F>(n: usize, term: F) -> [f64; K]
where
    F: Fn(usize) -> [f64; K] + Sync,
{
    let partial: Vec<[f64; K]> = map_chunks(n, |range| {
        let mut acc = [0.0; K];
        for i in range {
            let t = term(i);
            for k in 0..K {
                acc[k] += t[k];
            }
        }
        acc
    });
    let mut total = [0.0; K];
    for p in partial {
        for k in 0..K {
            total[k] += p[k];
        }
    }
    total
}

/// A slice whose elements may be mutated from several rayon tasks, each index by one task only.
pub struct DisjointSlice<'a, T> {
    pointer: *mut T,
    length: usize,
    _marker: std::marker::PhantomData<&'a mut [T]>,
}

unsafe impl<T: Send> Send for DisjointSlice<'_, T> {}
unsafe impl<T: Send> Sync for DisjointSlice<'_, T> {}

impl<'a, T> DisjointSlice<'a, T> {
    pub fn new(slice: &'a mut [T]) -> Self {
        DisjointSlice {
            pointer: slice.as_mut_ptr(),
            length: slice.len(),
            _marker: std::marker::PhantomData,
        }
    }
    /// # Safety
    /// No two live references may be obtained for the same index at the same time.
    #[inline(always)]
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn get(&self, index: usize) -> &mut T {
        assert!(index < self.length);
        &mut *self.pointer.add(index)
    }
}
