//! The files a Slurm submission and its tasks exchange through the work directory: the
//! manifest (what each array task runs, written once by `kphi slurm submit`), the completion
//! record a task writes per job (outcome, result file and its checksum) and the task marker.
//! Paths inside them are relative to the work directory, so login and compute nodes may mount
//! the shared file system at different places. Every file is written to a temporary name and
//! renamed into place, so a reader never sees half of one.

use crate::db::RowJson;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Format of the manifest and completion files (bumped when a field changes meaning).
pub const FORMAT: u32 = 1;
/// A completion record larger than this is refused unread.
pub const MAX_RECORD_BYTES: u64 = 1 << 20;
/// A result file larger than this is refused (a `reduced` job with full field grids is ≈ 100 MB).
pub const MAX_RESULT_BYTES: u64 = 8 << 30;

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Manifest {
    pub format: u32,
    pub manifest_id: String,
    pub campaign: Option<String>,
    pub created_at: f64,
    pub kphi_version: String,
    /// blake3 of the binary every task must run (copied to `bin/` of the work directory).
    pub binary_hash: String,
    /// That binary, relative to the work directory.
    pub binary: String,
    /// The CPU features the binary was compiled for; a node lacking one is refused.
    pub cpu_level: String,
    pub cpu_features: Vec<String>,
    pub model_version: String,
    pub schema_version: i64,
    /// Threads a task uses when `SLURM_CPUS_PER_TASK` is unset.
    pub cpus_per_task: usize,
    /// Seconds between a task's periodic checkpoints.
    pub checkpoint_interval_s: f64,
    /// The site's KillWait: after SIGTERM a task checkpoints only if that takes well under it.
    pub kill_wait_s: f64,
    /// Manifests whose arrays must succeed before this one starts (beds prepared there).
    pub depends_on: Vec<String>,
    /// Keep full field grids, measure φ's width sensitivity (as `kphi run`'s flags).
    pub field_grids: bool,
    pub field_sensitivity: bool,
    pub tasks: Vec<Task>,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Task {
    pub index: usize,
    pub predicted_seconds: f64,
    pub time_limit_s: f64,
    pub mem_bytes: i64,
    /// In the order they run: a bed before the jobs that start from it.
    pub jobs: Vec<ManifestJob>,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ManifestJob {
    pub job_key: String,
    pub kind: String,
    /// The attempt number this dispatch holds in the main database.
    pub attempt: i64,
    pub params_json: String,
    pub predicted_seconds: f64,
    /// The job's row of the main database (its scratch database starts from it).
    pub job_row: RowJson,
    pub bed: Option<ManifestBed>,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ManifestBed {
    pub bed_key: String,
    /// Relative to the work directory (`beds/<bed_key>.bed`).
    pub file: String,
    /// blake3 of the file, when it was prepared before the submission and copied here.
    pub checksum: Option<String>,
    pub job_row: RowJson,
    /// Its `beds` row when prepared before the submission; else it comes from the result file
    /// of the task that prepares it.
    pub bed_row: Option<RowJson>,
    /// When a task of this submission prepares it: its attempt.
    pub prepared_attempt: Option<i64>,
}

/// What a task writes for each job it ran (`done/<job_key>.<attempt>.json`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Completion {
    pub format: u32,
    pub manifest_id: String,
    pub task: usize,
    pub job_key: String,
    pub attempt: i64,
    /// `done`, `failed` or `interrupted`.
    pub outcome: String,
    pub error: Option<String>,
    /// Relative to the work directory (`results/<job_key>.<attempt>.sqlite`).
    pub result_file: String,
    pub result_checksum: String,
    pub result_bytes: u64,
    /// A prepared bed's file and checksum (bed jobs that ended `done`).
    pub bed_file: Option<String>,
    pub bed_checksum: Option<String>,
    pub binary_hash: String,
    pub cpu_level: String,
    pub host: String,
    pub slurm_job_id: Option<String>,
    pub restart_count: u32,
    pub wall_seconds: f64,
}

/// The task's own end marker (`tasks/<manifest>_<task>.json`), for `kphi slurm status`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TaskMarker {
    pub manifest_id: String,
    pub task: usize,
    pub host: String,
    pub jobs_done: usize,
    pub jobs_failed: usize,
    pub interrupted: bool,
    pub wall_seconds: f64,
}

/// The work directory's layout.
#[derive(Clone, Debug)]
pub struct WorkDir(pub PathBuf);

impl WorkDir {
    pub fn manifest(&self, id: &str) -> PathBuf {
        self.0.join("manifests").join(format!("{id}.json"))
    }
    pub fn script(&self, id: &str) -> PathBuf {
        self.0.join("scripts").join(format!("{id}.sbatch"))
    }
    pub fn logs(&self) -> PathBuf {
        self.0.join("logs")
    }
    pub fn bed(&self, bed_key: &str) -> PathBuf {
        self.0.join("beds").join(format!("{bed_key}.bed"))
    }
    pub fn checkpoints(&self, job_key: &str) -> PathBuf {
        self.0.join("ckpt").join(job_key)
    }
    pub fn result(&self, job_key: &str, attempt: i64) -> PathBuf {
        self.0
            .join("results")
            .join(format!("{job_key}.{attempt}.sqlite"))
    }
    pub fn completion(&self, job_key: &str, attempt: i64) -> PathBuf {
        self.0
            .join("done")
            .join(format!("{job_key}.{attempt}.json"))
    }
    pub fn marker(&self, manifest_id: &str, task: usize) -> PathBuf {
        self.0
            .join("tasks")
            .join(format!("{manifest_id}_{task}.json"))
    }
    pub fn binary(&self, hash: &str) -> PathBuf {
        self.0
            .join("bin")
            .join(format!("kphi-{}", &hash[..16.min(hash.len())]))
    }
    /// A path relative to the work directory, as stored in the files.
    pub fn relative(&self, path: &Path) -> String {
        path.strip_prefix(&self.0)
            .unwrap_or(path)
            .display()
            .to_string()
    }
    pub fn resolve(&self, relative: &str) -> PathBuf {
        self.0.join(relative)
    }
    /// The work directory a manifest lies in (`<work>/manifests/<id>.json`).
    pub fn of_manifest(manifest: &Path) -> WorkDir {
        let absolute = std::fs::canonicalize(manifest).unwrap_or_else(|_| manifest.to_path_buf());
        WorkDir(
            absolute
                .parent()
                .and_then(Path::parent)
                .map(Path::to_path_buf)
                .unwrap_or_default(),
        )
    }
}

/// Writes `bytes` to `path` through a temporary file in the same directory, synced, renamed.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        path.file_name().unwrap_or_default().to_string_lossy(),
        std::process::id()
    ));
    {
        let mut file = std::fs::File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}

