//! The sampled contact distributions (overlap δ/r and dt·ω, per contact class) against a case
//! derived by hand — a sphere resting on the floor under its weight — and as a job stores them.

mod common;
use common::*;
use kphi::dem::timestep::rayleigh_time;

const R: f64 = 0.5e-3;

#[test]
fn a_resting_sphere_samples_its_hertz_overlap_and_stiffness_numbers() {
    let mat = material(1.0e6, 0.5);
    let dt = 0.2 * rayleigh_time(R, 2500.0, 1.0e6, 0.3);
    let mut sim = simulation(
        contact(mat.clone(), 0.3, 0.0),
        dt,
        [0.0, 0.0, -9.81],
        0.2 * R,
    );
    sim.add_wall(floor());
    sim.add_sphere([0.0, 0.0, R * 0.9995], [0.0; 3], R);
    for _ in 0..20_000 {
        sim.step().unwrap();
    }
    sim.reset_overlap_histogram();
    for _ in 0..800 {
        sim.step().unwrap();
    }
    let m = sim.particles().mass()[0];
    let inertia = sim.particles().inertia()[0];
    let e_star = mat.effective_youngs_grain_rigid();
    let g_star = mat.effective_shear_grain_rigid();
    // Weight balance: m g = (4/3) E* √R δ^{3/2}.
    let delta = (3.0 * m * 9.81 / (4.0 * e_star * R.sqrt())).powf(2.0 / 3.0);
    let a = (R * delta).sqrt();
    let normal = dt * (2.0 * e_star * a / m).sqrt();
    let tangential = dt * (8.0 * g_star * a * (1.0 / m + (R - delta).powi(2) / inertia)).sqrt();
    let [pairs, walls, intruder] = sim.overlap_histogram().classes(0.1);
    assert_eq!((pairs.samples, intruder.samples), (0, 0));
    assert_eq!(walls.samples, 100, "every 8th step");
    // Values are upper bin edges, at most 1.6 % above the sample.
    let near = |sampled: f64, expected: f64| sampled >= expected && sampled <= expected * 1.016;
    assert!(
        near(walls.median, delta / R),
        "δ/r {} vs {}",
        walls.median,
        delta / R
    );
    let stiffness = sim.stiffness_histograms();
    let [_, n, _] = stiffness.normal.classes(1.0);
    let [_, t, _] = stiffness.tangential.classes(1.0);
    assert_eq!((n.samples, t.samples), (100, 100));
    assert!(
        near(n.median, normal),
        "normal dt·ω {} vs {normal}",
        n.median
    );
    assert!(
        near(t.median, tangential),
        "tangential dt·ω {} vs {tangential}",
        t.median
    );
    // The running maximum (the landing included) bounds what the resting contact samples.
    let largest = sim.diagnostics().max_stiffness_number;
    assert!(
        n.p999.max(t.p999) <= 1.016 * largest,
        "{} vs {largest}",
        n.p999.max(t.p999)
    );
}

#[test]
fn a_job_stores_its_dt_omega_distribution_beside_its_overlaps() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("k.sqlite");
    let (code, _, stderr) = kphi_in(
        dir.path(),
        &[
            "run",
            concat!(env!("CARGO_MANIFEST_DIR"), "/sweeps/smoke.toml"),
            "--workers",
            "1",
        ],
    );
    assert_eq!(code, 0, "{stderr}");
    let rows = query_csv(
        &db,
        "SELECT s.class, s.component, s.samples = o.samples, s.median > 0, s.median <= s.p99, s.p99 <= s.p999,
                s.p999 <= 1.016 * r.max_stiffness_number
         FROM attempt_stiffness s
         JOIN attempt_overlaps o ON o.job_key = s.job_key AND o.attempt = s.attempt AND o.class = s.class
         JOIN results r ON r.job_key = s.job_key
         ORDER BY s.class, s.component",
    );
    let lines: Vec<&str> = rows.lines().skip(1).collect();
    assert_eq!(lines.len(), 6, "three classes × two components:\n{rows}");
    for line in lines {
        assert!(line.ends_with(",1,1,1,1,1"), "{line}");
    }
    // `kphi report numerics` lists the job with its distributions and energy residual.
    let (code, out, stderr) = kphi_in(dir.path(), &["report", "numerics", "--campaign", "smoke"]);
    assert_eq!(code, 0, "{stderr}");
    let row = out
        .lines()
        .find(|l| l.contains("baseline"))
        .unwrap_or_else(|| panic!("{out}"));
    assert!(row.contains(" done ") && row.contains(" %"), "{row}");
    assert!(
        !row.contains("—/—"),
        "the dt·ω percentiles are there: {row}"
    );
    let (code, _, stderr) = kphi_in(dir.path(), &["report", "numerics", "--campaign", "nope"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("no penetration jobs"), "{stderr}");
    // A database from before the distributions' table: the read-only report says how to
    // upgrade and writes nothing.
    let set_version = |v: i64| {
        let conn = rusqlite::Connection::open(&db).unwrap();
        conn.pragma_update(None, "user_version", v).unwrap();
        conn.execute("DROP TABLE attempt_stiffness", []).ok();
    };
    set_version(17);
    let (code, _, stderr) = kphi_in(dir.path(), &["report", "numerics", "--campaign", "smoke"]);
    assert_ne!(code, 0);
    assert!(
        stderr.contains("older than this kphi") && stderr.contains("upgrades it"),
        "{stderr}"
    );
    let conn = rusqlite::Connection::open(&db).unwrap();
    let version: i64 = conn
        .query_row("PRAGMA user_version", [], |r| r.get(0))
        .unwrap();
    assert_eq!(version, 17, "the report wrote nothing");
}
