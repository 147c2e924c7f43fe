//! Element tests as jobs of the shipped binary: a `test = "triaxial"` sweep submits one job of
//! kind `triaxial` per point (no bed), `kphi run` runs it with the real kernel, its rows land in
//! element_tests / element_samples / element_stress_checks, `kphi elements` reports and draws it,
//! and its material key is the one of a penetration job of the same grains.

mod common;

use kphi::sweep::{self, ExpandOptions};
use std::process::Command;

fn kphi() -> Command {
    Command::new(env!("CARGO_BIN_EXE_kphi"))
}

const SWEEP: &str = r#"
name = "tiny-element"
[base]
preset = "reduced"
seed = 3
test = "triaxial"
triaxial.grains = 300
triaxial.final_strain = 0.03
[[study]]
name = "inertia"
[study.vary]
triaxial.inertial_number = [1e-3, 2e-3]
"#;

#[test]
fn a_triaxial_sweep_runs_as_jobs_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("e.sqlite");
    let sweep_path = dir.path().join("tiny.toml");
    std::fs::write(&sweep_path, SWEEP).unwrap();
    let db_arg = db.to_str().unwrap();
    let run = kphi()
        .args(["--db", db_arg, "run", sweep_path.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(
        run.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let kinds = common::query_csv(&db, "SELECT kind, state, bed_key IS NULL FROM jobs");
    assert_eq!(
        kinds.lines().skip(1).collect::<Vec<_>>(),
        ["triaxial,done,1", "triaxial,done,1"]
    );
    let rows = common::query_csv(
        &db,
        "SELECT count(*), min(phi_cs_deg) > 20, max(abs(coarse_over_wall_z - 1)) < 0.05 FROM element_tests",
    );
    assert_eq!(rows.lines().nth(1), Some("2,1,1"), "{rows}");
    let samples = common::query_csv(
        &db,
        "SELECT count(*) >= 14 FROM element_samples GROUP BY job_key",
    );
    assert_eq!(samples.lines().skip(1).collect::<Vec<_>>(), ["1", "1"]);
    let checks = common::query_csv(
        &db,
        "SELECT count(*) > 5 FROM element_stress_checks GROUP BY job_key",
    );
    assert_eq!(checks.lines().skip(1).collect::<Vec<_>>(), ["1", "1"]);

    // The report: a table, the I → 0 limit of the two rates, CSVs and the figure.
    let out = dir.path().join("report");
    let report = kphi()
        .args([
            "--db",
            db_arg,
            "elements",
            "--campaign",
            "tiny-element",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&report.stdout);
    assert_eq!(report.status.code(), Some(0), "{text}");
    assert!(text.contains("φ_cs(I→0)"), "{text}");
    for file in [
        "element_tests.csv",
        "element_limits.csv",
        "element_inertia.svg",
        "element_inertia.png",
        "element.caption.txt",
    ] {
        assert!(out.join(file).exists(), "{file} missing");
    }
    assert_eq!(
        std::fs::read_to_string(out.join("element_tests.csv"))
            .unwrap()
            .lines()
            .count(),
        3
    );
    // An unknown campaign is refused.
    let unknown = kphi()
        .args(["--db", db_arg, "elements", "--campaign", "nope"])
        .output()
        .unwrap();
    assert_eq!(unknown.status.code(), Some(2));

    // The stored material key links the test to a penetration job of the same grains.
    let material = common::query_csv(&db, "SELECT DISTINCT material_key FROM element_tests");
    let penetration = sweep::parse(
        "p.toml",
        "name = \"p\"\n[base]\npreset = \"reduced\"\nseed = 9\n",
        ExpandOptions::default(),
    )
    .unwrap();
    let (key, _) = sweep::material_identity(&penetration.jobs[0].params);
    assert_eq!(material.lines().nth(1), Some(key.as_str()));
}
