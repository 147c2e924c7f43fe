//! Coarse-grained stress on settled beds (precision notes §4.3): with frictionless container
//! walls the cross-section-averaged σ_zz(z) equals the weight of the grains above, g∫ρ dz, within
//! 2 %; with frictional walls (Janssen: the walls carry part of the weight) the full vertical
//! momentum balance σ̄_zz A = g Σ m Q − Σ_wall f_z Q holds to 1 % of the lithostatic stress.
//! Also: the paper estimator's absolute scale (8/27) and that φ comes out of a penetration job.

mod common;

use kphi::analysis::coarse_grain::{coarse_grain, Estimator, FieldGrid, RingGrid, PAPER_SCALE};
use kphi::dem::penetration::{RunControl, RunStatus, SceneRun};
use kphi::dem::scene::{preset, Protocol, SceneDescription, GRAVITY};
use kphi::pipeline::contact_snapshot;
use std::sync::atomic::{AtomicBool, AtomicUsize};

fn settled_bed(wall_friction: f64) -> SceneRun {
    let scene = SceneDescription {
        protocol: Protocol::Insert,
        friction_grain_wall: wall_friction,
        rolling_friction_wall: if wall_friction > 0.0 { 0.01 } else { 0.0 },
        seed: 11,
        ..preset("smoke").unwrap()
    };
    let mut run = SceneRun::new(scene);
    let cancel = AtomicBool::new(false);
    let threads = AtomicUsize::new(0);
    let mut progress = |_: &kphi::dem::penetration::Progress| {};
    let mut control = RunControl {
        stop_at_preparation_end: true,
        ..RunControl::new(&cancel, &threads, &mut progress)
    };
    match run.run(&mut control).unwrap() {
        RunStatus::BedReady(_) => {}
        _ => panic!("expected a settled bed"),
    }
    // One more step with the boundary contacts kept.
    run.sim.set_record_boundary_contacts(true);
    run.sim.step().unwrap();
    run
}

