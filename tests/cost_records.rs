//! Every attempt records its cost: wall and CPU time of its own threads, per phase (field
//! frames and analysis apart from the penetration) and per kernel section, its tracked memory
//! and the process's peak RSS; the dry run then predicts from those records.

mod common;
use std::process::Command;

fn kphi(dir: &std::path::Path, args: &[&str]) -> String {
    let (code, out, err) = common::kphi_in(dir, args);
    assert_eq!(code, 0, "{err}");
    out
}

fn rows(db: &std::path::Path, sql: &str) -> Vec<Vec<String>> {
    common::query_csv(db, sql)
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

#[test]
fn attempts_record_their_cost_and_the_dry_run_predicts_from_it() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy("sweeps/smoke.toml", dir.path().join("smoke.toml")).unwrap();
    let before = kphi(dir.path(), &["submit", "--dry-run", "smoke.toml"]);
    assert!(before.contains("default rates"), "{before}");
    assert!(
        !dir.path().join("k.sqlite").exists(),
        "a dry run writes nothing"
    );
    kphi(dir.path(), &["run", "smoke.toml", "--workers", "1"]);
    let db = dir.path().join("k.sqlite");

    let attempts = rows(
        &db,
        "SELECT a.job_key, j.kind, a.wall_seconds, a.cpu_seconds, a.threads, a.tracked_memory, a.peak_rss, a.particle_steps
         FROM attempts a JOIN jobs j USING (job_key) ORDER BY j.kind",
    );
    assert_eq!(attempts.len(), 2, "{attempts:?}");
    for a in &attempts {
        let (key, kind) = (&a[0], &a[1]);
        let wall: f64 = a[2].parse().unwrap();
        let cpu: f64 = a[3].parse().unwrap();
        let threads: f64 = a[4].parse().unwrap();
        assert!(wall > 0.0 && cpu > 0.0, "{a:?}");
        // The job's own threads cannot burn more than threads × wall (small slack for clocks).
        assert!(
            cpu <= threads * wall * 1.05 + 0.1,
            "cpu {cpu} s in {wall} s: {a:?}"
        );
        assert!(
            a[5].parse::<i64>().unwrap() > 10_000,
            "tracked memory {a:?}"
        );
        assert!(
            a[6].parse::<i64>().unwrap() > a[5].parse::<i64>().unwrap(),
            "peak RSS {a:?}"
        );
        let phases = rows(
            &db,
            &format!("SELECT name, steps, particle_steps, wall_seconds FROM attempt_costs WHERE job_key = '{key}' AND scope = 'phase' ORDER BY name"),
        );
        let names: Vec<&str> = phases.iter().map(|p| p[0].as_str()).collect();
        let booked: f64 = phases.iter().map(|p| p[3].parse::<f64>().unwrap()).sum();
        assert!(
            (booked - wall).abs() <= 0.02 * wall + 0.06,
            "{kind}: phases {booked} s, attempt {wall} s: {phases:?}"
        );
        let kernel_particle_steps: i64 = phases
            .iter()
            .filter(|p| ["pour", "settle", "lower", "penetrate"].contains(&p[0].as_str()))
            .map(|p| p[2].parse::<i64>().unwrap())
            .sum();
        assert_eq!(
            kernel_particle_steps,
            a[7].parse::<i64>().unwrap(),
            "{kind}: {phases:?}"
        );
        if kind == "bed" {
            assert!(
                names.contains(&"pour") && names.contains(&"settle"),
                "{names:?}"
            );
            assert!(!names.contains(&"penetrate"), "{names:?}");
        } else {
            for needed in ["penetrate", "field-frames", "analysis", "load"] {
                assert!(names.contains(&needed), "{needed} missing: {names:?}");
            }
            assert!(
                !names.contains(&"pour"),
                "the bed's pour is the bed job's cost: {names:?}"
            );
        }
        let sections = rows(
            &db,
            &format!("SELECT name, wall_seconds FROM attempt_costs WHERE job_key = '{key}' AND scope = 'section'"),
        );
        let section_names: Vec<&str> = sections.iter().map(|s| s[0].as_str()).collect();
        for name in [
            "drift",
            "neighbours",
            "pairs",
            "gather",
            "books",
            "checks",
            "dispatch",
        ] {
            assert!(section_names.contains(&name), "{name} in {sections:?}");
        }
        assert_eq!(sections.len(), 7, "{sections:?}");
        // Every penetration keeps the energy books, and only the penetration.
        let books: f64 = sections
            .iter()
            .find(|s| s[0] == "books")
            .map(|s| s[1].parse::<f64>().unwrap())
            .unwrap();
        assert_eq!(
            books > 0.0,
            names.contains(&"penetrate"),
            "{kind}: books {books} s, phases {names:?}"
        );
        let kernel: f64 = sections.iter().map(|s| s[1].parse::<f64>().unwrap()).sum();
        let stepping: f64 = phases
            .iter()
            .filter(|p| ["pour", "settle", "lower", "penetrate"].contains(&p[0].as_str()))
            .map(|p| p[3].parse::<f64>().unwrap())
            .sum();
        assert!(
            kernel > 0.5 * stepping && kernel <= stepping * 1.01 + 0.01,
            "sections {kernel} s of {stepping} s stepping"
        );
    }
    // Done jobs cost nothing more: the same sweep is predicted at 0 s.
    let again = kphi(dir.path(), &["submit", "--dry-run", "smoke.toml"]);
    assert!(
        again.contains("2 jobs already done") || again.contains("1 jobs already done"),
        "{again}"
    );
    assert!(again.contains("total: 0s for 0 jobs and 0 beds"), "{again}");
    // The dry run now predicts from the records: with the jobs queued again (in a copy), the
    // same sweep is predicted at its own CPU cost (load-free), and its wall time with the
    // machine to itself no longer than the run took.
    let copy = dir.path().join("copy.sqlite");
    {
        let conn = rusqlite::Connection::open(&db).unwrap();
        conn.execute("VACUUM INTO ?1", [copy.to_str().unwrap()])
            .unwrap();
        let copy = rusqlite::Connection::open(&copy).unwrap();
        copy.execute("UPDATE jobs SET state = 'queued'", [])
            .unwrap();
    }
    let out = Command::new(env!("CARGO_BIN_EXE_kphi"))
        .current_dir(dir.path())
        .args(["--db", "copy.sqlite", "submit", "--dry-run", "smoke.toml"])
        .output()
        .unwrap();
    let after = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(!after.contains("default rates"), "{after}");
    let total_line = after.lines().find(|l| l.starts_with("total:")).unwrap();
    let spent: f64 = attempts.iter().map(|a| a[2].parse::<f64>().unwrap()).sum();
    let spent_cpu: f64 = attempts.iter().map(|a| a[3].parse::<f64>().unwrap()).sum();
    let predicted = parse_seconds(total_line.split_whitespace().nth(1).unwrap());
    let predicted_cpu = parse_seconds(
        total_line
            .split("(CPU ")
            .nth(1)
            .and_then(|t| t.split(')').next())
            .unwrap(),
    );
    assert!(
        (predicted_cpu - spent_cpu).abs() <= 0.25 * spent_cpu + 1.0,
        "predicted {predicted_cpu} s of CPU against {spent_cpu} s spent: {after}"
    );
    assert!(
        predicted <= 1.25 * spent + 1.0,
        "predicted {predicted} s with the machine to itself against {spent} s taken: {after}"
    );
    // `kphi report cost` checks each job against the model fitted without it.
    let report = kphi(dir.path(), &["report", "cost", "--campaign", "smoke"]);
    assert!(
        report.contains("each predicted by the model fitted to the other records"),
        "{report}"
    );
    assert!(report.contains("CPU time, all "), "{report}");
    let missing = Command::new(env!("CARGO_BIN_EXE_kphi"))
        .current_dir(dir.path())
        .args([
            "--db",
            "k.sqlite",
            "report",
            "cost",
            "--campaign",
            "nothing",
        ])
        .output()
        .unwrap();
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("no campaign 'nothing'"));
}

/// Reads `progress::format_seconds` output back: "1h02m", "3m05s", "12s", "0.4s".
fn parse_seconds(text: &str) -> f64 {
    let mut total = 0.0;
    let mut number = String::new();
    for c in text.chars() {
        match c {
            'h' => total += 3600.0 * number.parse::<f64>().unwrap(),
            'm' => total += 60.0 * number.parse::<f64>().unwrap(),
            's' => total += number.parse::<f64>().unwrap(),
            _ => {
                number.push(c);
                continue;
            }
        }
        number.clear();
    }
    total
}