pub fn write_json<T: Serialize>(path: &Path, value: &T) -> std::io::Result<()> {
    let text = serde_json::to_vec_pretty(value).map_err(std::io::Error::other)?;
    write_atomically(path, &text)
}

/// Reads a JSON file no larger than `limit` bytes.
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path, limit: u64) -> Result<T, String> {
    let size = std::fs::metadata(path)
        .map_err(|e| format!("{}: {e}", path.display()))?
        .len();
    if size > limit {
        return Err(format!(
            "{}: {size} bytes, more than the {limit} allowed",
            path.display()
        ));
    }
    let text = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    serde_json::from_slice(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// blake3 of a file, hex.
pub fn file_checksum(path: &Path) -> std::io::Result<String> {
    let mut hasher = blake3::Hasher::new();
    let mut file = std::fs::File::open(path)?;
    std::io::copy(&mut file, &mut hasher)?;
    Ok(hasher.finalize().to_hex().to_string())
}

/// blake3 of the running binary (computed once).
pub fn binary_hash() -> Result<String, String> {
    static HASH: OnceLock<Result<String, String>> = OnceLock::new();
    HASH.get_or_init(|| {
        let exe = std::env::current_exe().map_err(|e| format!("cannot find this binary: {e}"))?;
        file_checksum(&exe).map_err(|e| format!("cannot read {}: {e}", exe.display()))
    })
    .clone()
}

/// The x86 features this binary was compiled to require (beyond the x86-64 baseline).
pub fn build_cpu_features() -> Vec<String> {
    let mut features = Vec::new();
    macro_rules! compiled {
        ($($f:tt),*) => { $( if cfg!(target_feature = $f) { features.push($f.to_string()); } )* };
    }
    compiled!(
        "sse3", "ssse3", "sse4.1", "sse4.2", "popcnt", "avx", "avx2", "fma", "bmi1", "bmi2",
        "lzcnt", "movbe", "avx512f"
    );
    features
}

/// The x86-64 micro-architecture level named by a feature list.
pub fn cpu_level_name(features: &[String]) -> String {
    let has = |f: &str| features.iter().any(|x| x == f);
    if has("avx512f") {
        "x86-64-v4".into()
    } else if has("avx2") && has("fma") && has("bmi2") {
        "x86-64-v3".into()
    } else if has("sse4.2") && has("popcnt") {
        "x86-64-v2".into()
    } else {
        "x86-64".into()
    }
}

/// Those of `features` this CPU lacks.
pub fn missing_cpu_features(features: &[String]) -> Vec<String> {
    features.iter().filter(|f| !cpu_has(f)).cloned().collect()
}

#[cfg(target_arch = "x86_64")]
fn cpu_has(feature: &str) -> bool {
    match feature {
        "sse3" => std::arch::is_x86_feature_detected!("sse3"),
        "ssse3" => std::arch::is_x86_feature_detected!("ssse3"),
        "sse4.1" => std::arch::is_x86_feature_detected!("sse4.1"),
        "sse4.2" => std::arch::is_x86_feature_detected!("sse4.2"),
        "popcnt" => std::arch::is_x86_feature_detected!("popcnt"),
        "avx" => std::arch::is_x86_feature_detected!("avx"),
        "avx2" => std::arch::is_x86_feature_detected!("avx2"),
        "fma" => std::arch::is_x86_feature_detected!("fma"),
        "bmi1" => std::arch::is_x86_feature_detected!("bmi1"),
        "bmi2" => std::arch::is_x86_feature_detected!("bmi2"),
        "lzcnt" => std::arch::is_x86_feature_detected!("lzcnt"),
        "movbe" => std::arch::is_x86_feature_detected!("movbe"),
        "avx512f" => std::arch::is_x86_feature_detected!("avx512f"),
        _ => false,
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn cpu_has(_feature: &str) -> bool {
    false
}

/// This machine's short host name (for the records).
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown".into())
}
