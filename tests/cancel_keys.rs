//! `kphi cancel KEY` takes one key: exact, or a unique prefix of hexadecimal digits. An empty
//! key, pattern characters or an ambiguous prefix cancel nothing and exit 2 (before this, `""`
//! and `%` cancelled every job of every campaign, and a one-digit prefix cancelled two).

mod common;
use std::process::Command;

fn kphi(db: &std::path::Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_kphi"))
        .arg("--db")
        .arg(db)
        .args(args)
        .output()
        .unwrap()
}

fn cancelled(db: &std::path::Path) -> usize {
    common::query_csv(db, "SELECT count(*) FROM jobs WHERE state = 'cancelled'")
        .lines()
        .nth(1)
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn cancel_resolves_one_key_or_refuses() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("k.sqlite");
    let sweep = dir.path().join("many.toml");
    // 20 points (and their 20 beds): 40 keys over 16 first digits, so some first digit repeats.
    let values: Vec<String> = (1..=20).map(|i| format!("{}", i as f64 * 0.05)).collect();
    std::fs::write(
        &sweep,
        format!(
            "name = \"many\"\n[base]\npreset = \"smoke\"\nseed = 1\n[[study]]\nname = \"mu\"\n[study.vary]\nfriction.grain_grain = [{}]\n",
            values.join(", ")
        ),
    )
    .unwrap();
    assert_eq!(
        kphi(&db, &["submit", sweep.to_str().unwrap()])
            .status
            .code(),
        Some(0)
    );
    for bad in [
        "",
        "%",
        "_",
        "3%",
        "XYZ",
        "0123456789abcdef0123456789abcdef0",
    ] {
        let out = kphi(&db, &["cancel", bad]);
        assert_eq!(out.status.code(), Some(2), "cancel {bad:?}");
        assert_eq!(cancelled(&db), 0, "cancel {bad:?} cancelled something");
    }
    let keys = common::query_csv(&db, "SELECT job_key FROM jobs ORDER BY job_key");
    let keys: Vec<&str> = keys.lines().skip(1).collect();
    let shared = keys
        .windows(2)
        .find(|w| w[0][..1] == w[1][..1])
        .map(|w| &w[0][..1])
        .expect("a repeated first digit");
    let out = kphi(&db, &["cancel", shared]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("ambiguous"));
    assert_eq!(cancelled(&db), 0);
    // A unique prefix cancels exactly that job.
    let unique = keys
        .iter()
        .map(|k| &k[..8])
        .find(|p| keys.iter().filter(|k| k.starts_with(p)).count() == 1)
        .unwrap();
    let out = kphi(&db, &["cancel", unique]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(cancelled(&db), 1);
    let state = common::query_csv(
        &db,
        &format!("SELECT state FROM jobs WHERE job_key >= '{unique}' ORDER BY job_key LIMIT 1"),
    );
    assert_eq!(state.lines().nth(1), Some("cancelled"));
}
