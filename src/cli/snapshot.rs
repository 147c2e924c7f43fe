//! `kphi snapshot`: replays a job from its bed to given depths and writes VTK files.

use super::*;

pub(super) fn snapshot(db_path: &Path, job: &str, depths: &str, out: &Path) -> anyhow::Result<i32> {
    use crate::dem::penetration::{RunControl, RunStatus, SceneRun};
    use crate::sweep::units::{parse_quantity, Dimension};
    let mut targets = Vec::new();
    for text in depths.split(',') {
        let t = text.trim();
        let value = if t.chars().any(|c| c.is_alphabetic()) {
            parse_quantity(t, Dimension::Length)
        } else {
            t.parse::<f64>()
                .map_err(|e| sweep::units::QuantityError(e.to_string()))
        };
        match value {
            Ok(v) if v >= 0.0 => targets.push(v),
            _ => {
                eprintln!("error: --depths: '{t}' is not a depth (e.g. \"5 mm\")");
                return Ok(2);
            }
        }
    }
    targets.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let db = Db::open_read_only(db_path)?;
    // The one key resolution of every command: exact or a unique hexadecimal prefix.
    let full_key = match super::names::resolve_key(&db, job)? {
        Ok(k) => k,
        Err(message) => {
            eprintln!("error: {message}");
            return Ok(2);
        }
    };
    let found = db.job_with_bed(&full_key)?;
    let (key, params_json, bed) = match found.len() {
        1 => found[0].clone(),
        0 => {
            eprintln!("error: no penetration job key starts with '{job}'");
            return Ok(2);
        }
        _ => {
            eprintln!("error: '{job}' is ambiguous");
            return Ok(2);
        }
    };
    let params = sweep::params::params_from_json(&params_json).map_err(anyhow::Error::msg)?;
    let scene = sweep::params::scene_from_params(&params);
    if let Some(&deepest) = targets.last() {
        if deepest > scene.target_depth {
            eprintln!(
                "error: --depths: {} mm is deeper than the job's target depth {} mm",
                deepest * 1e3,
                scene.target_depth * 1e3
            );
            return Ok(2);
        }
    }
    let mut run = match bed.as_deref().map(Path::new).filter(|p| p.exists()) {
        Some(path) => {
            let mut run = SceneRun::load(path)?;
            run.adopt_scene(scene.clone()).map_err(anyhow::Error::msg)?;
            run
        }
        None => {
            println!("no prepared bed on disk: preparing one (deterministic, same as the job's)");
            SceneRun::new(scene.clone())
        }
    };
    std::fs::create_dir_all(out)?;
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let threads = std::sync::atomic::AtomicUsize::new(
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
    );
    let mut progress = |_: &crate::dem::penetration::Progress| {};
    for target in targets {
        // Step until the intruder has reached the depth (preparation first if needed).
        loop {
            let reached = run.phase == crate::dem::penetration::Phase::Penetrate
                && run.depth() >= target - 1e-12;
            if reached {
                break;
            }
            let mut control = RunControl {
                stop_after_steps: Some(1),
                ..RunControl::new(&cancel, &threads, &mut progress)
            };
            if let RunStatus::Finished(_) = run.run(&mut control)? {
                break;
            }
        }
        let tag = format!("{}-{:.3}mm", &key[..12], run.depth() * 1e3);
        let grains = out.join(format!("{tag}-grains.vtk"));
        crate::vtk::write_grains(
            &grains,
            &run.sim,
            &format!("kphi job {key} grains at depth {:.3} mm", run.depth() * 1e3),
        )?;
        if let Some(intruder) = run.sim.intruder() {
            crate::vtk::write_intruder(
                &out.join(format!("{tag}-intruder.vtk")),
                intruder,
                48,
                &format!("kphi job {key} intruder"),
            )?;
        }
        println!("{}", grains.display());
    }
    Ok(0)
}
