//! Where the rows of a convergence report come from: a campaign in a database, or in an export
//! directory (the CSVs `kphi export` writes into `results/NAME/`). Databases are regenerated and
//! do not outlive a machine; the exports are committed, so a knob campaign run today can be
//! compared with a baseline exported in an earlier session. A source is
//! `PART[+PART…]`, each part `NAME` (in the default database), `NAME@FILE` (another database) or
//! `NAME@DIR` (an export directory); the parts' rows are merged, a job already given by an
//! earlier part being skipped (the same job key is the same run).

use super::k_window::{self, KWindow};
use crate::db::{ConvergenceRow, Db};
use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

/// One part of a source.
#[derive(Clone, Debug, PartialEq)]
pub struct SourcePart {
    pub campaign: String,
    pub path: PathBuf,
}

impl SourcePart {
    /// An export directory (else a database file).
    pub fn is_export(&self) -> bool {
        self.path.is_dir()
    }
}

/// The parts of a source specification, in order.
pub fn parse_source(spec: &str, default_db: &Path) -> Vec<SourcePart> {
    spec.split('+')
        .map(|part| match part.split_once('@') {
            Some((name, path)) => SourcePart {
                campaign: name.to_string(),
                path: PathBuf::from(path),
            },
            None => SourcePart {
                campaign: part.to_string(),
                path: default_db.to_path_buf(),
            },
        })
        .collect()
}

/// The finished penetration jobs of every part, merged; `Err` says which part is missing or
/// empty (for the user), `Ok(Err)` likewise; a broken file is the outer error.
pub fn load_rows(
    spec: &str,
    default_db: &Path,
) -> anyhow::Result<Result<Vec<ConvergenceRow>, String>> {
    Ok(load_rows_with(spec, default_db, None)?.map(|(rows, _)| rows))
}

/// As [`load_rows`], with every job's K_φ refitted over `k_window` from its stored curve when
/// given (`pipeline::k_window`); the notes name the jobs whose curve does not cover it.
pub fn load_rows_with(
    spec: &str,
    default_db: &Path,
    k_window: Option<KWindow>,
) -> anyhow::Result<Result<(Vec<ConvergenceRow>, Vec<String>), String>> {
    let mut notes = Vec::new();
    let mut merged: Vec<ConvergenceRow> = Vec::new();
    let mut seen: HashSet<String> = HashSet::new();
    let parts = parse_source(spec, default_db);
    // Every part is checked before any file is opened, so a typo late in a long spec is not
    // reported after a slow read of the parts before it.
    if parts.iter().any(|part| part.campaign.is_empty()) {
        return Ok(Err(format!("--campaign {spec}: a part names no campaign")));
    }
    for part in parts {
        if !part.path.exists() {
            return Ok(Err(format!(
                "--campaign {spec}: {} does not exist (a database file or an export directory)",
                part.path.display()
            )));
        }
        let mut rows = if part.is_export() {
            match rows_from_export(&part.path, &part.campaign) {
                Ok(rows) => rows,
                Err(message) => return Ok(Err(format!("--campaign {spec}: {message}"))),
            }
        } else {
            Db::open_read_only(&part.path)?.convergence_rows(&part.campaign)?
        };
        if let Some(window) = k_window {
            let travel = matches!(window, KWindow::Travel(..));
            if part.is_export() {
                let curves = match curves_from_export(&part.path) {
                    Ok(curves) => curves,
                    Err(message) => return Ok(Err(format!("--campaign {spec}: {message}"))),
                };
                notes.extend(k_window::refit_rows(&mut rows, window, |r| {
                    curves
                        .get(&r.job_key)
                        .map(|(h, offset, p)| k_window::Curve {
                            h_s: h
                                .iter()
                                .map(|x| if travel { *x } else { x + offset })
                                .collect(),
                            p: p.clone(),
                        })
                }));
            } else {
                let db = Db::open_read_only(&part.path)?;
                let mut failure = None;
                notes.extend(k_window::refit_rows(&mut rows, window, |r| {
                    let samples = db
                        .fdr_with_hs(&r.job_key)
                        .map_err(|e| failure = Some(e))
                        .ok()?;
                    let h_s: Option<Vec<f64>> = samples
                        .iter()
                        .map(|s| if travel { Some(s.0) } else { s.1 })
                        .collect();
                    Some(k_window::Curve {
                        h_s: h_s?,
                        p: samples.iter().map(|s| s.2).collect(),
                    })
                }));
                if let Some(e) = failure {
                    return Err(e.into());
                }
            }
        }
        if rows.is_empty() {
            return Ok(Err(format!(
                "--campaign {spec}: campaign {:?} has no finished penetration jobs in {}",
                part.campaign,
                part.path.display()
            )));
        }
        let earlier: HashSet<String> = seen.clone();
        for row in rows {
            if earlier.contains(&row.job_key) {
                continue;
            }
            seen.insert(row.job_key.clone());
            merged.push(row);
        }
    }
    merged.sort_by(|a, b| {
        (&a.parameter, &a.value, a.replica).cmp(&(&b.parameter, &b.value, b.replica))
    });
    Ok(Ok((merged, notes)))
}

