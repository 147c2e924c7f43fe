//! What the step loop spends: wall time per kernel section, and the CPU time of the threads that
//! ran it. Jobs share a process, so the process's CPU clock says nothing about one job; each
//! simulation owns its thread pool, and every pool thread reads its own CPU clock.

use super::Simulation;

/// Wall time of each section of the step \[s\], summed over the steps so far.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SectionSeconds {
    /// First half kick and drift (and the rigid placement of clump members).
    pub drift: f64,
    /// Neighbour-list rebuilds, with their spatial sorts.
    pub neighbours: f64,
    /// The pair pass: force and history of every listed pair.
    pub pairs: f64,
    /// The per-grain gather: pair sums, walls, intruder, rolling torque, second half kick (and
    /// the clumps' kick).
    pub gather: f64,
    /// The energy books' passes after the kick (only while the books are open).
    pub books: f64,
    /// Totals, guards, the overlap sample and the periodic energy check.
    pub checks: f64,
    /// Handing each step to the simulation's pool thread and back.
    pub dispatch: f64,
}

impl SectionSeconds {
    pub const NAMES: [&'static str; 7] = [
        "drift",
        "neighbours",
        "pairs",
        "gather",
        "books",
        "checks",
        "dispatch",
    ];

    pub fn values(&self) -> [f64; 7] {
        [
            self.drift,
            self.neighbours,
            self.pairs,
            self.gather,
            self.books,
            self.checks,
            self.dispatch,
        ]
    }

    /// The sections measured inside the step (all but `dispatch`).
    pub(super) fn inside_step(&self) -> f64 {
        self.drift + self.neighbours + self.pairs + self.gather + self.books + self.checks
    }

    pub fn total(&self) -> f64 {
        self.values().iter().sum()
    }

    /// The time spent since `earlier` was read.
    pub fn since(&self, earlier: &SectionSeconds) -> SectionSeconds {
        SectionSeconds {
            drift: self.drift - earlier.drift,
            neighbours: self.neighbours - earlier.neighbours,
            pairs: self.pairs - earlier.pairs,
            gather: self.gather - earlier.gather,
            books: self.books - earlier.books,
            checks: self.checks - earlier.checks,
            dispatch: self.dispatch - earlier.dispatch,
        }
    }
}

/// CPU time consumed by the calling thread \[s\] (CLOCK_THREAD_CPUTIME_ID).
pub fn thread_cpu_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0.0;
    }
    ts.tv_sec as f64 + 1e-9 * ts.tv_nsec as f64
}

impl Simulation {
    /// Kernel wall time per section so far (this process only; not checkpointed).
    pub fn section_seconds(&self) -> SectionSeconds {
        self.section_seconds
    }

    /// CPU time of this simulation's own pool threads since they were started, including pools
    /// it replaced (`set_threads`). `None` on rayon's global pool, whose threads other work
    /// shares.
    pub fn pool_cpu_seconds(&self) -> Option<f64> {
        let pool = self.pool.as_ref()?;
        let per_thread = pool.broadcast(|_| thread_cpu_seconds());
        Some(self.retired_pool_cpu_seconds + per_thread.iter().sum::<f64>())
    }

    pub(super) fn retire_pool(&mut self) {
        if let Some(cpu) = self.pool_cpu_seconds() {
            self.retired_pool_cpu_seconds = cpu;
        }
    }
}

fn bytes_of<T>(v: &Vec<T>) -> usize {
    v.capacity() * std::mem::size_of::<T>()
}

impl Simulation {
    /// Bytes held by the kernel's per-grain and per-pair arrays (capacities, not lengths): the
    /// part of a job's memory that grows with its grains and contacts.
    pub fn tracked_bytes(&self) -> usize {
        let p = &self.particles;
        let grains = bytes_of(&p.id)
            + bytes_of(&p.position)
            + bytes_of(&p.velocity)
            + bytes_of(&p.angular_velocity)
            + bytes_of(&p.force)
            + bytes_of(&p.torque)
            + bytes_of(&p.radius)
            + bytes_of(&p.mass)
            + bytes_of(&p.inertia)
            + bytes_of(&p.reference_position);
        let n = &self.neighbours;
        let pairs = bytes_of(&n.pair_first)
            + bytes_of(&n.pair_second)
            + bytes_of(&n.history)
            + bytes_of(&n.row_start)
            + bytes_of(&n.transposed_start)
            + bytes_of(&n.transposed_pairs)
            + bytes_of(&self.pair_output)
            + bytes_of(&self.pair_overlap)
            + bytes_of(&self.pair_rolling_torque);
        let boundaries = self.wall_history.iter().map(bytes_of).sum::<usize>()
            + bytes_of(&self.intruder_history)
            + bytes_of(&self.boundary_contacts);
        grains + pairs + boundaries
    }
}
