//! Progress display: one campaign bar (jobs done / total, ETA from the cost estimates) and one
//! line per running job (phase, depth reached of target, particle-steps/s) on a terminal; plain
//! log lines otherwise.

use crate::sched::Event;
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::collections::HashMap;
use std::io::IsTerminal;
use std::time::{Duration, Instant};

pub fn format_seconds(s: f64) -> String {
    if !s.is_finite() {
        return "unknown".into();
    }
    let s = s.max(0.0) as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, (s % 3600) / 60)
    } else if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

fn short(key: &str) -> &str {
    &key[..12.min(key.len())]
}

pub async fn display(
    mut events: tokio::sync::mpsc::UnboundedReceiver<Event>,
    todo: i64,
    done_before: i64,
    remaining_cost: f64,
) {
    let terminal = std::io::stdout().is_terminal();
    let multi = MultiProgress::with_draw_target(if terminal {
        ProgressDrawTarget::stdout()
    } else {
        ProgressDrawTarget::hidden()
    });
    let campaign = multi.add(ProgressBar::new(todo.max(0) as u64));
    campaign.set_style(
        ProgressStyle::with_template("{prefix:.bold} [{bar:30}] {pos}/{len} jobs  {msg}")
            .unwrap()
            .progress_chars("=> "),
    );
    campaign.set_prefix("campaign");
    let mut bars: HashMap<String, ProgressBar> = HashMap::new();
    let mut costs: HashMap<String, f64> = HashMap::new();
    let started = Instant::now();
    let mut cost_done = 0.0;
    let mut finished = 0u64;
    let mut last_plain: HashMap<String, Instant> = HashMap::new();
    let _ = done_before;
    while let Some(event) = events.recv().await {
        match event {
            Event::JobStarted {
                job_key,
                kind,
                attempt,
                estimated_cost,
                threads,
            } => {
                let what = if kind == "bed" { "bed" } else { "job" };
                costs.insert(job_key.clone(), estimated_cost);
                if terminal {
                    let bar = multi.add(ProgressBar::new(1000));
                    bar.set_style(
                        ProgressStyle::with_template("  {prefix} {bar:20} {msg}")
                            .unwrap()
                            .progress_chars("=> "),
                    );
                    bar.set_prefix(short(&job_key).to_string());
                    bar.set_message(format!(
                        "{what} starting (attempt {attempt}, {threads} thread(s))"
                    ));
                    bars.insert(job_key, bar);
                } else {
                    println!(
                        "start {what} {} attempt {attempt} ({threads} thread(s))",
                        short(&job_key)
                    );
                }
            }
            Event::Progress { job_key, progress } => {
                let message = if progress.phase == "penetrate" {
                    format!(
                        "{}: depth {:.1}/{:.1} mm, {:.2} M particle-steps/s",
                        progress.phase,
                        progress.depth * 1e3,
                        progress.target_depth * 1e3,
                        progress.particle_steps_per_second / 1e6
                    )
                } else {
                    format!(
                        "{}: {} grains, {:.2} M particle-steps/s",
                        progress.phase,
                        progress.grains,
                        progress.particle_steps_per_second / 1e6
                    )
                };
                if let Some(bar) = bars.get(&job_key) {
                    bar.set_position((progress.phase_fraction.clamp(0.0, 1.0) * 1000.0) as u64);
                    bar.set_message(message);
                } else if !terminal {
                    let due = last_plain
                        .get(&job_key)
                        .is_none_or(|t| t.elapsed() >= Duration::from_secs(10));
                    if due {
                        println!("{} {message}", short(&job_key));
                        last_plain.insert(job_key, Instant::now());
                    }
                }
            }
            Event::JobFinished {
                job_key,
                outcome,
                detail,
                wall_seconds,
            } => {
                if let Some(bar) = bars.remove(&job_key) {
                    bar.finish_and_clear();
                    multi.remove(&bar);
                }
                if outcome == "done" {
                    cost_done += costs.get(&job_key).copied().unwrap_or(0.0);
                }
                finished += 1;
                campaign.set_position(finished);
                let rate = cost_done / started.elapsed().as_secs_f64().max(1e-9);
                let eta = if rate > 0.0 {
                    format_seconds((remaining_cost - cost_done) / rate)
                } else {
                    "unknown".into()
                };
                campaign.set_message(format!("ETA {eta}"));
                let line = format!(
                    "{} {} in {}{}",
                    short(&job_key),
                    outcome,
                    format_seconds(wall_seconds),
                    if detail.is_empty() {
                        String::new()
                    } else {
                        format!(": {detail}")
                    }
                );
                if terminal {
                    multi.println(line).ok();
                } else {
                    println!("{line}");
                }
            }
            Event::Log(message) => {
                if terminal {
                    multi.println(message).ok();
                } else {
                    println!("{message}");
                }
            }
        }
    }
    campaign.finish_and_clear();
}
