//! Expanding the studies of a sweep into jobs: each varied key's values, the points of the
//! study's [`Mode`], replicas with their seeds, each distinct point checked once, and the
//! warnings tallied over points. Pure: the same file always gives the same job list.

use super::identity::{bed_identity, canonical_identity, replica_seed};
use super::params::{self, Value};
use super::reading::*;
use super::studies::{Header, Study};
use super::validation::*;
use super::{
    ExpandOptions, ExpandedJob, Mode, SweepError, DEFAULT_PRESET, HARD_MAX_JOBS, MAX_VALUES_PER_KEY,
};
use std::collections::{HashMap, HashSet};
use toml_edit::Item;

/// One varied key and its values, in file order.
struct Axis {
    key: &'static str,
    values: Vec<Setting>,
}

/// One point of a study: the varied key(s), their value(s) as shown, and the settings.
struct PointSpec {
    parameter: String,
    value: Option<String>,
    settings: Vec<Setting>,
}

impl PointSpec {
    fn baseline() -> PointSpec {
        PointSpec {
            parameter: String::new(),
            value: None,
            settings: Vec::new(),
        }
    }
    /// A point of several axes at once (zip, grid): names and values comma-joined.
    fn combined(axes: &[Axis], settings: Vec<Setting>) -> PointSpec {
        if settings.is_empty() {
            return PointSpec::baseline();
        }
        PointSpec {
            parameter: axes.iter().map(|a| a.key).collect::<Vec<_>>().join(","),
            value: Some(
                settings
                    .iter()
                    .map(|s| s.value.display())
                    .collect::<Vec<_>>()
                    .join(","),
            ),
            settings,
        }
    }
}

/// Warnings in first-seen order, each with the number of points it applies to and the first.
#[derive(Default)]
struct WarningTally {
    order: Vec<String>,
    points: HashMap<String, (usize, String)>,
}

impl WarningTally {
    fn add(&mut self, warning: String, context: &str) {
        match self.points.get_mut(&warning) {
            Some(entry) => entry.0 += 1,
            None => {
                self.points
                    .insert(warning.clone(), (1, context.trim().to_string()));
                self.order.push(warning);
            }
        }
    }
    fn lines(self) -> Vec<String> {
        let points = self.points;
        self.order
            .into_iter()
            .map(|w| {
                let (count, first) = &points[&w];
                if *count == 1 {
                    format!("{w} {first}")
                } else {
                    format!("{w} {first} and {} more points", count - 1)
                }
            })
            .collect()
    }
}

pub(super) struct Expansion<'c, 'h> {
    ctx: &'c Ctx<'c>,
    header: &'h Header,
    options: ExpandOptions,
    jobs: Vec<ExpandedJob>,
    /// Job keys already validated (a point repeated across studies is checked once).
    checked: HashSet<String>,
    warnings: WarningTally,
}

impl<'c, 'h> Expansion<'c, 'h> {
    pub(super) fn new(ctx: &'c Ctx<'c>, header: &'h Header, options: ExpandOptions) -> Self {
        Expansion {
            ctx,
            header,
            options,
            jobs: Vec::new(),
            checked: HashSet::new(),
            warnings: WarningTally::default(),
        }
    }

    pub(super) fn finish(self) -> (Vec<ExpandedJob>, Vec<String>) {
        (self.jobs, self.warnings.lines())
    }

    pub(super) fn add_study(&mut self, study: &Study) -> Result<(), SweepError> {
        let ctx = self.ctx;
        let (preset, preset_span) = study
            .preset
            .clone()
            .or_else(|| self.header.preset.clone())
            .unwrap_or((DEFAULT_PRESET.to_string(), study.span));
        let mut baseline = base_point(ctx, &preset, preset_span)?;
        for s in self.header.settings.iter().chain(study.settings.iter()) {
            baseline.apply(s);
        }
        let axes = study
            .vary
            .iter()
            .map(|(key, item, offset)| axis(ctx, key, item, *offset))
            .collect::<Result<Vec<_>, _>>()?;
        // Count before building anything: a grid of three long lists would otherwise be
        // expanded (gigabytes) before it is refused.
        self.check_job_count(study, &axes)?;
        let points = match study.mode {
            Mode::OneAtATime => one_at_a_time_points(&axes),
            Mode::Zip => zip_points(ctx, &axes)?,
            Mode::Grid => grid_points(&axes),
        };
        for point in points {
            self.add_point(study, &preset, &baseline, point)?;
        }
        Ok(())
    }

    fn check_job_count(&self, study: &Study, axes: &[Axis]) -> Result<(), SweepError> {
        let study_points = match study.mode {
            Mode::OneAtATime => Some(1 + axes.iter().map(|a| a.values.len()).sum::<usize>()),
            Mode::Zip => Some(axes.first().map(|a| a.values.len()).unwrap_or(1)),
            Mode::Grid => axes
                .iter()
                .try_fold(1usize, |n, a| n.checked_mul(a.values.len())),
        };
        let expected = study_points
            .and_then(|p| p.checked_mul(study.replicas as usize))
            .and_then(|n| n.checked_add(self.jobs.len()));
        let described = match expected {
            Some(n) => format!("{n} jobs"),
            None => "more jobs than can be counted".to_string(),
        };
        let max_jobs = self.header.max_jobs;
        let message = match expected {
            Some(n) if n <= max_jobs || (self.options.force && n <= HARD_MAX_JOBS) => return Ok(()),
            Some(n) if n <= HARD_MAX_JOBS => format!("the sweep expands to more than max_jobs = {max_jobs} jobs; pass --force (or raise max_jobs) if this is intended"),
            _ => format!("the sweep expands to more than {HARD_MAX_JOBS} jobs, the most kphi submits at once even with --force"),
        };
        Err(self.ctx.error(
            study.mode_span.max(study.span),
            &format!("study {}", study.name),
            &described,
            message,
        ))
    }

