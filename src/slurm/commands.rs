//! The Slurm client commands kphi uses — `sbatch --parsable`, `squeue`, `scontrol`, `scancel`,
//! `sacct` — through their stable text interfaces, and the sbatch script it writes.

use std::path::Path;
use std::process::Command;

#[derive(Clone, Debug, PartialEq)]
pub struct SlurmCommands {
    pub sbatch: String,
    pub squeue: String,
    pub scontrol: String,
    pub scancel: String,
    pub sacct: String,
}

impl Default for SlurmCommands {
    fn default() -> Self {
        SlurmCommands {
            sbatch: "sbatch".into(),
            squeue: "squeue".into(),
            scontrol: "scontrol".into(),
            scancel: "scancel".into(),
            sacct: "sacct".into(),
        }
    }
}

/// What `scontrol show config` says of the site's limits.
#[derive(Clone, Debug, PartialEq)]
pub struct SlurmConfig {
    pub max_array_size: usize,
    pub max_job_count: usize,
    pub kill_wait_s: f64,
}

impl Default for SlurmConfig {
    /// Slurm's own defaults.
    fn default() -> Self {
        SlurmConfig {
            max_array_size: 1001,
            max_job_count: 10_000,
            kill_wait_s: 30.0,
        }
    }
}

fn run(program: &str, args: &[&str]) -> Result<String, String> {
    let output = Command::new(program)
        .args(args)
        .output()
        .map_err(|e| format!("cannot run {program}: {e}"))?;
    if !output.status.success() {
        return Err(format!(
            "{program} {} failed ({}): {}",
            args.join(" "),
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        ));
    }
    Ok(String::from_utf8_lossy(&output.stdout).into_owned())
}

/// Job states after which a task runs no more.
pub fn is_terminal(state: &str) -> bool {
    matches!(
        state,
        "COMPLETED"
            | "FAILED"
            | "CANCELLED"
            | "TIMEOUT"
            | "OUT_OF_MEMORY"
            | "NODE_FAIL"
            | "PREEMPTED"
            | "BOOT_FAIL"
            | "DEADLINE"
            | "REVOKED"
            | "SPECIAL_EXIT"
    )
}

impl SlurmCommands {
    pub fn config(&self) -> Result<SlurmConfig, String> {
        let text = run(&self.scontrol, &["show", "config"])?;
        let mut config = SlurmConfig::default();
        for line in text.lines() {
            let Some((key, value)) = line.split_once('=') else {
                continue;
            };
            let (key, value) = (key.trim(), value.trim());
            let number = value
                .split_whitespace()
                .next()
                .and_then(|v| v.parse::<f64>().ok());
            match (key, number) {
                ("MaxArraySize", Some(v)) => config.max_array_size = v as usize,
                ("MaxJobCount", Some(v)) => config.max_job_count = v as usize,
                ("KillWait", Some(v)) => config.kill_wait_s = v,
                _ => {}
            }
        }
        Ok(config)
    }

