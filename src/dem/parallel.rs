//! Deterministic parallel helpers.
//!
//! Rayon's `sum`/`reduce` group floating-point additions differently from run to run (rayon#663),
//! so every global sum here goes through fixed-size chunks — their size never depends on the
//! thread count — combined serially in chunk order. Per-element writes use [`DisjointSlice`],
//! which hands out `&mut` to distinct indices from parallel tasks.

use rayon::prelude::*;
use std::cell::Cell;

thread_local! {
    /// Set while a one-thread simulation steps on its caller's thread: the passes run as plain
    /// loops, with the same chunks in the same order, so results are bitwise those of a pool.
    static SEQUENTIAL: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f` with every helper of this module sequential on the calling thread (no hand-off to a
/// pool thread and back at each step: measured 8 % of a one-thread `reduced` penetration on a
/// loaded machine).
pub fn run_sequential<R>(f: impl FnOnce() -> R) -> R {
    let before = SEQUENTIAL.with(|s| s.replace(true));
    let result = f();
    SEQUENTIAL.with(|s| s.set(before));
    result
}

fn sequential() -> bool {
    SEQUENTIAL.with(|s| s.get())
}

/// `(0..n).map(f).collect()`, in parallel unless [`run_sequential`] is active; the order of the
/// result is the index order either way.
pub fn map_collect<T, F>(n: usize, f: F) -> Vec<T>
where
    T: Send,
    F: Fn(usize) -> T + Sync + Send,
{
    if sequential() {
        (0..n).map(f).collect()
    } else {
        (0..n).into_par_iter().map(f).collect()
    }
}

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
    map_collect(n.div_ceil(REDUCTION_CHUNK), |c| {
        body(c * REDUCTION_CHUNK..((c + 1) * REDUCTION_CHUNK).min(n))
    })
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

/// A read-only slice whose indexing skips the bounds check, for the per-pair passes: their
/// indices come from a neighbour list whose indices were checked once against the arrays
/// (`NeighbourList::check_indices`), so a check per load only costs instructions (≈ 14 % of
/// the step's, callgrind 2026-12-24).
#[derive(Clone, Copy)]
pub struct TrustedSlice<'a, T>(&'a [T]);

impl<'a, T> TrustedSlice<'a, T> {
    /// # Safety
    /// Every index the caller uses must be below `slice.len()`.
    pub unsafe fn new(slice: &'a [T]) -> Self {
        TrustedSlice(slice)
    }
}

impl<T> std::ops::Index<usize> for TrustedSlice<'_, T> {
    type Output = T;
    #[inline(always)]
    fn index(&self, index: usize) -> &T {
        debug_assert!(index < self.0.len());
        // SAFETY: the constructor's contract.
        unsafe { self.0.get_unchecked(index) }
    }
}

impl<T> DisjointSlice<'_, T> {
    pub fn len(&self) -> usize {
        self.length
    }

    pub fn is_empty(&self) -> bool {
        self.length == 0
    }

    /// [`DisjointSlice::get`] without the bounds check.
    /// # Safety
    /// As for `get`, and `index` must be below the slice's length.
    #[inline(always)]
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn get_unchecked(&self, index: usize) -> &mut T {
        debug_assert!(index < self.length);
        &mut *self.pointer.add(index)
    }
}
