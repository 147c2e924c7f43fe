//! `kphi bench --job PHASE`: the job-level bench builds its three states once from a real job,
//! times a window of the job's own loop from each, and exports the state as a LIGGGHTS data
//! file whose grains are the state's (benches/liggghts_job.sh reads them).

use std::path::Path;
use std::process::Command;

fn kphi_in(dir: &Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_kphi"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("kphi runs")
}

fn vars(path: &Path) -> Vec<(String, String)> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| {
            let (k, v) = l.split_once(' ').unwrap();
            (k.to_string(), v.to_string())
        })
        .collect()
}

fn var(vars: &[(String, String)], key: &str) -> f64 {
    vars.iter()
        .find(|(k, _)| k == key)
        .unwrap_or_else(|| panic!("{key} in the sidecar"))
        .1
        .parse()
        .unwrap()
}

#[test]
fn job_windows_resume_real_states_and_export_their_grains() {
    let dir = tempfile::tempdir().unwrap();
    let export = dir.path().join("export");
    let export_arg = export.to_str().unwrap();
    for phase in ["penetrate", "pour", "settle"] {
        let out = kphi_in(
            dir.path(),
            &[
                "bench",
                "--job",
                phase,
                "--preset",
                "crash",
                "--steps",
                "20",
                "--threads",
                "1",
                "--export-lammps",
                export_arg,
            ],
        );
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{stdout}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let rate: f64 = stdout
            .lines()
            .last()
            .and_then(|l| l.strip_prefix("particle_steps_per_s="))
            .expect("the rate is the last line")
            .parse()
            .unwrap();
        assert!(rate > 0.0, "{stdout}");
        assert!(stdout.contains("20 steps"), "{stdout}");
        let sidecar = vars(&export.join(format!("{phase}.vars")));
        let grains = var(&sidecar, "grains") as usize;
        let data = std::fs::read_to_string(export.join(format!("{phase}.data"))).unwrap();
        assert!(
            data.contains(&format!("\n{grains} atoms\n")),
            "header of {phase}.data"
        );
        let atoms = data
            .split("Atoms\n\n")
            .nth(1)
            .unwrap()
            .split("\n\nVelocities")
            .next()
            .unwrap()
            .lines()
            .count();
        assert_eq!(atoms, grains, "{phase}: one Atoms line per grain");
        // The intruder stands during pour and settle and moves at the preset's 2 cm/s after.
        let speed = var(&sidecar, "intruder_speed");
        assert_eq!(
            speed,
            if phase == "penetrate" { 0.02 } else { 0.0 },
            "{phase}"
        );
        assert_eq!(var(&sidecar, "intruder"), 1.0);
        // Young's modulus from G = 1 MPa, ν = 0.3.
        assert!((var(&sidecar, "youngs") - 2.6e6).abs() < 1.0);
    }
    // The pour state holds part of the bed, the settling state all of it.
    let pour = var(&vars(&export.join("pour.vars")), "grains");
    let settle = var(&vars(&export.join("settle.vars")), "grains");
    assert!(
        pour < settle && 2.0 * pour >= 0.9 * settle,
        "{pour} {settle}"
    );
    // The states were built once and are reused.
    assert!(dir
        .path()
        .join("target/kphi-bench/job-crash/penetrate.state")
        .exists());
}

#[test]
fn an_unknown_preset_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let out = kphi_in(
        dir.path(),
        &["bench", "--job", "pour", "--preset", "huge", "--steps", "1"],
    );
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("huge") && stderr.contains("reduced"),
        "{stderr}"
    );
    assert!(!dir.path().join("target").exists(), "nothing written");
}

/// The value of a `key=value` line kphi printed.
fn printed_value(printed: &str, key: &str) -> f64 {
    printed
        .lines()
        .find_map(|l| l.strip_prefix(&format!("{key}=")))
        .unwrap_or_else(|| panic!("{key} in {printed}"))
        .parse()
        .unwrap()
}

/// The `run N` lengths and `create_atoms` lines of a replay, and its move/mesh velocities.
fn replay_summary(script: &str) -> (u64, usize, Vec<f64>) {
    let mut steps = 0;
    let mut created = 0;
    let mut moves = Vec::new();
    for line in script.lines() {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["run", n] => steps += n.parse::<u64>().unwrap(),
            ["create_atoms", ..] => created += 1,
            ["fix", name, "all", "move/mesh", "mesh", "cyl", "linear", _, _, vz]
                if name.starts_with("mv") =>
            {
                moves.push(vz.parse().unwrap())
            }
            _ => {}
        }
    }
    (steps, created, moves)
}