    /// Submits a script; returns the array's job id.
    pub fn submit(&self, script: &Path, after: &[String]) -> Result<String, String> {
        let dependency =
            (!after.is_empty()).then(|| format!("--dependency=afterok:{}", after.join(":")));
        let mut args: Vec<&str> = vec!["--parsable"];
        if let Some(d) = &dependency {
            args.push(d);
            args.push("--kill-on-invalid-dep=yes");
        }
        let script = script.display().to_string();
        args.push(&script);
        let out = run(&self.sbatch, &args)?;
        let id = out
            .trim()
            .split(';')
            .next()
            .unwrap_or("")
            .trim()
            .to_string();
        if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
            return Err(format!("sbatch answered {:?}, not a job id", out.trim()));
        }
        Ok(id)
    }

    /// The states of an array's tasks Slurm still remembers: (task index, state).
    pub fn array_states(&self, array_id: &str) -> Result<Vec<(i64, String)>, String> {
        let out = run(
            &self.squeue,
            &["-h", "-r", "--states=all", "-j", array_id, "-o", "%K %T"],
        )
        .or_else(|e| {
            // squeue refuses an id it has forgotten: that is an empty answer, not an error.
            if e.contains("Invalid job id") {
                Ok(String::new())
            } else {
                Err(e)
            }
        })?;
        Ok(out
            .lines()
            .filter_map(|l| {
                let mut parts = l.split_whitespace();
                let task = parts.next()?.parse().ok()?;
                Some((task, parts.next()?.to_string()))
            })
            .collect())
    }

    /// One task's state from `scontrol show job` (while slurmctld remembers it), else `sacct`
    /// (where the site has accounting).
    pub fn task_state(&self, array_id: &str, task: i64) -> Option<String> {
        let id = format!("{array_id}_{task}");
        if let Ok(text) = run(&self.scontrol, &["show", "job", "-o", &id]) {
            if let Some(state) = text
                .split_whitespace()
                .find_map(|f| f.strip_prefix("JobState="))
            {
                return Some(state.to_string());
            }
        }
        let text = run(&self.sacct, &["-n", "-X", "-P", "-j", &id, "-o", "State"]).ok()?;
        text.lines()
            .next()
            .and_then(|l| l.split_whitespace().next())
            .map(str::to_string)
    }

    /// The array job id of a job named `name`, if Slurm knows one (a submission whose id was
    /// never recorded).
    pub fn find_by_name(&self, name: &str) -> Option<String> {
        let out = run(
            &self.squeue,
            &["-h", "--states=all", "--name", name, "-o", "%F"],
        )
        .ok()?;
        out.lines()
            .map(str::trim)
            .find(|l| !l.is_empty())
            .map(str::to_string)
    }

    pub fn cancel(&self, array_id: &str) -> Result<(), String> {
        run(&self.scancel, &[array_id]).map(|_| ())
    }
}

/// Settings of one array's script.
pub struct ScriptSettings<'a> {
    pub job_name: String,
    pub tasks: usize,
    pub throttle: Option<usize>,
    pub time_limit_s: f64,
    pub mem_bytes: i64,
    pub cpus_per_task: usize,
    pub partition: Option<&'a str>,
    pub account: Option<&'a str>,
    pub qos: Option<&'a str>,
    pub extra: &'a [String],
    pub log_dir: &'a Path,
    pub binary: &'a Path,
    pub manifest: &'a Path,
}

/// The sbatch script. Its last line `exec`s kphi, so Slurm's signals reach kphi itself.
pub fn render_script(s: &ScriptSettings) -> String {
    let mut lines = vec![
        "#!/bin/bash".to_string(),
        format!("#SBATCH --job-name={}", s.job_name),
        format!(
            "#SBATCH --array=0-{}{}",
            s.tasks.saturating_sub(1),
            s.throttle.map(|m| format!("%{m}")).unwrap_or_default()
        ),
        format!("#SBATCH --time={}", super::plan::slurm_time(s.time_limit_s)),
        format!("#SBATCH --mem={}M", (s.mem_bytes + (1 << 20) - 1) >> 20),
        format!("#SBATCH --cpus-per-task={}", s.cpus_per_task),
        "#SBATCH --ntasks=1".to_string(),
        format!(
            "#SBATCH --signal=B:USR1@{}",
            super::plan::SIGNAL_LEAD_SECONDS as u64
        ),
        format!("#SBATCH --output={}/%x_%a.out", s.log_dir.display()),
    ];
    for (flag, value) in [
        ("partition", s.partition),
        ("account", s.account),
        ("qos", s.qos),
    ] {
        if let Some(v) = value {
            lines.push(format!("#SBATCH --{flag}={v}"));
        }
    }
    for arg in s.extra {
        lines.push(format!("#SBATCH {arg}"));
    }
    lines.push(String::new());
    lines.push(
        "# Written by `kphi slurm submit`; the manifest says what each array task runs.".into(),
    );
    lines.push(format!(
        "exec {} run-task --manifest {} --task \"$SLURM_ARRAY_TASK_ID\"",
        shell_quote(&s.binary.display().to_string()),
        shell_quote(&s.manifest.display().to_string())
    ));
    lines.join("\n") + "\n"
}

fn shell_quote(text: &str) -> String {
    if text
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || "/._-+=:".contains(c))
    {
        text.to_string()
    } else {
        format!("'{}'", text.replace('\'', "'\\''"))
    }
}
