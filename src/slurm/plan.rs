//! Packing dispatched jobs into array tasks (pure): jobs that share a bed go into one task,
//! which prepares the bed first; tasks aim at [`TASK_TARGET_SECONDS`] of predicted work (or a
//! fixed number of jobs); a bed group too big for one task is split — the bed and what fits
//! beside it in the first array, the rest of its jobs in a second array that waits for the
//! first (`--dependency=afterok`).

/// What packing needs to know of one job.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanJob {
    pub job_key: String,
    pub bed_key: Option<String>,
    pub is_bed: bool,
    pub predicted_seconds: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JobsPerTask {
    /// Pack by predicted time: tasks of about [`TASK_TARGET_SECONDS`], at most
    /// [`TASK_MAX_SECONDS`] unless one job alone is longer.
    Auto,
    Fixed(usize),
}

/// Tasks aim at this much predicted work (the cluster's ≈ 1 s per task start is then noise,
/// and a lost task loses little).
pub const TASK_TARGET_SECONDS: f64 = 30.0 * 60.0;
/// A bed group predicted longer than this is split across two arrays.
pub const TASK_MAX_SECONDS: f64 = 60.0 * 60.0;

/// Tasks as lists of indices into the planned jobs, in run order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Plan {
    pub first: Vec<Vec<usize>>,
    /// Tasks whose bed is prepared by a task of `first`.
    pub dependants: Vec<Vec<usize>>,
}

/// Groups: a bed in the plan with its dependants in the plan, every other job alone.
fn groups(jobs: &[PlanJob]) -> Vec<Vec<usize>> {
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut bed_group = std::collections::HashMap::new();
    for (i, job) in jobs.iter().enumerate() {
        if job.is_bed {
            bed_group.insert(job.job_key.clone(), groups.len());
            groups.push(vec![i]);
        }
    }
    for (i, job) in jobs.iter().enumerate() {
        if job.is_bed {
            continue;
        }
        match job.bed_key.as_ref().and_then(|b| bed_group.get(b)) {
            Some(&g) => groups[g].push(i),
            None => groups.push(vec![i]),
        }
    }
    groups
}

struct Packer<'a> {
    jobs: &'a [PlanJob],
    per_task: JobsPerTask,
    tasks: Vec<Vec<usize>>,
    seconds: f64,
}

impl Packer<'_> {
    fn fits(&self, extra: &[usize]) -> bool {
        let Some(current) = self.tasks.last() else {
            return false;
        };
        if current.is_empty() {
            return true;
        }
        match self.per_task {
            JobsPerTask::Fixed(k) => current.len() + extra.len() <= k,
            JobsPerTask::Auto => {
                let add: f64 = extra.iter().map(|&i| self.jobs[i].predicted_seconds).sum();
                self.seconds + add <= TASK_TARGET_SECONDS
            }
        }
    }
    fn place(&mut self, group: &[usize]) {
        if !self.fits(group) {
            self.tasks.push(Vec::new());
            self.seconds = 0.0;
        }
        self.tasks.last_mut().unwrap().extend_from_slice(group);
        self.seconds += group
            .iter()
            .map(|&i| self.jobs[i].predicted_seconds)
            .sum::<f64>();
    }
    /// Places jobs one at a time, each in the current task if it fits, else in a new one.
    fn place_each(&mut self, jobs: &[usize]) {
        for &i in jobs {
            self.place(&[i]);
        }
    }
}

/// Whether a group is too big for one task.
fn too_big(group: &[usize], jobs: &[PlanJob], per_task: JobsPerTask) -> bool {
    match per_task {
        JobsPerTask::Fixed(k) => group.len() > k.max(1),
        JobsPerTask::Auto => {
            group.len() > 1
                && group
                    .iter()
                    .map(|&i| jobs[i].predicted_seconds)
                    .sum::<f64>()
                    > TASK_MAX_SECONDS
        }
    }
}

pub fn pack(jobs: &[PlanJob], per_task: JobsPerTask) -> Plan {
    let per_task = match per_task {
        JobsPerTask::Fixed(0) => JobsPerTask::Fixed(1),
        other => other,
    };
    let mut first = Packer {
        jobs,
        per_task,
        tasks: Vec::new(),
        seconds: 0.0,
    };
    let mut second = Packer {
        jobs,
        per_task,
        tasks: Vec::new(),
        seconds: 0.0,
    };
    for group in groups(jobs) {
        if !too_big(&group, jobs, per_task) {
            first.place(&group);
            continue;
        }
        // The bed opens a task of its own in the first array with what fits beside it.
        first.tasks.push(Vec::new());
        first.seconds = 0.0;
        let mut rest = Vec::new();
        for (n, &i) in group.iter().enumerate() {
            if n == 0 || (rest.is_empty() && first.fits(&[i])) {
                first.place(&[i]);
            } else {
                rest.push(i);
            }
        }
        second.place_each(&rest);
        // The next group starts afresh: this task was sized for the bed group alone.
        first.tasks.push(Vec::new());
        first.seconds = 0.0;
    }
    let clean = |tasks: Vec<Vec<usize>>| tasks.into_iter().filter(|t| !t.is_empty()).collect();
    Plan {
        first: clean(first.tasks),
        dependants: clean(second.tasks),
    }
}

