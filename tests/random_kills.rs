//! SIGKILLs at seeded random times over every phase of a smoke-scale campaign (bed preparation,
//! penetration, analysis), a `resume` after each, then a final `resume`: every job `done` with no
//! manual retry, one result per job, and FDRs, fits and bed metadata bitwise those of an
//! uninterrupted run. The seed is printed for replay (`KPHI_KILL_SEED`).

mod common;
use rand::{Rng, SeedableRng};
use std::process::{Command, Stdio};

/// Three seeds of the smoke job (six jobs with their beds), so the campaign outlasts a dozen
/// kills on any machine.
const SWEEP: &str = "name = \"kills\"
[base]
preset = \"smoke\"
seed = 1
[[study]]
name = \"r\"
replicas = 3
";

const FINGERPRINT: &str = "SELECT j.kind, j.state, f.k_phi, f.k_phi_stderr, f.p0, (SELECT count(*) FROM fdr_samples s WHERE s.job_key = j.job_key), (SELECT sum(force_n) FROM fdr_samples s WHERE s.job_key = j.job_key), (SELECT count(*) FROM results r WHERE r.job_key = j.job_key), (SELECT psi_core FROM beds b WHERE b.bed_key = j.job_key) FROM jobs j LEFT JOIN fits f ON f.job_key = j.job_key AND f.method = 'auto' ORDER BY j.job_key";

fn kphi(dir: &std::path::Path, args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_kphi"));
    c.current_dir(dir)
        .args(["--db", "k.sqlite"])
        .args(args)
        .env_remove("KPHI_FAILPOINTS")
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    c
}

#[cfg(unix)]
#[test]
fn random_kills_then_resume_give_the_uninterrupted_results() {
    let seed: u64 = std::env::var("KPHI_KILL_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20261216);
    eprintln!("random kills with KPHI_KILL_SEED={seed}");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let reference = tempfile::tempdir().unwrap();
    std::fs::write(reference.path().join("smoke.toml"), SWEEP).unwrap();
    assert!(kphi(reference.path(), &["run", "smoke.toml"])
        .status()
        .unwrap()
        .success());
    let expected = common::query_csv(&reference.path().join("k.sqlite"), FINGERPRINT);

    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("smoke.toml"), SWEEP).unwrap();
    let mut kills = 0;
    let mut first = true;
    while kills < 14 {
        let args: &[&str] = if first {
            &[
                "run",
                "smoke.toml",
                "--checkpoint-interval",
                "0.2",
                "--workers",
                "1",
            ]
        } else {
            &[
                "resume",
                "--checkpoint-interval",
                "0.2",
                "--workers",
                if kills % 2 == 0 { "1" } else { "2" },
            ]
        };
        first = false;
        let mut child = kphi(dir.path(), args).spawn().unwrap();
        let delay = rng.gen_range(0.4..1.2);
        std::thread::sleep(std::time::Duration::from_secs_f64(delay));
        match child.try_wait().unwrap() {
            Some(_) => break, // finished before the kill
            None => {
                child.kill().unwrap();
                child.wait().unwrap();
                kills += 1;
            }
        }
    }
    eprintln!("{kills} kills");
    assert!(kills >= 10, "only {kills} kills landed");
    let last = kphi(dir.path(), &["resume"]).status().unwrap();
    assert_eq!(last.code(), Some(0));
    let db = dir.path().join("k.sqlite");
    assert_eq!(
        common::query_csv(&db, FINGERPRINT),
        expected,
        "after {kills} kills"
    );
    let counted = common::query_csv(&db, "SELECT max(counted_failures) FROM jobs");
    assert_eq!(counted.lines().nth(1), Some("0"));
}
