//! A smoke-scale two-knob mini-sweep (penetration time step and intruder speed, two seeds, on
//! shared beds) through the real runner, then `kphi report convergence`: both knobs get a table
//! with a reference row and paired differences for the other values, and the energy residual;
//! `kphi report budget` over the same campaign.

mod common;

use common::kphi_in as kphi;

#[test]
fn a_two_knob_mini_sweep_reports_paired_differences() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("mini.toml"),
        r#"name = "mini"
replicas = 2
[base]
preset = "smoke"
seed = 1
penetration.target_depth = "6 mm"
[[study]]
name = "knobs"
mode = "one-at-a-time"
[study.vary]
"numerics.penetration_dt_fraction" = [0.1]
"intruder.speed" = ["1 cm/s"]
"#,
    )
    .unwrap();
    let (code, _, err) = kphi(dir.path(), &["run", "mini.toml", "--workers", "2"]);
    assert_eq!(code, 0, "{err}");
    let (code, out, err) = kphi(dir.path(), &["report", "convergence", "--campaign", "mini"]);
    assert_eq!(code, 0, "{err}");
    for needed in [
        "numerics.penetration_dt_fraction (reference: 0.1",
        "intruder.speed (reference: 0.01",
        "reference",
        "paired",
        "K_φ: method `auto`",
    ] {
        assert!(out.contains(needed), "{needed} missing from:\n{out}");
    }
    // Two seeds at each of two values per knob: every non-reference row has a Δ with an error.
    let rows: Vec<&str> = out
        .lines()
        .filter(|l| l.contains("(2)") && !l.contains("reference"))
        .collect();
    assert_eq!(rows.len(), 2, "{out}");
    assert!(rows.iter().all(|r| r.contains(" ± ")), "{out}");
    // Every job kept its energy books: each row ends with its mean |R| / W_int.
    assert!(out.contains("|R|/W_int"), "{out}");
    assert!(rows.iter().all(|r| r.trim_end().ends_with('%')), "{out}");
    let (code, _, err) = kphi(dir.path(), &["report", "convergence", "--campaign", "nope"]);
    assert_eq!(code, 2);
    assert!(err.contains("no finished penetration jobs"), "{err}");

    // The error budget over the same tables: smoke sits at the baseline of both knobs (0.2 T_R,
    // 2 cm/s), both studied, so both terms appear; the knobs this campaign did not vary make E
    // a lower bound; the figure and table are written.
    let (code, out, err) = kphi(
        dir.path(),
        &[
            "report",
            "budget",
            "--campaign",
            "mini",
            "--presets",
            "smoke,quick",
            "--error-budget",
            "1000",
            "--out",
            "budget",
        ],
    );
    assert_eq!(code, 0, "{err}");
    for needed in [
        "smoke: predicted",
        "numerics.penetration_dt_fraction     x = 0.2000",
        "intruder.speed                       x = 0.0200",
        "(a lower bound)",
        "knobs not studied by these campaigns",
        "Pareto front, cheapest first: K_φ smoke",
        "cheapest preset with E(K_φ) ≤ 1000: smoke",
    ] {
        assert!(out.contains(needed), "{needed} missing from:\n{out}");
    }
    for file in [
        "budget.csv",
        "budget.svg",
        "budget.png",
        "budget.caption.txt",
    ] {
        assert!(dir.path().join("budget").join(file).exists(), "{file}");
    }
    let (code, _, err) = kphi(
        dir.path(),
        &[
            "report",
            "budget",
            "--campaign",
            "mini",
            "--presets",
            "tiny",
        ],
    );
    assert_eq!(code, 2);
    assert!(err.contains("\"tiny\" is not a preset"), "{err}");
    let (code, _, err) = kphi(
        dir.path(),
        &["report", "budget", "--campaign", "mini@missing.sqlite"],
    );
    assert_eq!(code, 2);
    assert!(err.contains("does not exist"), "{err}");
    let (code, _, err) = kphi(dir.path(), &["report", "budget", "--campaign", "nope"]);
    assert_eq!(code, 2);
    assert!(err.contains("has no finished penetration jobs"), "{err}");
}
