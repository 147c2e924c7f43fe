//! What a running job holds of its runner: its share of the cores (the thread budget) and of
//! the memory budget, given back on every exit path.

use super::*;

/// Shares the cores between running jobs: one thread each while more jobs wait than there are
/// cores and an idle worker could take one, else an equal share (as the queue drains, or when
/// every worker is busy: one worker's job gets every core). Pools change only at step
/// boundaries.
pub(super) struct ThreadBudget {
    pub(super) cores: usize,
    pub(super) workers: usize,
    pub(super) running: Mutex<Vec<(String, Arc<AtomicUsize>)>>,
}

impl ThreadBudget {
    pub(super) fn rebalance(&self, queued: i64) {
        let running = self.running.lock().unwrap();
        if running.is_empty() {
            return;
        }
        let share = if queued as usize >= self.cores && running.len() < self.workers {
            1
        } else {
            (self.cores / running.len()).max(1)
        };
        for (_, t) in running.iter() {
            t.store(share, Ordering::Relaxed);
        }
    }
}

/// A claimed job's share of the worker's resources (its place among the running jobs that
/// share the cores, its memory, the local running count), given back on every exit path.
pub(super) struct Slot<'a> {
    worker: &'a Worker,
    job_key: String,
    memory: i64,
}

impl<'a> Slot<'a> {
    pub(super) fn take(worker: &'a Worker, claim: &Claim, threads: Arc<AtomicUsize>) -> Slot<'a> {
        worker.local_running.fetch_add(1, Ordering::SeqCst);
        *worker.memory_in_use.lock().unwrap() += claim.estimated_memory;
        let job_key = claim.job_key.to_string();
        worker
            .budget
            .running
            .lock()
            .unwrap()
            .push((job_key.clone(), threads));
        Slot {
            worker,
            job_key,
            memory: claim.estimated_memory,
        }
    }
}

impl Drop for Slot<'_> {
    fn drop(&mut self) {
        let w = self.worker;
        w.budget
            .running
            .lock()
            .unwrap()
            .retain(|(k, _)| k != &self.job_key);
        *w.memory_in_use.lock().unwrap() -= self.memory;
        w.local_running.fetch_sub(1, Ordering::SeqCst);
    }
}
