//! The error budget against run time (`kphi report budget --out`): E(P) of one run of each preset
//! against its predicted wall time per job, for K_φ (left) and φ (right), the Pareto front as a
//! line; a preset whose E is a lower bound (a knob unstudied or out of range, or no measured
//! scatter) is drawn hollow with an upward arrow.

use super::{both, DrawResult, COLOURS};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// One preset's point.
#[derive(Clone, Debug)]
pub struct BudgetPoint {
    pub preset: String,
    pub minutes: f64,
    pub k_error: f64,
    pub k_lower_bound: bool,
    pub phi_error: f64,
    pub phi_lower_bound: bool,
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    points: &[BudgetPoint],
    front: &[usize],
    pick: fn(&BudgetPoint) -> (f64, bool),
    y_desc: &str,
    title: &str,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let t_lo = points
        .iter()
        .map(|p| p.minutes)
        .fold(f64::INFINITY, f64::min);
    let t_hi = points.iter().map(|p| p.minutes).fold(0.0, f64::max);
    let t_min = 10f64.powf((t_lo * 0.7).max(1e-3).log10().floor());
    let t_max = 10f64.powf((t_hi * 1.4).log10().ceil());
    let y_max = points.iter().map(|p| pick(p).0).fold(0.0, f64::max) * 1.3 + 1e-9;
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 17))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d((t_min..t_max).log_scale(), 0.0..y_max)?;
    chart
        .configure_mesh()
        .x_desc("predicted wall time per job [min] (this machine's recorded rates)")
        .y_desc(y_desc)
        .label_style(("sans-serif", 13))
        .draw()?;
    let line: Vec<(f64, f64)> = front
        .iter()
        .map(|&i| (points[i].minutes, pick(&points[i]).0))
        .collect();
    chart.draw_series(LineSeries::new(line, BLACK.mix(0.5).stroke_width(1)))?;
    for (i, p) in points.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let (e, lower) = pick(p);
        let at = (p.minutes, e);
        if lower {
            chart.draw_series(std::iter::once(Circle::new(at, 6, colour.stroke_width(2))))?;
            chart.draw_series(std::iter::once(PathElement::new(
                vec![at, (p.minutes, e + 0.08 * y_max)],
                colour.stroke_width(2),
            )))?;
        } else {
            chart.draw_series(std::iter::once(Circle::new(at, 6, colour.filled())))?;
        }
        chart.draw_series(std::iter::once(
            EmptyElement::at(at)
                + Text::new(
                    format!("{}{}", p.preset, if lower { " (≥)" } else { "" }),
                    (10, 4),
                    ("sans-serif", 13).into_font().color(&colour),
                ),
        ))?;
    }
    Ok(())
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    points: &[BudgetPoint],
    fronts: (&[usize], &[usize]),
    title: &str,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (head, body) = root.split_vertically(30);
    head.draw(&Text::new(title, (10, 8), ("sans-serif", 15)))?;
    let (left, right) = body.split_horizontally(450);
    panel(
        &left,
        points,
        fronts.0,
        |p| (p.k_error, p.k_lower_bound),
        "E(K_φ) of one run",
        "K_φ",
    )?;
    panel(
        &right,
        points,
        fronts.1,
        |p| (p.phi_error, p.phi_lower_bound),
        "E(φ) of one run [°]",
        "φ (averaged field)",
    )?;
    root.present()?;
    Ok(())
}

/// Writes `<stem>.svg` and `<stem>.png`; `fronts` index `points` (K_φ, φ), cheapest first.
pub fn budget_figure(
    stem: &Path,
    title: &str,
    points: &[BudgetPoint],
    fronts: (&[usize], &[usize]),
) -> anyhow::Result<()> {
    both(
        stem,
        |a| draw(a, points, fronts, title),
        |a| draw(a, points, fronts, title),
    )
}