    /// The replicas of one point, each checked once per distinct key.
    fn add_point(
        &mut self,
        study: &Study,
        preset: &str,
        baseline: &Point,
        spec: PointSpec,
    ) -> Result<(), SweepError> {
        let mut point = baseline.clone();
        for s in &spec.settings {
            point.apply(s);
        }
        let base_seed = match point.params["seed"] {
            Value::Integer(s) => s,
            _ => unreachable!("the seed is an integer key"),
        };
        for replica in 0..study.replicas {
            let mut p = point.clone();
            p.params
                .insert("seed", Value::Integer(replica_seed(base_seed, replica)));
            let triaxial = params::is_triaxial(&p.params);
            let (key, canonical_json) = canonical_identity(&p.params);
            // An element test builds its own box: it has no bed.
            let (bed_key, bed_json) = if triaxial {
                (String::new(), String::new())
            } else {
                bed_identity(&p.params)
            };
            if self.checked.insert(key.clone()) {
                let context = if spec.parameter.is_empty() {
                    format!(" (study \"{}\" baseline)", study.name)
                } else {
                    format!(
                        " (study \"{}\", {} = {})",
                        study.name,
                        spec.parameter,
                        spec.value.clone().unwrap_or_default()
                    )
                };
                let point_warnings = if triaxial {
                    check_triaxial_point(self.ctx, &p, &context, self.options.force)?
                } else {
                    check_point(self.ctx, &p, &context, self.options.force)?
                };
                for w in point_warnings {
                    self.warnings.add(w, &context);
                }
            }
            self.jobs.push(ExpandedJob {
                key,
                params: p.params,
                canonical_json,
                preset: preset.to_string(),
                study: study.name.clone(),
                parameter: spec.parameter.clone(),
                value: spec.value.clone(),
                replica,
                bed_key,
                bed_json,
            });
        }
        Ok(())
    }
}

/// A varied key's list of values, each converted and range-checked.
fn axis(ctx: &Ctx, key: &str, item: &Item, offset: usize) -> Result<Axis, SweepError> {
    let array = match item {
        Item::Value(toml_edit::Value::Array(a)) => a,
        _ => {
            return Err(ctx.error(
                offset,
                key,
                &raw_text(item),
                "a varied parameter needs a list of values, e.g. [0.1, 0.3]",
            ))
        }
    };
    if array.is_empty() {
        return Err(ctx.error(offset, key, "[]", "the list of values is empty"));
    }
    if array.len() > MAX_VALUES_PER_KEY {
        return Err(ctx.error(
            offset,
            key,
            &format!("[{} values]", array.len()),
            format!("a varied key takes at most {MAX_VALUES_PER_KEY} values"),
        ));
    }
    let values = array
        .iter()
        .map(|v| {
            let span = v.span().map(|r| r.start).unwrap_or(offset);
            convert(ctx, key, &Item::Value(v.clone()), span)
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Axis {
        key: values[0].key,
        values,
    })
}

/// The baseline, then each listed value alone.
fn one_at_a_time_points(axes: &[Axis]) -> Vec<PointSpec> {
    let mut points = vec![PointSpec::baseline()];
    for a in axes {
        for v in &a.values {
            points.push(PointSpec {
                parameter: a.key.to_string(),
                value: Some(v.value.display()),
                settings: vec![v.clone()],
            });
        }
    }
    points
}

/// The lists in lockstep; they must have equal lengths.
fn zip_points(ctx: &Ctx, axes: &[Axis]) -> Result<Vec<PointSpec>, SweepError> {
    let Some(first) = axes.first() else {
        return Ok(vec![PointSpec::baseline()]);
    };
    let length = first.values.len();
    if let Some(odd) = axes.iter().find(|a| a.values.len() != length) {
        let lengths: Vec<usize> = axes.iter().map(|a| a.values.len()).collect();
        return Err(ctx.error(
            odd.values[0].span,
            odd.key,
            &odd.values
                .iter()
                .map(|v| v.raw.clone())
                .collect::<Vec<_>>()
                .join(", "),
            format!("zip needs lists of equal length; lengths are {lengths:?}"),
        ));
    }
    Ok((0..length)
        .map(|i| PointSpec::combined(axes, axes.iter().map(|a| a.values[i].clone()).collect()))
        .collect())
}

/// The Cartesian product of the lists, the last key varying fastest.
fn grid_points(axes: &[Axis]) -> Vec<PointSpec> {
    let mut combinations: Vec<Vec<Setting>> = vec![Vec::new()];
    for a in axes {
        let mut next = Vec::with_capacity(combinations.len() * a.values.len());
        for c in &combinations {
            for v in &a.values {
                let mut longer = c.clone();
                longer.push(v.clone());
                next.push(longer);
            }
        }
        combinations = next;
    }
    combinations
        .into_iter()
        .map(|settings| PointSpec::combined(axes, settings))
        .collect()
}
