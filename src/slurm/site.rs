//! A site's Slurm defaults (`kphi-slurm.toml` beside the database, or `--site FILE`), merged
//! with the command line: the command line wins, then the file, then kphi's defaults. Unknown
//! keys and out-of-range values are errors naming the file, the key, the value and what is
//! allowed.

use super::plan::{parse_slurm_time, JobsPerTask};
use std::path::{Path, PathBuf};

/// `--time` / `--mem`: predicted from the cost model, or given.
#[derive(Clone, Debug, PartialEq)]
pub enum Limit<T> {
    Auto,
    Fixed(T),
}

/// Everything a submission needs to know of the site, resolved.
#[derive(Clone, Debug, PartialEq)]
pub struct SiteSettings {
    pub partition: Option<String>,
    pub account: Option<String>,
    pub qos: Option<String>,
    pub time: Limit<f64>,
    pub mem: Limit<i64>,
    pub cpus_per_task: usize,
    pub jobs_per_task: JobsPerTask,
    /// `%M` on the array: at most this many tasks at once.
    pub throttle: Option<usize>,
    pub sbatch_args: Vec<String>,
    /// The work directory on the shared file system.
    pub work_dir: Option<PathBuf>,
    pub checkpoint_interval_s: f64,
    /// The Slurm client commands (a site may wrap them).
    pub commands: super::commands::SlurmCommands,
    /// Where the values came from (for `--dry-run`).
    pub source: Option<PathBuf>,
}

impl Default for SiteSettings {
    fn default() -> Self {
        SiteSettings {
            partition: None,
            account: None,
            qos: None,
            time: Limit::Auto,
            mem: Limit::Auto,
            cpus_per_task: 1,
            jobs_per_task: JobsPerTask::Auto,
            throttle: None,
            sbatch_args: Vec::new(),
            work_dir: None,
            checkpoint_interval_s: 180.0,
            commands: Default::default(),
            source: None,
        }
    }
}

/// The longest `--time` accepted (a year: anything longer is a typo).
const MAX_TIME_SECONDS: f64 = 365.0 * 86_400.0;
const MAX_CPUS_PER_TASK: usize = 1024;

/// Parses `--time`: `auto` or a Slurm time.
pub fn parse_time(text: &str) -> Result<Limit<f64>, String> {
    if text == "auto" {
        return Ok(Limit::Auto);
    }
    match parse_slurm_time(text) {
        Some(t) if t <= MAX_TIME_SECONDS => Ok(Limit::Fixed(t)),
        _ => Err(format!(
            "time {text:?}: expected `auto`, minutes, HH:MM:SS or D-HH:MM:SS, at most 365 days"
        )),
    }
}

/// Parses `--mem`: `auto` or a size with Slurm's suffixes (K, M, G, T; bare numbers are MiB).
pub fn parse_mem(text: &str) -> Result<Limit<i64>, String> {
    if text == "auto" {
        return Ok(Limit::Auto);
    }
    let upper = text.trim().to_ascii_uppercase();
    let (digits, unit) = match upper.trim_end_matches('B').char_indices().last() {
        Some((i, c)) if c.is_ascii_alphabetic() => (&upper[..i], c),
        _ => (upper.trim_end_matches('B'), 'M'),
    };
    let scale: i64 = match unit {
        'K' => 1 << 10,
        'M' => 1 << 20,
        'G' => 1 << 30,
        'T' => 1 << 40,
        _ => 0,
    };
    match digits.parse::<f64>() {
        Ok(v) if scale > 0 && v > 0.0 && v * (scale as f64) < 1e16 => {
            Ok(Limit::Fixed((v * scale as f64) as i64))
        }
        _ => Err(format!(
            "mem {text:?}: expected `auto` or a size such as 4000M, 16G (bare numbers are MiB)"
        )),
    }
}

pub fn parse_jobs_per_task(text: &str) -> Result<JobsPerTask, String> {
    if text == "auto" {
        return Ok(JobsPerTask::Auto);
    }
    match text.parse::<usize>() {
        Ok(k) if (1..=10_000).contains(&k) => Ok(JobsPerTask::Fixed(k)),
        _ => Err(format!(
            "jobs-per-task {text:?}: expected `auto` or an integer in [1, 10000]"
        )),
    }
}