/// `--time auto`: the predicted work × 1.5, plus the signal lead and a checkpoint margin, at
/// least 5 minutes.
pub fn auto_time_limit(predicted_seconds: f64) -> f64 {
    (predicted_seconds * 1.5 + SIGNAL_LEAD_SECONDS + 120.0).max(300.0)
}

/// `--signal=B:USR1@300`: a task learns five minutes before its limit that it must stop.
pub const SIGNAL_LEAD_SECONDS: f64 = 300.0;

/// `--mem auto`: the largest job's estimate (they run one after another) × 1.25, plus 512 MiB
/// for the runtime and the scratch database.
pub fn auto_memory(largest_estimate: i64) -> i64 {
    (largest_estimate as f64 * 1.25) as i64 + (512 << 20)
}

/// Slurm's `--time` form, `D-HH:MM:SS`, rounded up to the minute.
pub fn slurm_time(seconds: f64) -> String {
    let minutes = (seconds / 60.0).ceil().max(1.0) as u64;
    let (days, rest) = (minutes / 1440, minutes % 1440);
    format!("{days}-{:02}:{:02}:00", rest / 60, rest % 60)
}

/// Parses a `--time` value: minutes, `HH:MM:SS`, `MM:SS`, `D-HH[:MM[:SS]]` (Slurm's forms).
pub fn parse_slurm_time(text: &str) -> Option<f64> {
    let (days, clock) = match text.split_once('-') {
        Some((d, c)) => (d.parse::<f64>().ok()?, c),
        None => (0.0, text),
    };
    let parts: Vec<f64> = clock
        .split(':')
        .map(|p| p.parse::<f64>().ok())
        .collect::<Option<_>>()?;
    let seconds = match (text.contains('-'), parts.as_slice()) {
        (false, [m]) => m * 60.0,
        (false, [m, s]) => m * 60.0 + s,
        (_, [h, m, s]) => h * 3600.0 + m * 60.0 + s,
        (true, [h]) => h * 3600.0,
        (true, [h, m]) => h * 3600.0 + m * 60.0,
        _ => return None,
    };
    let total = days * 86_400.0 + seconds;
    (total > 0.0 && total.is_finite()).then_some(total)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(key: &str, bed: Option<&str>, is_bed: bool, seconds: f64) -> PlanJob {
        PlanJob {
            job_key: key.into(),
            bed_key: bed.map(Into::into),
            is_bed,
            predicted_seconds: seconds,
        }
    }

    #[test]
    fn a_bed_and_its_jobs_share_a_task_and_the_bed_runs_first() {
        let jobs = vec![
            job("b1", None, true, 60.0),
            job("b2", None, true, 60.0),
            job("j1", Some("b1"), false, 60.0),
            job("j2", Some("b2"), false, 60.0),
        ];
        let plan = pack(&jobs, JobsPerTask::Fixed(2));
        assert_eq!(plan.first, vec![vec![0, 2], vec![1, 3]]);
        assert!(plan.dependants.is_empty());
        // By time, all four fit one 30-minute task.
        assert_eq!(pack(&jobs, JobsPerTask::Auto).first, vec![vec![0, 2, 1, 3]]);
    }

    #[test]
    fn a_bed_group_too_big_for_a_task_is_split_across_two_arrays() {
        let mut jobs = vec![job("b", None, true, 600.0)];
        for i in 0..5 {
            jobs.push(job(&format!("j{i}"), Some("b"), false, 1200.0));
        }
        jobs.push(job("alone", Some("done-bed"), false, 100.0));
        let plan = pack(&jobs, JobsPerTask::Auto);
        // The bed (10 min) and one 20-min job make 30 min; the four others go to the second
        // array, one to a task (two would exceed the 30-min target).
        assert_eq!(plan.first, vec![vec![0, 1], vec![6]]);
        assert_eq!(plan.dependants, vec![vec![2], vec![3], vec![4], vec![5]]);
        let fixed = pack(&jobs, JobsPerTask::Fixed(2));
        assert_eq!(fixed.first, vec![vec![0, 1], vec![6]]);
        assert_eq!(fixed.dependants, vec![vec![2, 3], vec![4, 5]]);
    }

    #[test]
    fn time_limits_and_slurm_time_forms() {
        assert_eq!(slurm_time(59.0), "0-00:01:00");
        assert_eq!(slurm_time(3601.0), "0-01:01:00");
        assert_eq!(slurm_time(90_000.0), "1-01:00:00");
        assert_eq!(parse_slurm_time("90"), Some(5400.0));
        assert_eq!(parse_slurm_time("1:30:00"), Some(5400.0));
        assert_eq!(parse_slurm_time("2-00:00:00"), Some(172_800.0));
        assert_eq!(parse_slurm_time("1-12"), Some(129_600.0));
        assert_eq!(parse_slurm_time("soon"), None);
        assert_eq!(parse_slurm_time("0"), None);
        assert_eq!(auto_time_limit(0.0), 420.0);
        assert_eq!(auto_time_limit(3600.0), 5820.0);
    }
}
