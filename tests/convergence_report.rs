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

    // Databases do not outlive a machine; exports do. The same report from the export directory
    // reads the same numbers, energy residuals included.
    let (code, _, err) = kphi(
        dir.path(),
        &["export", "--campaign", "mini", "--out", "exported"],
    );
    assert_eq!(code, 0, "{err}");
    assert!(dir.path().join("exported/job_energy.csv").exists());
    // Every averaged-field φ in fits.csv is found among the exported readings, with the window
    // it was read over: a φ that moves between builds can be traced to its window.
    let rows = |file: &str| -> Vec<std::collections::HashMap<String, String>> {
        csv::Reader::from_path(dir.path().join("exported").join(file))
            .unwrap()
            .deserialize()
            .map(|r| r.unwrap())
            .collect()
    };
    let readings = rows("phi_readings.csv");
    let mc: Vec<_> = rows("fits.csv")
        .into_iter()
        .filter(|f| f["method"] == "auto-mc")
        .collect();
    assert!(!mc.is_empty());
    for fit in &mc {
        // The debiased reading where the job has one, else the plain fit.
        let find = |reading: &str| {
            readings.iter().find(|r| {
                r["job_key"] == fit["job_key"]
                    && r["reading"] == reading
                    && r["estimator"] == "gauss-w0.500d"
                    && r["strain_rate_threshold"] == "0.02"
                    && r["configurations"] == r["all_configurations"]
                    && !r["phi_deg"].is_empty()
            })
        };
        let chosen = find("mohr-coulomb-debiased")
            .or_else(|| find("mohr-coulomb"))
            .unwrap_or_else(|| panic!("no reading for {}", fit["job_key"]));
        assert_eq!(chosen["phi_deg"], fit["phi_deg"]);
        assert!(!chosen["window_h_min"].is_empty());
    }
    assert!(!rows("slope_profiles.csv").is_empty());
    // K_φ over a common window of the travel, recomputed from the stored curves: the database
    // and its export give the same table, and a window beyond the travel is named, not fitted.
    let windowed = |source: &str, flag: &str, window: &str| {
        kphi(
            dir.path(),
            &["report", "convergence", "--campaign", source, flag, window],
        )
    };
    let (code, from_db, err) = windowed("mini", "--k-window", "0.3,0.9");
    assert_eq!(code, 0, "{err}");
    assert!(from_db.contains("linear fit over h̃ 0.3–0.9"), "{from_db}");
    assert_ne!(from_db, out);
    let (code, from_dir, _) = windowed("mini@exported", "--k-window", "0.3,0.9");
    assert_eq!(code, 0);
    assert_eq!(from_dir, from_db);
    let (code, hs_db, err) = windowed("mini", "--k-window-hs", "0.6,1.2");
    assert_eq!(code, 0, "{err}");
    let (_, hs_dir, _) = windowed("mini@exported", "--k-window-hs", "0.6,1.2");
    assert_eq!(hs_dir, hs_db);
    let (_, _, err) = windowed("mini", "--k-window", "0.3,40");
    assert!(err.contains("does not cover h̃ 0.3–40"), "{err}");
    let (code, _, err) = windowed("mini", "--k-window", "0.9,0.3");
    assert_eq!(code, 2, "{err}");
    let (code, from_export, err) = kphi(
        dir.path(),
        &["report", "convergence", "--campaign", "mini@exported"],
    );
    assert_eq!(code, 0, "{err}");
    assert_eq!(from_export, out);
    // A partial export (the baseline and the time-step knob only) merged with the database:
    // the database's speed jobs are added, its baseline and dt jobs skipped as already given.
    let links = std::fs::read_to_string(dir.path().join("exported/campaign_jobs.csv")).unwrap();
    let partial = dir.path().join("partial");
    std::fs::create_dir(&partial).unwrap();
    for file in ["results.csv", "fits.csv", "job_energy.csv"] {
        std::fs::copy(dir.path().join("exported").join(file), partial.join(file)).unwrap();
    }
    let kept: Vec<&str> = links
        .lines()
        .filter(|l| !l.contains("intruder.speed"))
        .collect();
    assert!(kept.len() < links.lines().count());
    std::fs::write(partial.join("campaign_jobs.csv"), kept.join("\n") + "\n").unwrap();
    let (code, partial_only, _) = kphi(
        dir.path(),
        &["report", "convergence", "--campaign", "mini@partial"],
    );
    assert_eq!(code, 0);
    assert!(!partial_only.contains("intruder.speed"), "{partial_only}");
    let (code, merged, err) = kphi(
        dir.path(),
        &["report", "convergence", "--campaign", "mini@partial+mini"],
    );
    assert_eq!(code, 0, "{err}");
    assert_eq!(merged, out);
    // A directory that is not an export, and a campaign an export does not hold.
    let (code, _, err) = kphi(
        dir.path(),
        &["report", "convergence", "--campaign", "mini@budget-nothing"],
    );
    assert_eq!(code, 2);
    assert!(err.contains("does not exist"), "{err}");
    std::fs::create_dir(dir.path().join("empty")).unwrap();
    let (code, _, err) = kphi(
        dir.path(),
        &["report", "convergence", "--campaign", "mini@empty"],
    );
    assert_eq!(code, 2);
    assert!(err.contains("is not an export directory"), "{err}");
    let (code, _, err) = kphi(
        dir.path(),
        &["report", "convergence", "--campaign", "other@exported"],
    );
    assert_eq!(code, 2);
    assert!(err.contains("holds no campaign \"other\""), "{err}");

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
    let (code, from_export, err) = kphi(
        dir.path(),
        &[
            "report",
            "budget",
            "--campaign",
            "mini@exported",
            "--presets",
            "smoke,quick",
            "--error-budget",
            "1000",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let numbers = |text: &str| -> Vec<String> {
        text.lines()
            .filter(|l| {
                !l.contains("budget.") && !l.contains("kphi.sqlite") && !l.contains("exported")
            })
            .map(str::to_string)
            .collect()
    };
    assert_eq!(numbers(&from_export), numbers(&out));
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
