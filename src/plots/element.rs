//! The triaxial stress–strain and volumetric curves of element tests: mobilised friction angle
//! φ(ε_a) above, volumetric strain ε_v(ε_a) below (compression positive, so dilation is
//! downwards), one line per test, its label naming the varied values.

use super::{both, DrawResult, COLOURS};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

#[derive(Clone, Debug, Default)]
pub struct ElementCurve {
    pub label: String,
    pub axial_strain: Vec<f64>,
    pub phi_deg: Vec<f64>,
    pub volumetric_strain: Vec<f64>,
    /// φ_cs ± error over the strain range it was taken from.
    pub critical: Option<(f64, f64, f64, f64)>,
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    curves: &[ElementCurve],
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(400);
    let e_max = curves
        .iter()
        .flat_map(|c| c.axial_strain.iter().cloned())
        .fold(0.01, f64::max);
    let phi_max = curves
        .iter()
        .flat_map(|c| c.phi_deg.iter().cloned())
        .fold(1.0, f64::max)
        * 1.1;
    let mut chart = ChartBuilder::on(&top)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..e_max * 100.0, 0.0..phi_max)?;
    chart
        .configure_mesh()
        .x_desc("axial strain ε_a [%]")
        .y_desc("φ = asin((σ₁−σ₃)/(σ₁+σ₃)) [°]")
        .label_style(("sans-serif", 14))
        .draw()?;
    for (i, c) in curves.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        chart
            .draw_series(LineSeries::new(
                c.axial_strain
                    .iter()
                    .map(|e| e * 100.0)
                    .zip(c.phi_deg.iter().cloned()),
                colour.mix(0.8).stroke_width(1),
            ))?
            .label(c.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
        if let Some((phi, error, from, to)) = c.critical {
            // φ_cs as a band over the strain range it averages (± its block error).
            for level in [phi - error, phi + error] {
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(from * 100.0, level), (to * 100.0, level)],
                    colour.stroke_width(2),
                )))?;
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .draw()?;
    let (v_lo, v_hi) = curves
        .iter()
        .flat_map(|c| c.volumetric_strain.iter().map(|v| v * 100.0))
        .fold((-0.5f64, 0.5f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let pad = 0.05 * (v_hi - v_lo);
    let mut lower = ChartBuilder::on(&bottom)
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..e_max * 100.0, (v_lo - pad)..(v_hi + pad))?;
    lower
        .configure_mesh()
        .x_desc("axial strain ε_a [%]")
        .y_desc("ε_v = −ΔV/V₀ [%] (< 0: dilation)")
        .label_style(("sans-serif", 13))
        .draw()?;
    for (i, c) in curves.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        lower.draw_series(LineSeries::new(
            c.axial_strain
                .iter()
                .zip(&c.volumetric_strain)
                .map(|(e, v)| (e * 100.0, v * 100.0)),
            colour.mix(0.8).stroke_width(1),
        ))?;
    }
    root.present()?;
    Ok(())
}

/// Writes `<stem>.svg` and `<stem>.png`.
pub fn element_curves(stem: &Path, title: &str, curves: &[ElementCurve]) -> anyhow::Result<()> {
    both(stem, |a| draw(a, title, curves), |a| draw(a, title, curves))
}
