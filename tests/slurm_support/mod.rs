//! Helpers of the Slurm tests (the offline one with fake Slurm commands, the live one).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn kphi(db: &Path, args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_kphi"));
    command.arg("--db").arg(db).args(args);
    for (k, v) in env {
        command.env(k, v);
    }
    command.env_remove("KPHI_FAILPOINTS");
    for (k, v) in env {
        command.env(k, v);
    }
    command.output().expect("kphi runs")
}

pub fn text(output: &Output) -> String {
    format!(
        "status {:?}\n--- stdout\n{}--- stderr\n{}",
        output.status.code(),
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    )
}

/// `kphi query --format csv`, every value as it is stored.
pub fn query(db: &Path, sql: &str) -> String {
    let out = kphi(
        db,
        &["query", "--format", "csv", "--limit", "1000000", sql],
        &[],
    );
    assert!(out.status.success(), "{}", text(&out));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The single number a `SELECT count(*) …` answers.
pub fn count(db: &Path, sql: &str) -> i64 {
    query(db, sql)
        .lines()
        .nth(1)
        .unwrap()
        .trim()
        .parse()
        .unwrap()
}

/// What the physics of a campaign produced, at full precision: beds, FDR samples, fits.
pub fn physics(db: &Path) -> String {
    [
        "SELECT bed_key, grains, printf('%.17g|%.17g|%.17g', surface_height_m, psi_core, kinetic_ratio), steps FROM beds ORDER BY bed_key",
        "SELECT job_key, sample, printf('%.17g|%.17g|%.17g', depth_m, force_n, p), steps FROM fdr_samples ORDER BY job_key, sample",
        "SELECT job_key, method, printf('%.17g|%.17g', k_phi, phi_deg) FROM fits ORDER BY job_key, method",
        "SELECT job_key, grains, printf('%.17g|%.17g', psi_core, max_overlap_fraction), steps FROM results ORDER BY job_key",
    ]
    .iter()
    .map(|sql| query(db, sql))
    .collect::<Vec<_>>()
    .join("\n")
}

/// Every row of the tables a collection writes (to check a second collection changes nothing).
pub fn collected_state(db: &Path) -> String {
    [
        "SELECT job_key, state, attempts, lease_owner, last_error FROM jobs ORDER BY job_key",
        "SELECT job_key, attempt, worker, outcome, error, resumed_from_step FROM attempts ORDER BY job_key, attempt",
        "SELECT job_key, attempt, manifest_id, task, collected, slurm_state, result_checksum FROM slurm_dispatch ORDER BY job_key, attempt",
        "SELECT count(*) FROM fdr_samples",
        "SELECT bed_key, path FROM beds ORDER BY bed_key",
    ]
    .iter()
    .map(|sql| query(db, sql))
    .collect::<Vec<_>>()
    .join("\n")
}

pub fn crate_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The manifests a submission wrote (work/manifests/*.json), sorted.
pub fn manifests(work: &Path) -> Vec<PathBuf> {
    let mut all: Vec<PathBuf> = std::fs::read_dir(work.join("manifests"))
        .map(|d| d.filter_map(|e| e.ok()).map(|e| e.path()).collect())
        .unwrap_or_default();
    all.retain(|p| p.extension().is_some_and(|e| e == "json"));
    all.sort();
    all
}
