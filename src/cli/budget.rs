//! `kphi report budget --campaign C [--campaign C2@other.sqlite …]`: the error of one run of each
//! preset against its predicted wall time, from the knob tables of one-at-a-time campaigns
//! (`pipeline::budget` says how), with the Pareto front and the cheapest preset within an error
//! budget; `--out DIR` writes `budget.csv`, `budget.svg/.png` and its caption.

use super::*;
use crate::pipeline::budget::{
    at_baseline, cheapest_within, knob_effect, pareto_front, preset_budget, KnobEffect,
    PresetBudget, Quantity,
};
use crate::pipeline::convergence::{error_bar_check, knob_tables, knob_value};
use crate::plots::budget::{budget_figure, BudgetPoint};

/// Effects, baseline values and scatter gathered over the campaigns.
#[derive(Default)]
struct Gathered {
    k_effects: Vec<KnobEffect>,
    phi_effects: Vec<KnobEffect>,
    /// Each campaign's seed-to-seed scatter at its baseline (three seeds at least).
    scatters: Vec<Scatter>,
    sources: Vec<String>,
    notes: Vec<String>,
}

/// The seed-to-seed scatter of one campaign's baseline, and the scene it was measured on.
struct Scatter {
    scene: crate::dem::scene::SceneDescription,
    k_sd: f64,
    phi_sd: Option<f64>,
    seeds: usize,
}

impl Gathered {
    /// σ_stat of a preset: the scatter measured at its own scene (on the scale of every studied
    /// knob), from the campaign with the most seeds there.
    fn scatter_at(&self, scene: &crate::dem::scene::SceneDescription) -> Option<&Scatter> {
        self.scatters
            .iter()
            .filter(|s| at_baseline(scene, &s.scene))
            .max_by_key(|s| s.seeds)
    }
}

fn gather(
    db_path: &Path,
    specs: &[String],
    k_window: Option<crate::pipeline::k_window::KWindow>,
) -> anyhow::Result<Result<Gathered, String>> {
    let mut g = Gathered::default();
    for spec in specs {
        let rows = match crate::pipeline::campaign_source::load_rows_with(spec, db_path, k_window)?
        {
            Ok((rows, notes)) => {
                g.notes.extend(notes);
                rows
            }
            Err(message) => return Ok(Err(message)),
        };
        let intruder_diameter = rows
            .iter()
            .find_map(|r| knob_value("intruder.diameter", &r.params_json))
            .unwrap_or(0.03);
        let baseline_row = rows.iter().find(|r| r.parameter.is_empty());
        for table in knob_tables(&rows) {
            if g.k_effects.iter().any(|e| e.knob == table.knob) {
                g.notes.push(format!(
                    "{}: also varied in {spec}; the first campaign's table is used",
                    table.knob
                ));
                continue;
            }
            g.k_effects
                .push(knob_effect(&table, Quantity::KPhi, intruder_diameter));
            g.phi_effects
                .push(knob_effect(&table, Quantity::Phi, intruder_diameter));
        }
        let mut seen = std::collections::BTreeSet::new();
        let base: Vec<_> = rows
            .iter()
            .filter(|r| r.parameter.is_empty() && seen.insert(r.job_key.clone()))
            .collect();
        let pairs = |pick: fn(&crate::db::ConvergenceRow) -> Option<(f64, f64)>| {
            base.iter().filter_map(|r| pick(r)).collect::<Vec<_>>()
        };
        // The scatter of the baseline seeds (three at least), and its scene.
        let k_check = error_bar_check(&pairs(|r| Some((r.k_phi?, r.k_phi_stderr?))));
        let scene = baseline_row
            .and_then(|r| crate::sweep::params::params_from_json(&r.params_json).ok())
            .map(|p| crate::sweep::params::scene_from_params(&p));
        if let (Some(check), Some(scene)) = (k_check, scene) {
            g.scatters.push(Scatter {
                scene,
                k_sd: check.sample_sd,
                phi_sd: error_bar_check(&pairs(|r| Some((r.phi_deg?, r.phi_error_deg?))))
                    .map(|c| c.sample_sd),
                seeds: check.n,
            });
        }
        g.sources.push(source_label(spec, db_path));
    }
    Ok(Ok(g))
}

/// Each part of a source and where it was read (database or export directory).
fn source_label(spec: &str, db_path: &Path) -> String {
    crate::pipeline::campaign_source::parse_source(spec, db_path)
        .iter()
        .map(|p| {
            let kind = if p.is_export() { "export" } else { "database" };
            format!("{} ({kind} {})", p.campaign, p.path.display())
        })
        .collect::<Vec<_>>()
        .join(" + ")
}

