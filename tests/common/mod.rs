//! Helpers shared by the kernel verification tests.
#![allow(dead_code)]

use kphi::dem::*;

pub fn material(shear_modulus: f64, restitution: f64) -> GrainMaterial {
    GrainMaterial {
        density: 2500.0,
        shear_modulus,
        poisson_ratio: 0.3,
        restitution,
    }
}

pub fn contact(material: GrainMaterial, friction: f64, rolling: f64) -> ContactParams {
    let surface = SurfaceFriction {
        sliding: friction,
        rolling,
    };
    ContactParams {
        material,
        grain_grain: surface,
        grain_intruder: surface,
        grain_wall: surface,
        rolling_model: RollingModel::OwnSpin,
    }
}

pub fn simulation(contact: ContactParams, dt: f64, gravity: [f64; 3], skin: f64) -> Simulation {
    // Insertion order is kept so tests can address grains by index.
    Simulation::new(
        contact,
        NumericsParams {
            dt,
            skin,
            gravity,
            max_overlap_fraction: 0.5,
            max_speed: 100.0,
            spatial_sort_min_grains: usize::MAX,
        },
    )
}

/// A floor at z = 0.
pub fn floor() -> Wall {
    Wall::plane([0.0; 3], [0.0, 0.0, 1.0], WallMaterial::Container)
}

pub fn relative_error(measured: f64, expected: f64) -> f64 {
    (measured - expected).abs() / expected.abs()
}

/// Runs `kphi --db DB query --format csv SQL` with the shipped binary.
fn run_query(db: &std::path::Path, sql: &str) -> std::io::Result<std::process::Output> {
    std::process::Command::new(env!("CARGO_BIN_EXE_kphi"))
        .args([
            "--db",
            db.to_str().unwrap(),
            "query",
            "--format",
            "csv",
            sql,
        ])
        .output()
}

/// The CSV answer, or None while the query fails (e.g. before the database is migrated).
pub fn try_query_csv(db: &std::path::Path, sql: &str) -> Option<String> {
    let out = run_query(db, sql).ok()?;
    out.status
        .success()
        .then(|| String::from_utf8(out.stdout).unwrap())
}

/// The CSV answer; panics with kphi's stderr on failure. (For the integration tests that drive
/// the binary.)
pub fn query_csv(db: &std::path::Path, sql: &str) -> String {
    let out = run_query(db, sql).unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Runs the kphi binary in `dir` on the database `k.sqlite` there: (exit code, stdout, stderr).
pub fn kphi_in(dir: &std::path::Path, args: &[&str]) -> (i32, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_kphi"))
        .current_dir(dir)
        .args(["--db", "k.sqlite"])
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

/// Runs a scene until it finishes (`Some`) or, with `stop_at_bed`, until its preparation ends
/// (`None`), on two threads.
pub fn run_scene(
    run: &mut kphi::dem::penetration::SceneRun,
    stop_at_bed: bool,
) -> Option<Box<kphi::dem::penetration::JobResult>> {
    use kphi::dem::penetration::{RunControl, RunStatus};
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let threads = std::sync::atomic::AtomicUsize::new(2);
    let mut progress = |_: &kphi::dem::penetration::Progress| {};
    let mut control = RunControl {
        stop_at_preparation_end: stop_at_bed,
        ..RunControl::new(&cancel, &threads, &mut progress)
    };
    match run.run(&mut control).expect("run") {
        RunStatus::Finished(r) => Some(r),
        RunStatus::BedReady(_) => None,
        RunStatus::Interrupted => panic!("interrupted"),
    }
}
