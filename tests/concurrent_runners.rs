//! Three runners started together on a fresh database, with a `submit` of the same sweep and a
//! loop of `kphi query` alongside: every job runs exactly once, no "database is locked" reaches
//! the user, and all finish. The jobs are small element tests (a second or two each).

mod common;
use std::process::{Command, Stdio};

#[test]
fn three_runners_a_submit_and_queries_share_one_database() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("c.sqlite");
    let sweep = dir.path().join("c.toml");
    std::fs::write(
        &sweep,
        "name = \"c\"\n[base]\npreset = \"reduced\"\ntest = \"triaxial\"\ntriaxial.grains = 200\ntriaxial.final_strain = 0.01\n[[study]]\nname = \"s\"\nreplicas = 4\n[study.vary]\ntriaxial.inertial_number = [1e-3, 2e-3, 3e-3]\n",
    )
    .unwrap();
    let spawn = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_kphi"))
            .arg("--db")
            .arg(&db)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let sweep_arg = sweep.to_str().unwrap();
    let runners: Vec<_> = (0..3)
        .map(|_| spawn(&["run", sweep_arg, "--workers", "1"]))
        .collect();
    let submit = spawn(&["submit", sweep_arg]);
    let mut outputs = Vec::new();
    // Queries while they run (the database may not exist for the first few).
    for _ in 0..20 {
        let q = spawn(&[
            "query",
            "--format",
            "csv",
            "SELECT state, count(*) FROM jobs GROUP BY state",
        ])
        .wait_with_output()
        .unwrap();
        outputs.push(String::from_utf8_lossy(&q.stderr).to_string());
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    for child in runners.into_iter().chain(std::iter::once(submit)) {
        let out = child.wait_with_output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout).to_string()
            + &String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{text}");
        outputs.push(text);
    }
    for text in &outputs {
        assert!(!text.contains("database is locked"), "{text}");
    }
    // Every job done, each by exactly one finished attempt, one result row each.
    let jobs = common::query_csv(&db, "SELECT count(*), sum(state = 'done') FROM jobs");
    assert_eq!(jobs.lines().nth(1), Some("12,12"), "{jobs}");
    let attempts = common::query_csv(
        &db,
        "SELECT max(n) FROM (SELECT count(*) AS n FROM attempts WHERE outcome = 'done' GROUP BY job_key)",
    );
    assert_eq!(
        attempts.lines().nth(1),
        Some("1"),
        "a job ran twice: {attempts}"
    );
    let rows = common::query_csv(&db, "SELECT count(*) FROM element_tests");
    assert_eq!(rows.lines().nth(1), Some("12"));
}