/// Reads a site file. Keys: partition, account, qos, time, mem, cpus_per_task, jobs_per_task,
/// throttle, sbatch_args (array of strings), work_dir (relative to the file), checkpoint_interval
/// (seconds), and the commands sbatch, squeue, scontrol, scancel, sacct.
pub fn read_site_file(path: &Path) -> Result<SiteSettings, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let doc: toml_edit::ImDocument<String> = text
        .parse()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let mut site = SiteSettings {
        source: Some(path.to_path_buf()),
        ..Default::default()
    };
    let at = |key: &str, why: String| format!("{}: key `{key}`: {why}", path.display());
    for (key, item) in doc.iter() {
        let string = || -> Result<String, String> {
            item.as_str()
                .map(str::to_string)
                .or_else(|| item.as_integer().map(|i| i.to_string()))
                .ok_or_else(|| {
                    at(
                        key,
                        format!("expected a string, found {}", item.type_name()),
                    )
                })
        };
        let count = |low: i64, high: i64| -> Result<usize, String> {
            match item.as_integer() {
                Some(v) if (low..=high).contains(&v) => Ok(v as usize),
                _ => Err(at(
                    key,
                    format!(
                        "{}: expected an integer in [{low}, {high}]",
                        item.to_string().trim()
                    ),
                )),
            }
        };
        match key {
            "partition" => site.partition = Some(string()?),
            "account" => site.account = Some(string()?),
            "qos" => site.qos = Some(string()?),
            "time" => site.time = parse_time(&string()?).map_err(|e| at(key, e))?,
            "mem" => site.mem = parse_mem(&string()?).map_err(|e| at(key, e))?,
            "cpus_per_task" => site.cpus_per_task = count(1, MAX_CPUS_PER_TASK as i64)?,
            "jobs_per_task" => {
                site.jobs_per_task = parse_jobs_per_task(&string()?).map_err(|e| at(key, e))?
            }
            "throttle" => site.throttle = Some(count(1, 1_000_000)?),
            "sbatch_args" => {
                let array = item
                    .as_array()
                    .ok_or_else(|| at(key, "expected an array of strings".into()))?;
                site.sbatch_args = array
                    .iter()
                    .map(|v| {
                        v.as_str()
                            .map(str::to_string)
                            .ok_or_else(|| at(key, "expected an array of strings".into()))
                    })
                    .collect::<Result<_, _>>()?;
            }
            "work_dir" => {
                let dir = PathBuf::from(string()?);
                site.work_dir = Some(if dir.is_absolute() {
                    dir
                } else {
                    path.parent().unwrap_or(Path::new(".")).join(dir)
                });
            }
            "checkpoint_interval" => {
                site.checkpoint_interval_s = match item.as_float().or(item.as_integer().map(|i| i as f64)) {
                    Some(v) if v > 0.0 && v <= 86_400.0 => v,
                    _ => return Err(at(key, format!("{}: expected seconds in (0, 86400]", item.to_string().trim()))),
                }
            }
            "sbatch" => site.commands.sbatch = string()?,
            "squeue" => site.commands.squeue = string()?,
            "scontrol" => site.commands.scontrol = string()?,
            "scancel" => site.commands.scancel = string()?,
            "sacct" => site.commands.sacct = string()?,
            other => {
                return Err(at(
                    other,
                    "unknown key (allowed: partition, account, qos, time, mem, cpus_per_task, jobs_per_task, throttle, sbatch_args, work_dir, checkpoint_interval, sbatch, squeue, scontrol, scancel, sacct)".into(),
                ))
            }
        }
    }
    Ok(site)
}

/// The site file to read: `--site FILE`, else `kphi-slurm.toml` beside the database if present.
pub fn site_file(explicit: Option<&Path>, db_path: &Path) -> Option<PathBuf> {
    if let Some(p) = explicit {
        return Some(p.to_path_buf());
    }
    let beside = db_path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .join("kphi-slurm.toml");
    beside.exists().then_some(beside)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn site_files_and_their_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("kphi-slurm.toml");
        std::fs::write(
            &path,
            "partition = \"short\"\ntime = \"2:00:00\"\nmem = \"4G\"\ncpus_per_task = 4\njobs_per_task = \"3\"\nthrottle = 8\nsbatch_args = [\"--exclusive\"]\nwork_dir = \"work\"\n",
        )
        .unwrap();
        let site = read_site_file(&path).unwrap();
        assert_eq!(site.partition.as_deref(), Some("short"));
        assert_eq!(site.time, Limit::Fixed(7200.0));
        assert_eq!(site.mem, Limit::Fixed(4 << 30));
        assert_eq!(site.cpus_per_task, 4);
        assert_eq!(site.jobs_per_task, JobsPerTask::Fixed(3));
        assert_eq!(site.throttle, Some(8));
        assert_eq!(site.sbatch_args, vec!["--exclusive".to_string()]);
        assert_eq!(site.work_dir, Some(dir.path().join("work")));
        std::fs::write(&path, "cpus_per_task = 0\n").unwrap();
        let error = read_site_file(&path).unwrap_err();
        assert!(
            error.contains("cpus_per_task") && error.contains("[1, 1024]"),
            "{error}"
        );
        std::fs::write(&path, "partion = \"short\"\n").unwrap();
        assert!(read_site_file(&path).unwrap_err().contains("unknown key"));
        assert_eq!(parse_mem("2000").unwrap(), Limit::Fixed(2000 << 20));
        assert_eq!(parse_mem("512MB").unwrap(), Limit::Fixed(512 << 20));
        assert!(parse_mem("lots").is_err());
        assert!(parse_time("366-00:00:00").is_err());
    }
}