/// Each exported job's curve as (h̃, the h_s offset, p̃): `fdr_samples.csv` gives h̃ and p̃ per
/// sample, `results.csv` the settled surface and the intruder's start, h_s = h̃ + (surface −
/// start)/R (as the database stores it), R from the job's parameters.
#[allow(clippy::type_complexity)]
fn curves_from_export(dir: &Path) -> Result<BTreeMap<String, (Vec<f64>, f64, Vec<f64>)>, String> {
    let mut offsets: BTreeMap<String, (i64, f64)> = BTreeMap::new();
    for row in read_csv(&dir.join("results.csv"))? {
        let key = cell(&row, "job_key", "results.csv")?.to_string();
        let attempt: i64 = cell(&row, "attempt", "results.csv")?.parse().unwrap_or(0);
        let (Some(surface), Some(start)) = (
            number(&row, "surface_height_m", "results.csv")?,
            number(&row, "intruder_start_m", "results.csv")?,
        ) else {
            continue;
        };
        let params =
            crate::sweep::params::params_from_json(cell(&row, "params_json", "results.csv")?)
                .map_err(|e| format!("results.csv: job {key}: {e}"))?;
        let radius = crate::sweep::params::scene_from_params(&params).intruder_radius();
        if offsets.get(&key).is_none_or(|(a, _)| attempt > *a) {
            offsets.insert(key, (attempt, (surface - start) / radius));
        }
    }
    let mut curves: BTreeMap<String, (Vec<f64>, f64, Vec<f64>)> = BTreeMap::new();
    for row in read_csv(&dir.join("fdr_samples.csv"))? {
        let key = cell(&row, "job_key", "fdr_samples.csv")?;
        let Some((_, offset)) = offsets.get(key) else {
            continue;
        };
        let (Some(h), Some(p)) = (
            number(&row, "h", "fdr_samples.csv")?,
            number(&row, "p", "fdr_samples.csv")?,
        ) else {
            continue;
        };
        let curve = curves
            .entry(key.to_string())
            .or_insert_with(|| (Vec::new(), *offset, Vec::new()));
        curve.0.push(h);
        curve.2.push(p);
    }
    Ok(curves)
}

/// A CSV file of an export directory as rows of named cells.
fn read_csv(path: &Path) -> Result<Vec<BTreeMap<String, String>>, String> {
    let mut reader =
        csv::Reader::from_path(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| format!("{}: {e}", path.display()))?
        .iter()
        .map(str::to_string)
        .collect();
    let mut rows = Vec::new();
    for (i, record) in reader.records().enumerate() {
        let record = record.map_err(|e| format!("{} row {}: {e}", path.display(), i + 2))?;
        rows.push(
            header
                .iter()
                .cloned()
                .zip(record.iter().map(str::to_string))
                .collect(),
        );
    }
    Ok(rows)
}

fn cell<'a>(
    row: &'a BTreeMap<String, String>,
    column: &str,
    file: &str,
) -> Result<&'a str, String> {
    row.get(column)
        .map(String::as_str)
        .ok_or_else(|| format!("{file} has no column {column:?}"))
}

/// An optional number: empty means absent.
fn number(row: &BTreeMap<String, String>, column: &str, file: &str) -> Result<Option<f64>, String> {
    let text = cell(row, column, file)?;
    if text.is_empty() {
        return Ok(None);
    }
    text.parse::<f64>()
        .map(Some)
        .map_err(|_| format!("{file}: column {column} holds {text:?}, not a number"))
}

