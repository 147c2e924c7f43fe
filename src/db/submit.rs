//! Submitting a sweep: its campaign, new jobs and beds, and the links between them.

use super::rows::*;
use super::{Db, Result};
use crate::sweep::params::Value;
use crate::sweep::{ExpandedJob, Sweep};
use rusqlite::params;

fn number(job: &ExpandedJob, key: &str) -> Option<f64> {
    match job.params.get(key) {
        Some(Value::Number(x)) => Some(*x),
        _ => None,
    }
}
fn text(job: &ExpandedJob, key: &str) -> Option<String> {
    match job.params.get(key) {
        Some(Value::Text(s)) => Some(s.clone()),
        _ => None,
    }
}

impl Db {
    /// Adds a sweep's campaign, its new jobs and its links, in one transaction. Existing jobs
    /// are linked, never duplicated; submitting the same file twice adds nothing.
    pub fn submit(
        &mut self,
        sweep: &Sweep,
        estimate: &dyn Fn(&ExpandedJob) -> JobEstimate,
        now: f64,
    ) -> Result<SubmitSummary> {
        self.write(|tx| {
            let campaign_created = tx
                .execute(
                    "INSERT OR IGNORE INTO campaigns (name, description, sweep_file, sweep_text, created_at) VALUES (?1, ?2, ?3, ?4, ?5)",
                    params![sweep.name, sweep.description, sweep.file, sweep.text, now],
                )?
                == 1;
            let mut summary = SubmitSummary {
                campaign_created,
                ..SubmitSummary::default()
            };
            {
                let mut insert_job = tx
                    .prepare(
                        "INSERT OR IGNORE INTO jobs (job_key, kind, params_json, model_version, preset, grain_shape, grain_diameter, grain_density,
                            shear_modulus, poisson_ratio, restitution, friction_gg, friction_gi, friction_gw, rolling_friction,
                            container_diameter, intruder_diameter, intruder_speed, target_depth, dt_fraction, protocol, seed,
                            estimated_cost, estimated_memory, priority, bed_key, created_at, updated_at)
                         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, ?21, ?22, ?23, ?24, ?25, ?26, ?27, ?27)",
                    )?;
                let mut raise_bed_priority = tx
                    .prepare("UPDATE jobs SET priority = ?2 WHERE job_key = ?1 AND priority < ?2")?;
                let mut insert_link = tx
                    .prepare(
                        "INSERT OR IGNORE INTO campaign_jobs (campaign, job_key, study, parameter, value, replica) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                    )?;
                for job in &sweep.jobs {
                    let seed = match job.params.get("seed") {
                        Some(Value::Integer(s)) => *s as i64,
                        _ => 0,
                    };
                    let e = estimate(job);
                    let bed_priority = e.bed_cost + e.cost;
                    let triaxial = crate::sweep::params::is_triaxial(&job.params);
                    // An element test is one job: no bed, no bed link.
                    let rows = if triaxial {
                        vec![(&job.key, "triaxial", &job.canonical_json, e.cost, e.cost, None)]
                    } else {
                        vec![
                            (
                                &job.bed_key,
                                "bed",
                                &job.bed_json,
                                e.bed_cost,
                                bed_priority,
                                None,
                            ),
                            (
                                &job.key,
                                "penetration",
                                &job.canonical_json,
                                e.cost,
                                e.cost,
                                Some(&job.bed_key),
                            ),
                        ]
                    };
                    // The scene's columns stay empty for an element test, which has no scene.
                    let scene_number = |key: &str| if triaxial { None } else { number(job, key) };
                    for (key, kind, json, cost, priority, bed) in rows {
                        let penetration = kind != "bed";
                        let inserted = insert_job
                            .execute(params![
                                key,
                                kind,
                                json,
                                crate::dem::MODEL_VERSION,
                                job.preset,
                                text(job, "grain.shape"),
                                number(job, "grain.diameter"),
                                number(job, "grain.density"),
                                number(job, "grain.shear_modulus"),
                                number(job, "grain.poisson_ratio"),
                                number(job, "grain.restitution"),
                                number(job, "friction.grain_grain"),
                                scene_number("friction.grain_intruder"),
                                scene_number("friction.grain_wall"),
                                number(job, "friction.rolling"),
                                scene_number("container.diameter"),
                                scene_number("intruder.diameter"),
                                if kind == "penetration" {
                                    number(job, "intruder.speed")
                                } else {
                                    None
                                },
                                if kind == "penetration" {
                                    number(job, "penetration.target_depth")
                                } else {
                                    None
                                },
                                number(job, "numerics.dt_fraction"),
                                if triaxial {
                                    None
                                } else {
                                    text(job, "preparation.protocol")
                                },
                                seed,
                                cost,
                                e.memory,
                                priority,
                                bed,
                                now
                            ])?;
                        match (inserted, penetration) {
                            (1, true) => summary.new_jobs += 1,
                            (1, false) => summary.new_beds += 1,
                            (_, false) => {
                                raise_bed_priority
                                    .execute(params![key, priority])?;
                            }
                            _ => {}
                        }
                    }
                    // A policy, not an identity: a later campaign asking for it sets it.
                    if !triaxial && text(job, "numerics.on_blowup").as_deref() == Some("halve-dt") {
                        tx.execute(
                            "UPDATE jobs SET on_blowup = 'halve-dt' WHERE job_key = ?1",
                            [&job.key],
                        )?;
                    }
                    summary.new_links += insert_link
                        .execute(params![
                            sweep.name,
                            job.key,
                            job.study,
                            job.parameter,
                            job.value,
                            job.replica
                        ])?;
                    if triaxial {
                        continue;
                    }
                    insert_link
                        .execute(params![
                            sweep.name,
                            job.bed_key,
                            "(beds)",
                            "",
                            Option::<String>::None,
                            0
                        ])?;
                }
            }
            summary.existing_jobs = sweep.unique_job_count() - summary.new_jobs;
            Ok(summary)
        })
    }
}
