//! Campaigns on a cluster through Slurm job arrays. The main database stays where the user runs
//! kphi; no compute node ever opens it. `submit` writes a manifest per array into a work
//! directory on the shared file system and marks its jobs `running` under
//! `external:slurm:<array>_<task>` leases; each array task (`kphi run-task`) runs its jobs on a
//! scratch database and sends home one result file and one completion record per job;
//! `collect` validates and ingests them, fenced by the attempt; `status`/`wait` reconcile with
//! Slurm's own view; `resubmit` and `cancel` act on what came back. Slurm is driven through its
//! client commands only (see `commands`).

pub mod collect;
pub mod commands;
pub mod manifest;
pub mod plan;
pub mod site;
pub mod submit;
pub mod task;

use crate::db::Db;
use std::collections::HashMap;

/// What a resubmission carries over: the jobs, and the larger limits granted after a task hit
/// its time or memory limit.
#[derive(Clone, Debug, Default)]
pub struct Resubmission {
    pub jobs: Vec<String>,
    pub min_time: HashMap<String, f64>,
    pub min_mem: HashMap<String, i64>,
    /// Jobs granted a doubled limit, and which.
    pub granted: Vec<(String, &'static str)>,
}

/// Requeues what `kphi slurm resubmit` asks for and works out the limits: a job whose last task
/// ended TIMEOUT (OUT_OF_MEMORY) gets twice that task's time (memory), once — after two such
/// ends in a row it gets what the cost model says.
pub fn prepare_resubmission(
    db: &mut Db,
    campaign: Option<&str>,
    failed: bool,
    lost: bool,
    interrupted: bool,
) -> Result<Resubmission, String> {
    let e = |e: crate::db::DbError| e.to_string();
    let now = db.now().map_err(e)?;
    let jobs = db
        .requeue_for_resubmit(campaign, failed, lost, interrupted, now)
        .map_err(e)?;
    let mut out = Resubmission::default();
    for key in &jobs {
        let history = db.dispatch_history(key).map_err(e)?;
        let state = |i: usize| history.get(i).and_then(|h| h.4.clone()).unwrap_or_default();
        if let Some((_, time, mem, _, _)) = history.first() {
            if state(0) == "TIMEOUT" && state(1) != "TIMEOUT" {
                out.min_time.insert(key.clone(), 2.0 * time);
                out.granted.push((key.clone(), "time"));
            }
            if state(0) == "OUT_OF_MEMORY" && state(1) != "OUT_OF_MEMORY" {
                out.min_mem.insert(key.clone(), 2 * mem);
                out.granted.push((key.clone(), "memory"));
            }
        }
    }
    out.jobs = jobs;
    Ok(out)
}

/// The array ids with attempts still out in a campaign (for `cancel`).
pub fn open_arrays(db: &Db, campaign: Option<&str>) -> Result<Vec<String>, String> {
    let mut ids: Vec<String> = db
        .open_dispatches(campaign)
        .map_err(|e| e.to_string())?
        .into_iter()
        .filter(|d| !d.closed)
        .filter_map(|d| d.array_id)
        .filter(|id| !id.is_empty())
        .collect();
    ids.sort();
    ids.dedup();
    Ok(ids)
}