/// The scene and predicted wall time (bed + penetration, seconds) of one job of a preset.
fn preset_job(
    preset: &str,
    model: &crate::pipeline::cost::CostModel,
) -> Option<(crate::dem::scene::SceneDescription, Option<f64>)> {
    let text = format!("name = \"budget\"\n[base]\npreset = \"{preset}\"\n");
    let sweep = sweep::parse("(preset)", &text, ExpandOptions::default()).ok()?;
    let job = sweep.jobs.first()?;
    let scene = crate::sweep::params::scene_from_params(&job.params);
    let seconds = match (
        model.predict("bed", &job.bed_json),
        model.predict("penetration", &job.canonical_json),
    ) {
        (Some(b), Some(p)) => Some(b.seconds() + p.seconds()),
        _ => None,
    };
    Some((scene, seconds))
}

/// A knob's scale value: four significant digits, in exponent form when small.
fn scale_text(x: f64) -> String {
    if x != 0.0 && x.abs() < 1e-3 {
        format!("{x:.2e}")
    } else {
        format!("{:.4}", x)
    }
}

fn print_budget(quantity: &str, b: &PresetBudget, digits: usize) {
    println!(
        "  {quantity}: b = {:+.digits$}, Σσ_Δ² = {:.digits$}, σ_stat = {}, E = {:.digits$}{}",
        b.bias,
        b.sigma_squared,
        b.stat
            .map_or("not measured here".into(), |s| format!("{s:.digits$}")),
        b.error,
        if b.complete() { "" } else { " (a lower bound)" }
    );
    for t in &b.terms {
        println!(
            "    {:<36} x = {:<10} Δ = {:+.digits$} ± {:.digits$}",
            t.knob,
            scale_text(t.x),
            t.delta,
            t.sigma
        );
    }
    for (knob, x, (lo, hi)) in &b.outside {
        println!(
            "    {knob:<36} x = {:<10} outside the studied {}–{}: not counted",
            scale_text(*x),
            scale_text(*lo),
            scale_text(*hi)
        );
    }
}