/// The campaign's finished penetration jobs from an export directory: `campaign_jobs.csv` says
/// which study asked for which job, `results.csv` which jobs finished (their parameters and wall
/// time; the latest attempt), `fits.csv` K_φ (`auto`) and φ (`auto-mc`), and `job_energy.csv`
/// (exports since it existed) the energy residual.
pub fn rows_from_export(dir: &Path, campaign: &str) -> Result<Vec<ConvergenceRow>, String> {
    let path = |name: &str| dir.join(name);
    for required in ["campaign_jobs.csv", "results.csv", "fits.csv"] {
        if !path(required).exists() {
            return Err(format!(
                "{} is not an export directory: it has no {required}",
                dir.display()
            ));
        }
    }
    let links = read_csv(&path("campaign_jobs.csv"))?;
    let mut results: BTreeMap<String, (i64, String, Option<f64>)> = BTreeMap::new();
    for row in read_csv(&path("results.csv"))? {
        let key = cell(&row, "job_key", "results.csv")?.to_string();
        let attempt: i64 = cell(&row, "attempt", "results.csv")?
            .parse()
            .map_err(|_| "results.csv: attempt is not an integer".to_string())?;
        let params = cell(&row, "params_json", "results.csv")?.to_string();
        let wall = number(&row, "wall_seconds", "results.csv")?;
        if results.get(&key).is_none_or(|(a, _, _)| attempt > *a) {
            results.insert(key, (attempt, params, wall));
        }
    }
    type Fit = (Option<f64>, Option<f64>);
    let mut k_fits: BTreeMap<String, Fit> = BTreeMap::new();
    let mut phi_fits: BTreeMap<String, Fit> = BTreeMap::new();
    for row in read_csv(&path("fits.csv"))? {
        let key = cell(&row, "job_key", "fits.csv")?.to_string();
        match cell(&row, "method", "fits.csv")? {
            "auto" => {
                k_fits.insert(
                    key,
                    (
                        number(&row, "k_phi", "fits.csv")?,
                        number(&row, "k_phi_stderr", "fits.csv")?,
                    ),
                );
            }
            "auto-mc" => {
                phi_fits.insert(
                    key,
                    (
                        number(&row, "phi_deg", "fits.csv")?,
                        number(&row, "phi_spread_deg", "fits.csv")?,
                    ),
                );
            }
            _ => {}
        }
    }
    let mut residuals: BTreeMap<String, Option<f64>> = BTreeMap::new();
    if path("job_energy.csv").exists() {
        for row in read_csv(&path("job_energy.csv"))? {
            let key = cell(&row, "job_key", "job_energy.csv")?.to_string();
            residuals.insert(key, number(&row, "relative_residual", "job_energy.csv")?);
        }
    }
    let mut rows = Vec::new();
    let mut named = false;
    for link in &links {
        if cell(link, "campaign", "campaign_jobs.csv")? != campaign {
            continue;
        }
        named = true;
        if cell(link, "study", "campaign_jobs.csv")? == "(beds)" {
            continue;
        }
        let key = cell(link, "job_key", "campaign_jobs.csv")?;
        let Some((_, params_json, wall_seconds)) = results.get(key) else {
            continue;
        };
        let value = cell(link, "value", "campaign_jobs.csv")?;
        let (k_phi, k_phi_stderr) = k_fits.get(key).copied().unwrap_or((None, None));
        let (phi_deg, phi_error_deg) = phi_fits.get(key).copied().unwrap_or((None, None));
        rows.push(ConvergenceRow {
            parameter: cell(link, "parameter", "campaign_jobs.csv")?.to_string(),
            value: (!value.is_empty()).then(|| value.to_string()),
            replica: cell(link, "replica", "campaign_jobs.csv")?
                .parse()
                .map_err(|_| "campaign_jobs.csv: replica is not an integer".to_string())?,
            job_key: key.to_string(),
            params_json: params_json.clone(),
            k_phi,
            k_phi_stderr,
            phi_deg,
            phi_error_deg,
            wall_seconds: *wall_seconds,
            energy_residual: residuals.get(key).copied().flatten(),
        });
    }
    if !named {
        return Err(format!(
            "{} holds no campaign {campaign:?} (see its campaign_jobs.csv)",
            dir.display()
        ));
    }
    rows.sort_by(|a, b| {
        (&a.parameter, &a.value, a.replica).cmp(&(&b.parameter, &b.value, b.replica))
    });
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_name_their_database_or_directory() {
        let parts = parse_source("a+b@other.sqlite+c@results/c", Path::new("main.sqlite"));
        let named: Vec<(&str, &str)> = parts
            .iter()
            .map(|p| (p.campaign.as_str(), p.path.to_str().unwrap()))
            .collect();
        assert_eq!(
            named,
            [
                ("a", "main.sqlite"),
                ("b", "other.sqlite"),
                ("c", "results/c")
            ]
        );
    }

    #[test]
    fn an_empty_part_is_refused_before_any_file_is_read() {
        for spec in ["a+", "+a", "a++b", "@results/x"] {
            let refused = load_rows(spec, Path::new("/nonexistent/kphi.sqlite"))
                .expect("no file is opened")
                .expect_err(spec);
            assert!(refused.contains("names no campaign"), "{spec}: {refused}");
        }
    }
}
