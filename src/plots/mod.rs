//! Figures as SVG and PNG (plotters, with the DejaVu Sans font embedded so a bare machine renders
//! text): the φ–K_φ scatter of the paper's Fig. 7 on the MALT curve, Fig. 3-style FDR panels with
//! their local-slope profiles, and the averaged co-moving fields (`fields`).

pub mod budget;
pub mod element;
pub mod fields;

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// One Fig. 7 point.
#[derive(Clone, Debug)]
pub struct PhiKPoint {
    pub study: String,
    pub label: String,
    pub phi_deg: f64,
    pub phi_spread_deg: f64,
    pub k_phi: f64,
    pub k_error: f64,
}

/// One curve of an FDR panel, with its steady-state fit and local-slope profile when known.
#[derive(Clone, Debug, Default)]
pub struct Curve {
    pub label: String,
    pub h: Vec<f64>,
    pub p: Vec<f64>,
    /// p̃ = slope·h̃ + intercept over [h_min, h_max].
    pub fit: Option<(f64, f64, f64, f64)>,
    /// h̃_A, h̃_B when detected.
    pub regimes: (Option<f64>, Option<f64>),
    /// (h̃, slope, error) of the local-slope profile.
    pub slopes: Vec<(f64, f64, f64)>,
}

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// A marker shape per study (the paper's legend style: shape = study, colour = varied value).
fn marker<DB: DrawingBackend>(
    chart: &mut ChartContext<
        DB,
        Cartesian2d<
            plotters::coord::types::RangedCoordf64,
            plotters::coord::combinators::LogCoord<f64>,
        >,
    >,
    shape: usize,
    at: (f64, f64),
    colour: RGBColor,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    match shape % 4 {
        0 => chart.draw_series(std::iter::once(Circle::new(at, 5, colour.filled())))?,
        1 => chart.draw_series(std::iter::once(TriangleMarker::new(at, 7, colour.filled())))?,
        2 => chart.draw_series(std::iter::once(
            EmptyElement::at(at) + Rectangle::new([(-5, -5), (5, 5)], colour.filled()),
        ))?,
        _ => chart.draw_series(std::iter::once(Cross::new(at, 6, colour.stroke_width(3))))?,
    };
    Ok(())
}