#[test]
fn the_whole_job_is_timed_end_to_end_and_its_replay_does_the_same_steps() {
    let dir = tempfile::tempdir().unwrap();
    let timed = kphi_in(
        dir.path(),
        &[
            "bench",
            "--job",
            "whole",
            "--preset",
            "crash",
            "--threads",
            "1",
        ],
    );
    let stdout = String::from_utf8_lossy(&timed.stdout);
    assert_eq!(timed.status.code(), Some(0), "{stdout}");
    let steps = printed_value(&stdout, "steps") as u64;
    assert!(
        printed_value(&stdout, "particle_steps_per_s") > 0.0,
        "{stdout}"
    );
    for phase in ["pour", "settle", "penetrate"] {
        assert!(stdout.contains(&format!("phase {phase}: ")), "{stdout}");
    }

    // The replay, written from a two-thread run: the kernel is bitwise the same on any thread
    // count, so the job's events fall on the same steps.
    let export = dir.path().join("replay");
    let out = kphi_in(
        dir.path(),
        &[
            "bench",
            "--job",
            "whole",
            "--preset",
            "crash",
            "--threads",
            "2",
            "--export-lammps",
            export.to_str().unwrap(),
        ],
    );
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let printed = String::from_utf8_lossy(&out.stdout);
    let count = |key: &str| printed_value(&printed, key) as usize;
    let script = std::fs::read_to_string(export.join("whole.in")).unwrap();
    let (replayed, created, moves) = replay_summary(&script);
    assert_eq!(
        replayed, steps,
        "LIGGGHTS steps as many steps as the timed job"
    );
    let sidecar = vars(&export.join("whole.vars"));
    let grains = var(&sidecar, "grains") as usize;
    assert!(grains > 100, "{grains} grains at the end");
    // Every grain the job poured is created once, and what the cuts removed is what is missing.
    assert_eq!(created, count("poured"), "{printed}");
    assert_eq!(count("poured") - count("removed"), grains, "{printed}");
    // The intruder stands until the penetration, then moves down at the scene's speed.
    // The paper's 2 cm/s, which the crash preset keeps.
    let speed = 0.02;
    assert_eq!(moves.len(), 1, "{moves:?}");
    assert!(
        (moves[0] + speed).abs() < 1e-12 * speed,
        "{moves:?} against {speed}"
    );
    let placed = script.find("fix cyl all mesh/surface/stress").unwrap();
    assert!(placed < script.find("fix mv0").unwrap());
    // Every poured grain inside the container and below the box top.
    let radius = var(&sidecar, "container_radius");
    let top = var(&sidecar, "zhi");
    for line in script.lines().filter(|l| l.starts_with("create_atoms")) {
        let x: Vec<f64> = line
            .split_whitespace()
            .skip(3)
            .take(3)
            .map(|w| w.parse().unwrap())
            .collect();
        assert!(
            x[0].hypot(x[1]) < radius && x[2] > 0.0 && x[2] < top,
            "{line}"
        );
    }
}

#[test]
fn the_penetration_window_takes_the_jobs_field_frames_on_their_schedule() {
    let dir = tempfile::tempdir().unwrap();
    let args = |frames: bool| {
        let mut a = vec![
            "bench",
            "--job",
            "penetrate",
            "--preset",
            "crash",
            "--steps",
            "1600",
            "--threads",
            "1",
        ];
        if frames {
            a.push("--field-frames");
        }
        a
    };
    let out = kphi_in(dir.path(), &args(true));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    // crash: R = 5 mm, frames every 0.1 R of travel (the single-frame rule's schedule); 1 600
    // steps of 0.2 T_R at 2 cm/s travel ≈ 2.2 mm, so several frames fall in the window.
    let line = stdout
        .lines()
        .find(|l| l.starts_with("field_frames="))
        .unwrap_or_else(|| panic!("{stdout}"));
    let frames: usize = line["field_frames=".len()..]
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(frames >= 2, "{line}");
    let without = kphi_in(dir.path(), &args(false));
    assert!(!String::from_utf8_lossy(&without.stdout).contains("field_frames="));
    for refused in [
        vec![
            "bench",
            "--job",
            "pour",
            "--preset",
            "crash",
            "--field-frames",
        ],
        vec!["bench", "--steps", "1", "--field-frames"],
    ] {
        let out = kphi_in(dir.path(), &refused);
        assert_eq!(out.status.code(), Some(2), "{refused:?}");
        assert!(String::from_utf8_lossy(&out.stderr).contains("--job penetrate"));
    }
}

#[test]
fn the_lattice_bench_places_every_grain_of_the_preset_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let out = kphi_in(
        dir.path(),
        &[
            "bench", "--job", "lattice", "--preset", "smoke", "--steps", "40",
        ],
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    // "<placed> of its <target> grains on the pour lattice"
    let head = stdout.lines().next().unwrap();
    let words: Vec<&str> = head.split_whitespace().collect();
    let at = words.iter().position(|w| *w == "of").unwrap();
    let placed: usize = words[at - 1].trim_start_matches(',').parse().unwrap();
    let target: usize = words[at + 2].parse().unwrap();
    let number_after = |word: &str, skip: usize| -> f64 {
        let at = words.iter().position(|w| *w == word).unwrap();
        words[at + skip].parse().unwrap()
    };
    // "… up to z = <top> mm in a container <height> mm tall …"
    let (top_mm, height_mm) = (number_after("z", 2), number_after("container", 1));
    // Every grain, or as many as reach the container's top: smoke's grains are 4 mm, its
    // lattice layers 1.15 d = 4.6 mm apart, so a full column ends within r + 4.6 mm of the top.
    assert!(target > 1000 && placed <= target, "{head}");
    assert!(
        placed == target || top_mm + 2.0 + 4.6 > height_mm,
        "the column stopped short of the top: {head}"
    );
    assert!(placed * 10 > target * 8, "{head}");
    assert!(printed_value(&stdout, "memory_per_grain_bytes") < 1024.0);
    assert!(printed_value(&stdout, "particle_steps_per_s") > 0.0);
    assert!(!dir.path().join("target").exists(), "nothing cached");
    let refused = kphi_in(
        dir.path(),
        &[
            "bench",
            "--job",
            "lattice",
            "--preset",
            "smoke",
            "--export-lammps",
            "out",
        ],
    );
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("--export-lammps"));
    assert!(!dir.path().join("out").exists(), "nothing written");
}
