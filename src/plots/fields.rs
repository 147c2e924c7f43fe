//! The averaged co-moving field in the (r, z′) plane, as the paper's Fig. 5 shows it: (a) the
//! grain speed, (b) κ = (σ₁ − σ₃)/(σ₁ + σ₃) with the plastic zone outlined, the κ_max band
//! marked and the stagnant zone's theoretical outline, an isosceles triangle of apex angle
//! π/2 − φ under the intruder face.

use super::{register_font, DrawResult};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// One cell to draw; z is relative to the intruder bottom.
#[derive(Clone, Copy, Debug)]
pub struct FieldCell {
    pub r: f64,
    pub z: f64,
    pub kappa: f64,
    pub speed: f64,
    pub plastic: bool,
    pub band: bool,
}

/// What a field figure shows.
pub struct FieldFigure<'a> {
    pub cells: &'a [FieldCell],
    pub dr: f64,
    pub dz: f64,
    pub intruder_radius: f64,
    pub intruder_speed: f64,
    /// The φ reading the triangle is drawn for.
    pub phi_deg: Option<f64>,
    pub title: String,
}

/// A perceptually ordered colour map (viridis, 5 anchors, linear in between).
fn viridis(t: f64) -> RGBColor {
    const ANCHORS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * 4.0;
    let i = (x.floor() as usize).min(3);
    let f = x - i as f64;
    let (a, b) = (ANCHORS[i], ANCHORS[i + 1]);
    RGBColor(
        (a.0 + f * (b.0 - a.0)) as u8,
        (a.1 + f * (b.1 - a.1)) as u8,
        (a.2 + f * (b.2 - a.2)) as u8,
    )
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    fig: &FieldFigure,
    speed_panel: bool,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let cells = fig.cells;
    let r_max = cells.iter().map(|c| c.r + 0.5 * fig.dr).fold(0.0, f64::max) / fig.intruder_radius;
    let z_min = cells.iter().map(|c| c.z - 0.5 * fig.dz).fold(0.0, f64::min) / fig.intruder_radius;
    let z_max = cells.iter().map(|c| c.z + 0.5 * fig.dz).fold(0.0, f64::max) / fig.intruder_radius;
    let (value, lo, hi, label): (fn(&FieldCell) -> f64, f64, f64, &str) = if speed_panel {
        (|c| c.speed, 0.0, fig.intruder_speed, "|v| / v_intruder")
    } else {
        (|c| c.kappa, 0.0, 0.8, "κ = (σ₁ − σ₃)/(σ₁ + σ₃)")
    };
    let caption = if speed_panel {
        format!("(a) grain speed, 0 … {:.0} mm/s", fig.intruder_speed * 1e3)
    } else {
        "(b) κ; plastic zone outlined, κ_max band ×, SZ triangle".to_string()
    };
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..r_max, z_min..z_max)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("r / R")
        .y_desc("(z − z_bottom) / R")
        .label_style(("sans-serif", 13))
        .draw()?;
    let (hr, hz) = (
        0.5 * fig.dr / fig.intruder_radius,
        0.5 * fig.dz / fig.intruder_radius,
    );
    chart.draw_series(cells.iter().map(|c| {
        let (x, y) = (c.r / fig.intruder_radius, c.z / fig.intruder_radius);
        let t = (value(c) - lo) / (hi - lo);
        Rectangle::new([(x - hr, y - hz), (x + hr, y + hz)], viridis(t).filled())
    }))?;
    if !speed_panel {
        chart.draw_series(cells.iter().filter(|c| c.plastic).map(|c| {
            let (x, y) = (c.r / fig.intruder_radius, c.z / fig.intruder_radius);
            Rectangle::new([(x - hr, y - hz), (x + hr, y + hz)], WHITE.stroke_width(1))
        }))?;
        chart.draw_series(cells.iter().filter(|c| c.band).map(|c| {
            Cross::new(
                (c.r / fig.intruder_radius, c.z / fig.intruder_radius),
                5,
                RED.stroke_width(2),
            )
        }))?;
        if let Some(phi) = fig.phi_deg {
            // Apex angle π/2 − φ: half-angle (π/4 − φ/2) at the apex, height R / tan(half-angle).
            let half = (std::f64::consts::FRAC_PI_4 - 0.5 * phi.to_radians()).max(1e-3);
            let height = 1.0 / half.tan();
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(1.0, 0.0), (0.0, -height)],
                    RGBColor(255, 255, 255).stroke_width(3),
                )))?
                .label(format!("SZ for φ = {phi:.1}°"))
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], BLACK.stroke_width(3))
                });
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .draw()?;
        }
    }
    // The intruder.
    chart.draw_series(std::iter::once(Rectangle::new(
        [(0.0, 0.0), (1.0, z_max)],
        RGBColor(160, 160, 160).filled(),
    )))?;
    // Colour bar as text: the map's ends.
    chart.draw_series(std::iter::once(Text::new(
        format!("{label}: {lo:.2} (dark) … {hi:.2} (yellow)"),
        (0.35 * r_max, z_min + 0.03 * (z_max - z_min)),
        ("sans-serif", 12).into_font().color(&WHITE),
    )))?;
    Ok(())
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, fig: &FieldFigure) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let root = root.titled(&fig.title, ("sans-serif", 18))?;
    let panels = root.split_evenly((1, 2));
    draw_panel(&panels[0], fig, true)?;
    draw_panel(&panels[1], fig, false)?;
    root.present()?;
    Ok(())
}

/// Writes `<stem>.svg` and `<stem>.png` (1400 × 650).
pub fn field_figure(stem: &Path, fig: &FieldFigure) -> anyhow::Result<()> {
    register_font();
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    draw(SVGBackend::new(&svg, (1400, 650)).into_drawing_area(), fig)
        .map_err(|e| anyhow::anyhow!("drawing {}: {e}", svg.display()))?;
    draw(
        BitMapBackend::new(&png, (1400, 650)).into_drawing_area(),
        fig,
    )
    .map_err(|e| anyhow::anyhow!("drawing {}: {e}", png.display()))?;
    Ok(())
}
