//! A damaged checkpoint is detected, the job restarts from its bed, and the person at the
//! terminal is told (the note used to reach `attempts.error` only).

mod common;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[cfg(unix)]
#[test]
fn a_damaged_checkpoint_is_reported_on_the_terminal_and_the_job_restarts() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("kphi.sqlite");
    let kphi = || {
        let mut c = Command::new(env!("CARGO_BIN_EXE_kphi"));
        c.arg("--db").arg(&db);
        c
    };
    let mut child = kphi()
        .args(["run", "tests/data/sweeps/smoke-slow.toml"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // The bed is prepared first; on a machine loaded by other work that took over a minute, so
    // the deadline is generous and the wait ends early if the run itself has ended.
    let start = Instant::now();
    while !common::try_query_csv(&db, "SELECT state FROM jobs WHERE kind = 'penetration'")
        .is_some_and(|s| s.contains("running"))
    {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before its penetration job started"
        );
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "the job never started"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(1500));
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    assert_eq!(child.wait().unwrap().code(), Some(130));
    let stored = common::query_csv(&db, "SELECT path FROM checkpoints");
    let checkpoint = dir
        .path()
        .join(stored.lines().nth(1).expect("a checkpoint row"));
    let mut bytes = std::fs::read(&checkpoint).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x01;
    std::fs::write(&checkpoint, bytes).unwrap();
    let resumed = kphi().arg("resume").output().unwrap();
    let text = String::from_utf8_lossy(&resumed.stdout).to_string()
        + &String::from_utf8_lossy(&resumed.stderr);
    assert_eq!(resumed.status.code(), Some(0), "{text}");
    assert!(
        text.contains("checksum mismatch") && text.contains("restarted"),
        "{text}"
    );
    let attempt = common::query_csv(
        &db,
        "SELECT outcome, resumed_from_step IS NULL FROM attempts JOIN jobs USING (job_key) WHERE kind = 'penetration' AND attempt = 2",
    );
    assert_eq!(attempt.lines().nth(1), Some("done,1"), "{attempt}");
}
