//! Failpoints for crash tests, read in every build from `KPHI_FAILPOINTS`, e.g.
//! `KPHI_FAILPOINTS="result-before-commit=kill"` or `"analysis=error"` (comma-separated). Unset,
//! a failpoint costs one atomic load. `kill` sends SIGKILL to this process (its attempt becomes
//! `lost`, as after an OOM kill or a power cut of the runner); `error` makes the attempt fail for
//! good where the point supports it, as a deterministic failure would.
//!
//! Points: `result-before-commit` (inside the result transaction, before commit),
//! `result-after-commit` (committed, before the worker acknowledges), `checkpoint-before-row`
//! (the checkpoint file is on disk, its database row not yet), `bed-before-publish` (a bed's
//! preparation ended and was checkpointed, the bed file not yet in place), `bed-before-commit`
//! (inside the prepared bed's transaction), `analysis` (a finished run, before its analysis;
//! supports `error`). The kernel's own write-then-rename of a checkpoint is not instrumented (`src/dem`
//! imports nothing of the crate).

use std::sync::OnceLock;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    Kill,
    Error,
}

fn points() -> &'static [(String, Action)] {
    static POINTS: OnceLock<Vec<(String, Action)>> = OnceLock::new();
    POINTS.get_or_init(|| {
        std::env::var("KPHI_FAILPOINTS")
            .unwrap_or_default()
            .split(',')
            .filter_map(|item| {
                let (name, action) = item.trim().split_once('=')?;
                let action = match action.trim() {
                    "kill" => Action::Kill,
                    "error" => Action::Error,
                    _ => return None,
                };
                Some((name.trim().to_string(), action))
            })
            .collect()
    })
}

/// Passes failpoint `name`: kills the process if so configured; returns true if the caller
/// should fail here (`error`).
pub fn hit(name: &str) -> bool {
    let points = points();
    if points.is_empty() {
        return false;
    }
    match points.iter().find(|(n, _)| n == name).map(|(_, a)| *a) {
        Some(Action::Kill) => {
            // SAFETY: signalling our own pid; SIGKILL does not return.
            unsafe {
                libc::kill(libc::getpid(), libc::SIGKILL);
            }
            false
        }
        Some(Action::Error) => true,
        None => false,
    }
}