fn draw_fig7<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    points: &[PhiKPoint],
    theory: &[(f64, f64)],
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    // Axes that hold every point with its bars, with a margin; the theory curve within them.
    let phi_hi = points
        .iter()
        .map(|p| p.phi_deg + p.phi_spread_deg)
        .fold(30.0, f64::max);
    let phi_max = (phi_hi * 1.1 + 2.0).min(90.0);
    let k_hi = points
        .iter()
        .map(|p| p.k_phi + p.k_error)
        .chain(
            theory
                .iter()
                .filter(|(phi, _)| *phi <= phi_max)
                .map(|t| t.1),
        )
        .fold(10.0, f64::max);
    let k_lo = points
        .iter()
        .map(|p| (p.k_phi - p.k_error).max(0.5 * p.k_phi))
        .fold(1.0, f64::min);
    // Log axis bounds on whole decades, so its ticks are clean powers of ten.
    let k_min = 10f64.powf((k_lo * 0.8).log10().floor());
    let k_max = 10f64.powf((k_hi * 1.25).log10().ceil());
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "φ–K_φ: DEM jobs on the MALT curve (paper Fig. 7)",
            ("sans-serif", 22),
        )
        .margin(12)
        .x_label_area_size(50)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..phi_max, (k_min..k_max).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("φ, Mohr–Coulomb fit of the averaged co-moving stress (deg)")
        .y_desc("K_φ (log scale)")
        .y_label_formatter(&|v| format!("{v}"))
        .label_style(("sans-serif", 15))
        .draw()?;
    chart
        .draw_series(LineSeries::new(
            theory.iter().cloned().filter(|(phi, _)| *phi <= phi_max),
            BLACK.stroke_width(2),
        ))?
        .label("MALT, eqs 10–11")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.stroke_width(2)));
    let mut studies: Vec<&str> = points.iter().map(|p| p.study.as_str()).collect();
    studies.sort();
    studies.dedup();
    let mut values: Vec<&str> = points.iter().map(|p| p.label.as_str()).collect();
    values.sort();
    values.dedup();
    for p in points {
        let shape = studies.iter().position(|s| *s == p.study).unwrap_or(0);
        let colour =
            COLOURS[values.iter().position(|v| *v == p.label).unwrap_or(0) % COLOURS.len()];
        chart.draw_series(std::iter::once(PathElement::new(
            vec![
                (p.phi_deg, (p.k_phi - p.k_error).max(k_min)),
                (p.phi_deg, p.k_phi + p.k_error),
            ],
            colour.stroke_width(1),
        )))?;
        chart.draw_series(std::iter::once(PathElement::new(
            vec![
                (p.phi_deg - p.phi_spread_deg, p.k_phi),
                (p.phi_deg + p.phi_spread_deg, p.k_phi),
            ],
            colour.stroke_width(1),
        )))?;
        marker(&mut chart, shape, (p.phi_deg, p.k_phi), colour)?;
    }
    chart
        .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
        .label("bars: K_φ ± correlation-aware error, φ ± jackknife error")
        .legend(|(x, y)| {
            PathElement::new(vec![(x + 9, y - 6), (x + 9, y + 6)], BLACK.stroke_width(1))
        });
    // Legend: one entry per (study, value) drawn with its marker and colour.
    let mut seen: Vec<(usize, usize)> = Vec::new();
    for p in points {
        let shape = studies.iter().position(|s| *s == p.study).unwrap_or(0);
        let c = values.iter().position(|v| *v == p.label).unwrap_or(0);
        if seen.contains(&(shape, c)) {
            continue;
        }
        seen.push((shape, c));
        let colour = COLOURS[c % COLOURS.len()];
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label(format!("{}: {}", p.study, p.label))
            .legend(move |(x, y)| -> DynElement<'static, DB, (i32, i32)> {
                match shape % 4 {
                    0 => Circle::new((x + 9, y), 5, colour.filled()).into_dyn(),
                    1 => TriangleMarker::new((x + 9, y), 7, colour.filled()).into_dyn(),
                    2 => Rectangle::new([(x + 4, y - 5), (x + 14, y + 5)], colour.filled())
                        .into_dyn(),
                    _ => Cross::new((x + 9, y), 6, colour.stroke_width(3)).into_dyn(),
                }
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()?;
    root.present()?;
    Ok(())
}

fn draw_fdr<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    curves: &[Curve],
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let with_slopes = curves.iter().any(|c| !c.slopes.is_empty());
    let (top, bottom) = if with_slopes {
        let (a, b) = root.split_vertically(430);
        (a, Some(b))
    } else {
        (root.clone(), None)
    };
    let h_max = curves
        .iter()
        .flat_map(|c| c.h.iter().cloned())
        .fold(0.5, f64::max);
    let p_max = curves
        .iter()
        .flat_map(|c| c.p.iter().cloned())
        .fold(1.0, f64::max)
        * 1.05;
    let p_min = curves
        .iter()
        .flat_map(|c| c.p.iter().cloned())
        .fold(0.0, f64::min);
    let mut chart = ChartBuilder::on(&top)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..h_max, p_min..p_max)?;
    chart
        .configure_mesh()
        .x_desc("h/R (intruder displacement from its start)")
        .y_desc("F / (ρ_g ψ g π R³)")
        .label_style(("sans-serif", 15))
        .draw()?;
    for (i, c) in curves.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        chart
            .draw_series(LineSeries::new(
                c.h.iter().cloned().zip(c.p.iter().cloned()),
                colour.mix(0.6).stroke_width(1),
            ))?
            .label(c.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
        if let Some((slope, intercept, lo, hi)) = c.fit {
            // The fitted line over its range, drawn dashed-looking in black over the curve.
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(lo, slope * lo + intercept), (hi, slope * hi + intercept)],
                BLACK.stroke_width(2),
            )))?;
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(lo, slope * lo + intercept), (hi, slope * hi + intercept)],
                colour.stroke_width(1),
            )))?;
        }
        for h in [c.regimes.0, c.regimes.1].into_iter().flatten() {
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(h, p_min), (h, p_max)],
                colour.mix(0.5).stroke_width(1),
            )))?;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()?;
    if let Some(area) = bottom {
        let s_lo = curves
            .iter()
            .flat_map(|c| c.slopes.iter().map(|s| s.1 - s.2))
            .fold(0.0, f64::min);
        let s_hi = curves
            .iter()
            .flat_map(|c| c.slopes.iter().map(|s| s.1 + s.2))
            .fold(1.0, f64::max)
            * 1.05;
        let mut lower = ChartBuilder::on(&area)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..h_max, s_lo..s_hi)?;
        lower
            .configure_mesh()
            .x_desc("h/R (window centre)")
            .y_desc("local slope (0.4 R windows) ± σ")
            .label_style(("sans-serif", 13))
            .draw()?;
        for (i, c) in curves.iter().enumerate() {
            let colour = COLOURS[i % COLOURS.len()];
            lower.draw_series(c.slopes.iter().map(|&(h, s, e)| {
                PathElement::new(
                    vec![(h, s - e), (h, s + e)],
                    colour.mix(0.7).stroke_width(1),
                )
            }))?;
            lower.draw_series(
                c.slopes
                    .iter()
                    .map(|&(h, s, _)| Circle::new((h, s), 3, colour.filled())),
            )?;
        }
    }
    root.present()?;
    Ok(())
}

/// Writes `<stem>.svg` and `<stem>.png`.
fn both(
    stem: &Path,
    draw_svg: impl FnOnce(DrawingArea<SVGBackend, Shift>) -> DrawResult,
    draw_png: impl FnOnce(DrawingArea<BitMapBackend, Shift>) -> DrawResult,
) -> anyhow::Result<()> {
    register_font();
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    draw_svg(SVGBackend::new(&svg, (900, 650)).into_drawing_area())
        .map_err(|e| anyhow::anyhow!("drawing {}: {e}", svg.display()))?;
    draw_png(BitMapBackend::new(&png, (900, 650)).into_drawing_area())
        .map_err(|e| anyhow::anyhow!("drawing {}: {e}", png.display()))?;
    Ok(())
}

pub fn fig7(stem: &Path, points: &[PhiKPoint], theory: &[(f64, f64)]) -> anyhow::Result<()> {
    both(
        stem,
        |a| draw_fig7(a, points, theory),
        |a| draw_fig7(a, points, theory),
    )
}

pub fn fdr_panel(stem: &Path, title: &str, curves: &[Curve]) -> anyhow::Result<()> {
    both(
        stem,
        |a| draw_fdr(a, title, curves),
        |a| draw_fdr(a, title, curves),
    )
}