/// P(Z > x·w) for the 3-D Gaussian of width w cut at 3w and renormalised (the kernel's vertical
/// marginal): density ∝ e^{−z²/2}(1 − e^{−(9 − z²)/2}) on |z| < 3, integrated by Simpson's rule.
fn tail(x: f64) -> f64 {
    let density = |z: f64| {
        if z.abs() >= 3.0 {
            0.0
        } else {
            (-0.5 * z * z).exp() * (1.0 - (-(9.0 - z * z) / 2.0).exp())
        }
    };
    let integrate = |a: f64, b: f64| {
        if b <= a {
            return 0.0;
        }
        let n = 400;
        let h = (b - a) / n as f64;
        let mut s = density(a) + density(b);
        for i in 1..n {
            s += density(a + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        s * h / 3.0
    };
    let x = x.clamp(-3.0, 3.0);
    integrate(x, 3.0) / integrate(-3.0, 3.0)
}

struct Profile {
    z: Vec<f64>,
    sigma_zz_area: Vec<f64>,
}

fn planar_profile(field: &FieldGrid) -> Profile {
    let g = &field.grid;
    let mut z = Vec::new();
    let mut sums = Vec::new();
    for l in 0..g.n_z {
        let mut s = 0.0;
        for k in 0..g.n_r {
            s += field.cell(k, l).stress[8] * g.ring_area(k);
        }
        z.push(g.z_centre(l));
        sums.push(s);
    }
    Profile {
        z,
        sigma_zz_area: sums,
    }
}

fn grid_for(run: &SceneRun, width: f64) -> RingGrid {
    let container_radius = 0.5 * run.scene.container_diameter;
    let spacing = width;
    let reach = 3.0 * width;
    RingGrid {
        dr: spacing,
        dz: spacing,
        n_r: ((container_radius + reach) / spacing).ceil() as usize,
        n_z: ((run.scene.bed_height + reach) / spacing).ceil() as usize,
        z0: 0.0,
        azimuth_spacing: spacing,
    }
}

#[test]
fn sigma_zz_carries_the_weight_with_frictionless_walls_and_balances_momentum_with_frictional_ones()
{
    for wall_friction in [0.0, 0.3] {
        let run = settled_bed(wall_friction);
        let d = run.scene.grain_diameter;
        let w = 0.5 * d;
        let snapshot = contact_snapshot(&run.sim);
        let grid = grid_for(&run, w);
        let started = std::time::Instant::now();
        let field = coarse_grain(&snapshot, &grid, Estimator::Gauss { width: w }, d);
        let seconds = started.elapsed().as_secs_f64();
        let profile = planar_profile(&field);
        let p = run.sim.particles();
        let surface = kphi::dem::measure::measure_bed(
            p,
            0.5 * run.scene.container_diameter,
            0.0,
            None,
            d,
            None,
        )
        .surface_height;
        let wall_contacts: Vec<_> = run
            .sim
            .boundary_contacts()
            .iter()
            .filter(|b| b.wall == Some(1))
            .collect();
        let mut worst_weight: f64 = 0.0;
        let mut worst_balance: f64 = 0.0;
        let mut checked = 0;
        for (l, &z) in profile.z.iter().enumerate() {
            if z < 3.0 * w || z > surface - 3.0 * w - 0.5 * d {
                continue;
            }
            let weight_above: f64 = (0..p.len())
                .map(|i| p.mass()[i] * GRAVITY * tail((z - p.position()[i][2]) / w))
                .sum();
            let wall_support: f64 = wall_contacts
                .iter()
                .map(|b| b.force[2] * tail((z - b.point[2]) / w))
                .sum();
            let measured = profile.sigma_zz_area[l];
            let lithostatic = weight_above.max(1e-12);
            worst_weight = worst_weight.max(((measured - weight_above) / lithostatic).abs());
            worst_balance =
                worst_balance.max(((measured - (weight_above - wall_support)) / lithostatic).abs());
            checked += 1;
        }
        println!(
            "wall friction {wall_friction}: {checked} levels, |σ̄A − W|/W ≤ {worst_weight:.4}, balance residual ≤ {worst_balance:.4}, coarse-graining {seconds:.2} s for {} cells, {} contacts",
            grid.cells(),
            snapshot.contacts.len()
        );
        assert!(checked >= 5);
        assert!(
            worst_balance < 0.01,
            "momentum balance residual {worst_balance}"
        );
        if wall_friction == 0.0 {
            assert!(worst_weight < 0.02, "σ_zz vs weight {worst_weight}");
        } else {
            // Janssen: the walls carry a share of the weight far above the balance residual
            // (small here: the smoke bed is only 7.5 d deep).
            assert!(
                worst_weight > 4.0 * worst_balance,
                "walls carried nothing: {worst_weight} vs residual {worst_balance}"
            );
        }
        if wall_friction == 0.0 {
            // The paper estimator is eq 9 as printed: its scale is the volume fraction of
            // contained centres, 8/27, of the continuum stress.
            let paper = coarse_grain(&snapshot, &grid, Estimator::Paper { grain_diameter: d }, d);
            let gauss_profile = profile;
            let paper_profile = planar_profile(&paper);
            let mut ratios = Vec::new();
            for (l, &z) in gauss_profile.z.iter().enumerate() {
                if z > 2.0 * d && z < surface - 2.5 * d {
                    ratios.push(paper_profile.sigma_zz_area[l] / gauss_profile.sigma_zz_area[l]);
                }
            }
            let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
            println!("paper/gauss σ_zz ratio {mean:.4} (8/27 = {PAPER_SCALE:.4})");
            assert!((mean / PAPER_SCALE - 1.0).abs() < 0.15, "{mean}");
        }
    }
}

fn kphi(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_kphi"))
        .args(args)
        .output()
        .unwrap()
}

/// The first result row of `kphi query --format csv SQL`, as text fields.
fn first_row(db: &str, sql: &str) -> Vec<String> {
    let text = common::query_csv(std::path::Path::new(db), sql);
    text.lines()
        .nth(1)
        .unwrap_or_else(|| panic!("no rows for {sql}"))
        .split(',')
        .map(|v| v.to_string())
        .collect()
}

/// A finished job has φ from its stress field in `fits` and `fig7_points`, a sensitivity table,
/// exportable grids (CSV + VTK read back), and `kphi fig7` writes its files.
#[test]
fn a_smoke_job_yields_phi_field_exports_and_the_fig7_files() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("k.sqlite");
    let db = db.to_str().unwrap();
    let sweep = concat!(env!("CARGO_MANIFEST_DIR"), "/sweeps/smoke.toml");
    let out = kphi(&["--db", db, "run", sweep, "--field-grids"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let row: Vec<f64> = first_row(
        db,
        "SELECT phi_deg, phi_spread_deg, k_theory, k_residual FROM fig7_points",
    )
    .iter()
    .map(|v| v.parse().unwrap())
    .collect();
    assert!(row[0] > 5.0 && row[0] < 50.0, "φ = {}", row[0]);
    let k_theory = kphi::analysis::malt::k_of_phi_deg(row[0]).unwrap();
    assert!((row[2] - k_theory).abs() < 1e-9 * k_theory);
    let counts: Vec<i64> = first_row(
        db,
        "SELECT COUNT(*), COUNT(DISTINCT estimator) FROM phi_estimates",
    )
    .iter()
    .map(|v| v.parse().unwrap())
    .collect();
    assert!(counts[0] >= 12 && counts[1] >= 2, "{counts:?}");

    let job = first_row(db, "SELECT job_key FROM fig7_points").remove(0);
    let fields = dir.path().join("fields");
    let out = kphi(&[
        "--db",
        db,
        "export",
        "fields",
        &job[..10],
        "--out",
        fields.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let vtk = vtkio::Vtk::import(fields.join("fields_000.vtk")).unwrap();
    match vtk.data {
        vtkio::model::DataSet::ImageData { extent, .. } => {
            assert!(matches!(extent, vtkio::model::Extent::Dims([nr, nz, 1]) if nr > 5 && nz > 5))
        }
        other => panic!("not an image: {other:?}"),
    }
    let csv = std::fs::read_to_string(fields.join("fields_000_paper.csv")).unwrap();
    assert!(csv.starts_with("r_m,z_m,sigma_rr"));
    assert!(csv.lines().count() > 50);

    let fig = dir.path().join("fig7");
    let out = kphi(&["--db", db, "fig7", "--out", fig.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for name in [
        "fig7_points.csv",
        "theory_curve.csv",
        "fig7.svg",
        "fig7.png",
        "fdr_base.svg",
        "fdr_base.png",
    ] {
        let len = std::fs::metadata(fig.join(name))
            .map(|m| m.len())
            .unwrap_or(0);
        assert!(len > 100, "{name}: {len} bytes");
    }
    let svg = std::fs::read_to_string(fig.join("fig7.svg")).unwrap();
    assert!(svg.contains("MALT"), "the legend text is rendered");
    // Over a common window of the travel, each job's K_φ is the least-squares slope of its
    // stored curve there, computed here by hand.
    let curve: Vec<(f64, f64)> = common::query_csv(
        std::path::Path::new(db),
        &format!(
            "SELECT quote(h), quote(p) FROM fdr_samples WHERE job_key = '{job}' ORDER BY sample"
        ),
    )
    .lines()
    .skip(1)
    .map(|l| {
        let (h, p) = l.split_once(',').unwrap();
        (h.parse().unwrap(), p.parse().unwrap())
    })
    .collect();
    let (h_first, h_last) = (curve[0].0, curve[curve.len() - 1].0);
    let (lo, hi) = (
        h_first + 0.31 * (h_last - h_first),
        h_first + 0.87 * (h_last - h_first),
    );
    let inside: Vec<(f64, f64)> = curve
        .iter()
        .copied()
        .filter(|&(h, _)| h >= lo && h <= hi)
        .collect();
    let n = inside.len() as f64;
    let (mh, mp) = (
        inside.iter().map(|x| x.0).sum::<f64>() / n,
        inside.iter().map(|x| x.1).sum::<f64>() / n,
    );
    let slope = inside.iter().map(|x| (x.0 - mh) * (x.1 - mp)).sum::<f64>()
        / inside.iter().map(|x| (x.0 - mh).powi(2)).sum::<f64>();
    let windowed = dir.path().join("fig7-window");
    let window = format!("{lo},{hi}");
    let out = kphi(&[
        "--db",
        db,
        "fig7",
        "--out",
        windowed.to_str().unwrap(),
        "--k-window",
        &window,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(windowed.join("fig7_points.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let column = header.iter().position(|c| *c == "k_phi_window").unwrap();
    let k_window: f64 = csv
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(column)
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        (k_window - slope).abs() <= 1e-6 * slope.abs().max(1.0),
        "K_φ over h̃ {lo}–{hi}: {k_window} against the slope by hand {slope} ({} samples)",
        inside.len()
    );
    let caption = std::fs::read_to_string(windowed.join("fig7.caption.txt")).unwrap();
    assert!(caption.contains("common window"), "{caption}");
    // A reversed window is refused, naming the option, and writes nothing.
    let refused = dir.path().join("fig7-refused");
    let out = kphi(&[
        "--db",
        db,
        "fig7",
        "--out",
        refused.to_str().unwrap(),
        "--k-window",
        "1.6,0.8",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--k-window"));
    assert!(!refused.exists());
    // `analyse` measures φ again from the stored configurations; a job this build stored reads
    // back to the same readings, windows and slope profile, bit for bit.
    let measurement = |db: &str| {
        common::query_csv(
            std::path::Path::new(db),
            "SELECT subject, reading, estimator, strain_rate_threshold, configurations, quote(phi_deg), quote(error_deg), zone_cells, quote(window_h_min), quote(window_h_max), regime_c_reached, converged FROM phi_readings WHERE subject_kind = 'job' ORDER BY 1, 2, 3, 4, 5",
        ) + &common::query_csv(
            std::path::Path::new(db),
            "SELECT job_key, quote(h_s), quote(slope), quote(stderr), points FROM slope_profiles ORDER BY 1, 2",
        )
    };
    let before = measurement(db);
    assert!(before.contains("mohr-coulomb"), "{before}");
    // A user-chosen fit range is stored beside the automatic fit, with the same φ.
    let out = kphi(&["--db", db, "analyse", "--fit-range", "0.3,1.2"]);
    assert_eq!(measurement(db), before);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let manual = first_row(
        db,
        "SELECT fit_h_min, fit_h_max, phi_deg IS NOT NULL FROM fits WHERE method = 'manual'",
    );
    assert_eq!(manual, ["0.3", "1.2", "1"], "{manual:?}");
    let out = kphi(&["--db", db, "analyse", "--fit-range", "1.2,0.3"]);
    assert_eq!(out.status.code(), Some(2));
    // Every co-moving configuration is stored: the job's own window (the last third of the
    // travel) uses some of them; a φ window chosen at analysis time can take all of them.
    let own: Vec<i64> = first_row(
        db,
        "SELECT configurations FROM phi_readings WHERE subject_kind = 'job' AND reading = 'mohr-coulomb' AND strain_rate_threshold = 0.02",
    )
    .iter()
    .map(|v| v.parse().unwrap())
    .collect();
    let out = kphi(&[
        "--db",
        db,
        "analyse",
        "--campaign",
        "smoke",
        "--phi-window",
        "0,5",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let pooled = first_row(
        db,
        "SELECT max(all_configurations), min(window_h_min), max(window_h_max) FROM phi_readings WHERE subject_kind = 'point' AND reading = 'mohr-coulomb'",
    );
    assert!(
        pooled[0].parse::<i64>().unwrap() > own[0],
        "{pooled:?} vs {own:?}"
    );
    assert_eq!(pooled[1].parse::<f64>().unwrap(), 0.0, "{pooled:?}");
    assert_eq!(pooled[2].parse::<f64>().unwrap(), 5.0, "{pooled:?}");
    let setting = first_row(
        db,
        "SELECT replace(value, ',', ' to ') FROM campaign_settings WHERE key = 'phi_window'",
    );
    assert_eq!(setting, ["0 to 5"]);
    let out = kphi(&["--db", db, "analyse", "--phi-window", "0,5"]);
    assert_eq!(out.status.code(), Some(2), "a φ window needs its campaign");
    // Unknown campaigns and shapes are refused with the value and what is allowed.
    let out = kphi(&[
        "--db",
        db,
        "fig7",
        "--campaign",
        "nosuch",
        "--out",
        fig.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("nosuch"));
    let out = kphi(&[
        "bench", "--grains", "100", "--steps", "1", "--shape", "cube",
    ]);
    assert_eq!(out.status.code(), Some(2));
    // clap refuses it, naming the value and the allowed ones.
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("cube") && stderr.contains("sphere, dimer, trimer"),
        "{stderr}"
    );
    // A job without stored grids says how to get them.
    let out = kphi(&[
        "--db",
        db,
        "export",
        "fields",
        "nosuchjob",
        "--out",
        fields.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
}
