//! Shared beds: jobs that differ only in speed or depth start from one bed, prepared once, and
//! get the same FDR bits as a job that prepares its own bed.

mod common;

use kphi::dem::penetration::{RunControl, RunStatus, SceneRun};
use kphi::sweep::{parse, ExpandOptions};
use std::process::Command;
use std::sync::atomic::{AtomicBool, AtomicUsize};

const SWEEP: &str = r#"
name = "shared"
[base]
preset = "smoke"
penetration.target_depth = "4 mm"
[[study]]
name = "speed"
mode = "one-at-a-time"
[study.vary]
"intruder.speed" = ["3 cm/s"]
"#;

fn query(db: &std::path::Path, sql: &str) -> Vec<String> {
    common::query_csv(db, sql)
        .lines()
        .skip(1)
        .map(|s| s.to_string())
        .collect()
}

#[test]
fn two_speeds_share_one_bed_prepared_once_with_unchanged_results() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("shared.toml");
    std::fs::write(&file, SWEEP).unwrap();
    let db = dir.path().join("kphi.sqlite");
    let out = Command::new(env!("CARGO_BIN_EXE_kphi"))
        .args(["--db", db.to_str().unwrap(), "run", file.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(query(&db, "SELECT COUNT(*) FROM beds"), ["1"]);
    assert_eq!(
        query(
            &db,
            "SELECT COUNT(*) FROM attempts JOIN jobs USING (job_key) WHERE kind = 'bed'"
        ),
        ["1"],
        "prepared once"
    );
    assert_eq!(query(&db, "SELECT COUNT(DISTINCT bed_key), COUNT(*) FROM jobs WHERE kind = 'penetration' AND state = 'done'"), ["1,2"]);

    // The 2 cm/s job's FDR equals, bit for bit, a run that prepares its own bed.
    let sweep = parse("shared.toml", SWEEP, ExpandOptions::default()).unwrap();
    let baseline = sweep.jobs.iter().find(|j| j.parameter.is_empty()).unwrap();
    let scene = kphi::sweep::params::scene_from_params(&baseline.params);
    let mut run = SceneRun::new(scene);
    let cancel = AtomicBool::new(false);
    let threads = AtomicUsize::new(2);
    let mut progress = |_: &kphi::dem::penetration::Progress| {};
    let mut control = RunControl::new(&cancel, &threads, &mut progress);
    let Ok(RunStatus::Finished(result)) = run.run(&mut control) else {
        panic!("run failed")
    };
    let stored: Vec<f64> = query(
        &db,
        &format!(
            "SELECT force_n FROM fdr_samples WHERE job_key = '{}' ORDER BY sample",
            baseline.key
        ),
    )
    .iter()
    .map(|s| s.parse().unwrap())
    .collect();
    let fresh: Vec<f64> = result.fdr.iter().map(|s| s.force).collect();
    assert_eq!(stored.len(), fresh.len());
    assert!(
        stored
            .iter()
            .zip(&fresh)
            .all(|(a, b)| a.to_bits() == b.to_bits()),
        "shared-bed FDR differs from a fresh run"
    );
}
