//! VTK snapshots for ParaView: the grains as points (radius, velocity, force, id) and the
//! intruder as a closed triangulated cylinder, legacy ASCII `.vtk` files written with `vtkio`.

use crate::dem::{Intruder, Simulation};
use std::path::Path;
use vtkio::model::{
    Attribute, Attributes, ByteOrder, DataSet, PolyDataPiece, Version, VertexNumbers, Vtk,
};

fn write(path: &Path, title: &str, piece: PolyDataPiece) -> anyhow::Result<()> {
    let vtk = Vtk {
        version: Version::new((4, 2)),
        title: title.to_string(),
        byte_order: ByteOrder::BigEndian,
        data: DataSet::inline(piece),
        file_path: None,
    };
    vtk.export_ascii(path)
        .map_err(|e| anyhow::anyhow!("writing {}: {e:?}", path.display()))?;
    Ok(())
}

/// Grains as vertices with point data `radius`, `velocity`, `force` and `id`.
pub fn write_grains(path: &Path, sim: &Simulation, title: &str) -> anyhow::Result<()> {
    let p = sim.particles();
    let n = p.len();
    let points: Vec<f64> = p
        .position()
        .iter()
        .flat_map(|x| x.iter().copied())
        .collect();
    let mut vertices = Vec::with_capacity(2 * n);
    for i in 0..n {
        vertices.push(1);
        vertices.push(i as u32);
    }
    let data = Attributes {
        point: vec![
            Attribute::scalars("radius", 1).with_data(p.radius().to_vec()),
            Attribute::vectors("velocity").with_data(
                p.velocity()
                    .iter()
                    .flat_map(|v| v.iter().copied())
                    .collect::<Vec<f64>>(),
            ),
            Attribute::vectors("force").with_data(
                p.force()
                    .iter()
                    .flat_map(|v| v.iter().copied())
                    .collect::<Vec<f64>>(),
            ),
            Attribute::scalars("id", 1)
                .with_data(p.id().iter().map(|&i| i as i32).collect::<Vec<i32>>()),
        ],
        cell: vec![],
    };
    let piece = PolyDataPiece {
        points: points.into(),
        verts: Some(VertexNumbers::Legacy {
            num_cells: n as u32,
            vertices,
        }),
        data,
        ..Default::default()
    };
    write(path, title, piece)
}

/// The intruder's surface: `segments` side quads (as two triangles each) and the two end caps.
pub fn write_intruder(
    path: &Path,
    intruder: &Intruder,
    segments: usize,
    title: &str,
) -> anyhow::Result<()> {
    let c = intruder.bottom_centre;
    let mut points = Vec::new();
    for level in [0.0, intruder.length] {
        for k in 0..segments {
            let a = 2.0 * std::f64::consts::PI * k as f64 / segments as f64;
            points.extend_from_slice(&[
                c[0] + intruder.radius * a.cos(),
                c[1] + intruder.radius * a.sin(),
                c[2] + level,
            ]);
        }
    }
    let (bottom_centre, top_centre) = (2 * segments as u32, 2 * segments as u32 + 1);
    points.extend_from_slice(&[c[0], c[1], c[2]]);
    points.extend_from_slice(&[c[0], c[1], c[2] + intruder.length]);
    let mut vertices = Vec::new();
    let mut cells = 0u32;
    let s = segments as u32;
    for k in 0..s {
        let next = (k + 1) % s;
        for tri in [
            [k, next, s + next],
            [k, s + next, s + k],
            [bottom_centre, next, k],
            [top_centre, s + k, s + next],
        ] {
            vertices.push(3);
            vertices.extend_from_slice(&tri);
            cells += 1;
        }
    }
    let piece = PolyDataPiece {
        points: points.into(),
        polys: Some(VertexNumbers::Legacy {
            num_cells: cells,
            vertices,
        }),
        ..Default::default()
    };
    write(path, title, piece)
}

/// One field frame as a 2-D VTK image in the (r, z) plane (x = r, y = z, metres): for every
/// estimator its κ, σ₁, σ₃, σ_zz, mean stress, density and speed as point data named
/// `<quantity>_<estimator>`.
pub fn write_field_frame(
    path: &Path,
    frame: &crate::analysis::field_frame::FieldFrame,
    title: &str,
) -> anyhow::Result<()> {
    use crate::analysis::coarse_grain::principal;
    use vtkio::model::{Extent, ImageDataPiece, Piece};
    let Some(first) = frame.fields.first() else {
        anyhow::bail!("frame has no fields");
    };
    let grid = first.grid;
    let d = frame.geometry.grain_diameter;
    let mut point = Vec::new();
    for field in &frame.fields {
        if field.grid != grid {
            anyhow::bail!("estimators of one frame differ in grid");
        }
        let label = field.estimator.label(d).replace(['.', '-'], "_");
        let p: Vec<_> = field.cells.iter().map(|c| principal(&c.stress)).collect();
        let column = |name: &str, values: Vec<f64>| {
            Attribute::scalars(format!("{name}_{label}"), 1).with_data(values)
        };
        point.push(column("kappa", p.iter().map(|x| x.kappa).collect()));
        point.push(column("sigma1", p.iter().map(|x| x.sigma1).collect()));
        point.push(column("sigma3", p.iter().map(|x| x.sigma3).collect()));
        point.push(column(
            "sigma_zz",
            field.cells.iter().map(|c| c.stress[8]).collect(),
        ));
        point.push(column(
            "mean_stress",
            p.iter()
                .map(|x| (x.sigma1 + x.sigma2 + x.sigma3) / 3.0)
                .collect(),
        ));
        point.push(column(
            "density",
            field.cells.iter().map(|c| c.density).collect(),
        ));
        point.push(column(
            "speed",
            field
                .cells
                .iter()
                .map(|c| c.velocity.iter().map(|v| v * v).sum::<f64>().sqrt())
                .collect(),
        ));
    }
    let extent = Extent::Dims([grid.n_r as u32, grid.n_z as u32, 1]);
    let vtk = Vtk {
        version: Version::new((4, 2)),
        title: title.to_string(),
        byte_order: ByteOrder::BigEndian,
        data: DataSet::ImageData {
            extent: extent.clone(),
            origin: [
                (0.5 * grid.dr) as f32,
                (grid.z0 + 0.5 * grid.dz) as f32,
                0.0,
            ],
            spacing: [grid.dr as f32, grid.dz as f32, 1.0],
            meta: None,
            pieces: vec![Piece::Inline(Box::new(ImageDataPiece {
                extent,
                data: Attributes {
                    point,
                    cell: vec![],
                },
            }))],
        },
        file_path: None,
    };
    vtk.export_ascii(path)
        .map_err(|e| anyhow::anyhow!("writing {}: {e:?}", path.display()))?;
    Ok(())
}