pub(super) fn budget(
    db_path: &Path,
    campaigns: &[String],
    presets: &[String],
    error_budget: Option<f64>,
    out: Option<&Path>,
    window: Option<crate::pipeline::k_window::KWindow>,
) -> anyhow::Result<i32> {
    let g = match gather(db_path, campaigns, window)? {
        Ok(g) => g,
        Err(message) => {
            eprintln!("error: {message}");
            return Ok(2);
        }
    };
    if g.k_effects.is_empty() {
        eprintln!("error: the campaigns given vary no knob one at a time");
        return Ok(2);
    }
    let (model, _) = predict::cost_model(db_path);
    let names: Vec<String> = if presets.is_empty() {
        crate::dem::scene::PRESET_NAMES
            .iter()
            .map(|s| s.to_string())
            .collect()
    } else {
        presets.to_vec()
    };
    let mut points = Vec::new();
    let mut rows = Vec::new();
    let mut off_front = Vec::new();
    for name in &names {
        let Some((scene, seconds)) = preset_job(name, &model) else {
            eprintln!(
                "error: --presets: {name:?} is not a preset (allowed: {})",
                crate::dem::scene::PRESET_NAMES.join(", ")
            );
            return Ok(2);
        };
        let scatter = g.scatter_at(&scene);
        let k = preset_budget(name, &scene, &g.k_effects, scatter.map(|s| s.k_sd));
        let phi = preset_budget(name, &scene, &g.phi_effects, scatter.and_then(|s| s.phi_sd));
        println!(
            "\n{name}: predicted {} per job",
            seconds.map_or("unknown".into(), progress::format_seconds)
        );
        print_budget("K_φ", &k, 1);
        print_budget("φ (°)", &phi, 2);
        // A preset outside a studied knob's range misses a term known to exist: its E is not
        // comparable with the others', so it stays off the front and the figure.
        let covered = k.outside.is_empty() && phi.outside.is_empty();
        if !covered {
            off_front.push(name.clone());
        }
        if let (Some(s), false, true) = (seconds, k.terms.is_empty(), covered) {
            points.push(BudgetPoint {
                preset: name.clone(),
                minutes: s / 60.0,
                k_error: k.error,
                k_lower_bound: !k.complete(),
                phi_error: phi.error,
                phi_lower_bound: !phi.complete(),
            });
        }
        rows.push((name.clone(), seconds, k, phi));
    }
    if let Some(first) = rows.first() {
        if !first.2.missing.is_empty() {
            println!(
                "\nknobs not studied by these campaigns (every E above is a lower bound): {}",
                first.2.missing.join(", ")
            );
        }
    }
    for note in &g.notes {
        println!("note: {note}");
    }
    let k_costs: Vec<(f64, f64)> = points.iter().map(|p| (p.minutes, p.k_error)).collect();
    let phi_costs: Vec<(f64, f64)> = points.iter().map(|p| (p.minutes, p.phi_error)).collect();
    let k_front = pareto_front(&k_costs);
    let phi_front = pareto_front(&phi_costs);
    let names_of = |front: &[usize]| {
        front
            .iter()
            .map(|&i| points[i].preset.clone())
            .collect::<Vec<_>>()
            .join(" → ")
    };
    println!(
        "\nPareto front, cheapest first: K_φ {}; φ {}",
        names_of(&k_front),
        names_of(&phi_front)
    );
    if !off_front.is_empty() {
        println!(
            "not compared (a studied knob's range does not cover them): {}",
            off_front.join(", ")
        );
    }
    if let Some(limit) = error_budget {
        match cheapest_within(&k_costs, limit) {
            Some(i) => println!(
                "cheapest preset with E(K_φ) ≤ {limit}: {} ({:.0} min, E = {:.1}{})",
                points[i].preset,
                points[i].minutes,
                points[i].k_error,
                if points[i].k_lower_bound {
                    ", a lower bound"
                } else {
                    ""
                }
            ),
            None => println!("no preset has E(K_φ) ≤ {limit}"),
        }
    }
    println!("\nE = √(b² + Σσ_Δ² + σ_stat²) for one run; b = Σ Δ_k at the preset's value of each knob, relative to the finest studied (interpolated in d/R, D₁/D_c, R/H, or the value; never extrapolated); σ_stat = the seed-to-seed sd measured at the preset's own scene (a campaign's baseline at the preset's value of every studied knob), else not counted.");
    if let Some(out) = out {
        std::fs::create_dir_all(out)?;
        let mut csv = String::from("preset,predicted_seconds,k_bias,k_sigma_sum_sq,k_stat,k_error,k_complete,phi_bias,phi_sigma_sum_sq,phi_stat,phi_error,phi_complete,outside,missing\n");
        for (name, seconds, k, phi) in &rows {
            let opt = |x: Option<f64>| x.map_or(String::new(), |v| v.to_string());
            csv.push_str(&format!(
                "{name},{},{},{},{},{},{},{},{},{},{},{},\"{}\",\"{}\"\n",
                opt(*seconds),
                k.bias,
                k.sigma_squared,
                opt(k.stat),
                k.error,
                k.complete(),
                phi.bias,
                phi.sigma_squared,
                opt(phi.stat),
                phi.error,
                phi.complete(),
                k.outside
                    .iter()
                    .map(|o| o.0.clone())
                    .collect::<Vec<_>>()
                    .join(" "),
                k.missing.join(" ")
            ));
        }
        std::fs::write(out.join("budget.csv"), csv)?;
        let title = format!(
            "Error of one run against its cost{}, kphi {COMMIT}, {}",
            window.map_or(String::new(), |w| format!(" (K_φ over {})", w.label())),
            today()
        );
        budget_figure(&out.join("budget"), &title, &points, (&k_front, &phi_front))?;
        std::fs::write(
            out.join("budget.caption.txt"),
            format!(
                "Error budget of one run per preset against its predicted wall time per job (bed and penetration, this database's recorded rates). Campaigns: {}. Commit: {COMMIT}. Date: {}.\nE = √(b² + Σσ_Δ² + σ_stat²), b = Σ_k Δ_k at the preset's value of each knob relative to the finest studied value (kphi report convergence), interpolated, never extrapolated. K_φ: {}. Filled: every studied knob covers the preset and its scatter was measured; hollow with an arrow (≥): a lower bound (knobs not studied: {}). Presets outside a studied knob's range are not drawn ({}). Line: the Pareto front.\n",
                g.sources.join(", "),
                today(),
                match window {
                    Some(w) => format!("every job's linear fit over {}", w.label()),
                    None => "each job's automatic fit".to_string(),
                },
                rows.first().map_or(String::new(), |r| r.2.missing.join(", ")),
                if off_front.is_empty() {
                    "none".to_string()
                } else {
                    off_front.join(", ")
                }
            ),
        )?;
        println!(
            "wrote budget.csv, budget.svg/.png and budget.caption.txt to {}",
            out.display()
        );
    }
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn preset_scene(preset: &str) -> crate::dem::scene::SceneDescription {
        let model = crate::pipeline::cost::CostModel::fit(&[]);
        preset_job(preset, &model).unwrap().0
    }

    /// σ_stat is a preset's own: the scatter measured at its scene, the most seeds winning, and
    /// none for a preset no campaign's baseline sits at.
    #[test]
    fn each_preset_takes_the_scatter_measured_at_its_own_scene() {
        let scatter = |preset: &str, k_sd: f64, seeds: usize| Scatter {
            scene: preset_scene(preset),
            k_sd,
            phi_sd: None,
            seeds,
        };
        let g = Gathered {
            scatters: vec![
                scatter("quick", 1.0, 3),
                scatter("reduced", 2.0, 3),
                scatter("reduced", 3.0, 5),
            ],
            ..Gathered::default()
        };
        assert_eq!(
            g.scatter_at(&preset_scene("quick")).map(|s| s.k_sd),
            Some(1.0)
        );
        assert_eq!(
            g.scatter_at(&preset_scene("reduced")).map(|s| s.k_sd),
            Some(3.0)
        );
        assert!(g.scatter_at(&preset_scene("smoke")).is_none());
    }
}
