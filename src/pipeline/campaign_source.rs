//! Where the rows of a convergence report come from: a campaign in a database, or in an export
//! directory (the CSVs `kphi export` writes into `results/NAME/`). Databases are regenerated and
//! do not outlive a machine; the exports are committed, so a knob campaign run today can be
//! compared with a baseline exported in an earlier session. A source is
//! `PART[+PART…]`, each part `NAME` (in the default database), `NAME@FILE` (another database) or
//! `NAME@DIR` (an export directory); the parts' rows are merged, a job already given by an
//! earlier part being skipped (the same job key is the same run).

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
        let rows = if part.is_export() {
            match rows_from_export(&part.path, &part.campaign) {
                Ok(rows) => rows,
                Err(message) => return Ok(Err(format!("--campaign {spec}: {message}"))),
            }
        } else {
            Db::open_read_only(&part.path)?.convergence_rows(&part.campaign)?
        };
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
    Ok(Ok(merged))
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
