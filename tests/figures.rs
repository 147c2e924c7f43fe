//! Every figure type renders from a small fixture into SVG and PNG, with its labels.

use kphi::plots::fields::{field_figure, FieldCell, FieldFigure};
use kphi::plots::{fdr_panel, fig7, Curve, PhiKPoint};

fn read(path: &std::path::Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.len() > 1000, "{} is nearly empty", path.display());
    text
}

#[test]
fn fig7_fdr_and_field_figures_render() {
    let dir = tempfile::tempdir().unwrap();
    let theory: Vec<(f64, f64)> = (0..=100)
        .map(|i| {
            let phi = 0.5 * i as f64;
            (phi, kphi::analysis::malt::k_of_phi_deg(phi).unwrap())
        })
        .collect();
    let points = vec![
        PhiKPoint {
            study: "mu".into(),
            label: "friction.grain_grain=0.3".into(),
            phi_deg: 24.0,
            phi_spread_deg: 1.0,
            k_phi: 20.0,
            k_error: 3.0,
        },
        PhiKPoint {
            study: "shape".into(),
            label: "grain.shape=trimer".into(),
            phi_deg: 54.0,
            phi_spread_deg: 2.0,
            k_phi: 300.0,
            k_error: 40.0,
        },
    ];
    fig7(&dir.path().join("fig7"), &points, &theory).unwrap();
    let svg = read(&dir.path().join("fig7.svg"));
    assert!(svg.contains("MALT"), "legend");
    assert!(dir.path().join("fig7.png").metadata().unwrap().len() > 1000);

    let curves = vec![Curve {
        label: "baseline #0 (K_φ 30.0)".into(),
        h: (0..50).map(|i| i as f64 * 0.05).collect(),
        p: (0..50).map(|i| 30.0 * i as f64 * 0.05).collect(),
        ..Default::default()
    }];
    fdr_panel(&dir.path().join("fdr"), "FDR, study base", &curves).unwrap();
    assert!(read(&dir.path().join("fdr.svg")).contains("FDR, study base"));

    let d = 0.003;
    let mut cells = Vec::new();
    for k in 0..20 {
        for j in 0..30 {
            let (r, z) = ((k as f64 + 0.5) * 0.5 * d, (j as f64 - 20.0) * 0.5 * d);
            cells.push(FieldCell {
                r,
                z,
                kappa: 0.3 + 0.01 * k as f64,
                speed: 0.02 * (-(r / 0.015)).exp(),
                plastic: k > 10 && j < 15,
                band: k == 19 && j == 0,
            });
        }
    }
    field_figure(
        &dir.path().join("fields"),
        &FieldFigure {
            cells: &cells,
            dr: 0.5 * d,
            dz: 0.5 * d,
            intruder_radius: 0.015,
            intruder_speed: 0.02,
            phi_deg: Some(28.0),
            title: "fixture field".into(),
        },
    )
    .unwrap();
    let svg = read(&dir.path().join("fields.svg"));
    assert!(svg.contains("fixture field"), "title");
    assert!(
        svg.contains("SZ for"),
        "triangle legend: {}",
        &svg[..svg.len().min(3000)]
    );
}
