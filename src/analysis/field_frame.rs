//! One recorded frame of coarse-grained fields (geometry + one grid per estimator) and its
//! compact binary form, kept opaque by the kernel in checkpoints and stored in the database.
//! Little-endian f64 throughout, so a frame round-trips bit for bit.

use super::coarse_grain::{CellField, Estimator, FieldGrid, RingGrid};
use super::friction_angle::FrameGeometry;

const MAGIC: &[u8; 8] = b"kphiCG01";

#[derive(Clone, Debug, PartialEq)]
pub struct FieldFrame {
    pub geometry: FrameGeometry,
    pub fields: Vec<FieldGrid>,
}

struct Writer(Vec<u8>);
impl Writer {
    fn f(&mut self, x: f64) {
        self.0.extend_from_slice(&x.to_le_bytes());
    }
    fn u(&mut self, x: u64) {
        self.0.extend_from_slice(&x.to_le_bytes());
    }
}

/// Reads 8-byte little-endian words off a byte slice; `what` names the format in errors.
/// Shared by the field-frame and co-moving codecs.
pub(super) struct Reader<'a> {
    pub(super) rest: &'a [u8],
    pub(super) what: &'static str,
}

impl Reader<'_> {
    fn take8(&mut self) -> Result<[u8; 8], String> {
        if self.rest.len() < 8 {
            return Err(format!("{} truncated", self.what));
        }
        let (head, rest) = self.rest.split_at(8);
        self.rest = rest;
        Ok(head.try_into().unwrap())
    }
    pub(super) fn f(&mut self) -> Result<f64, String> {
        Ok(f64::from_le_bytes(self.take8()?))
    }
    pub(super) fn u(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take8()?))
    }
}

impl FieldFrame {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer(MAGIC.to_vec());
        let g = &self.geometry;
        for x in [
            g.depth,
            g.surface_height,
            g.intruder_bottom,
            g.intruder_radius,
            g.intruder_length,
            g.container_radius,
            g.grain_diameter,
            g.lithostatic_gradient,
        ] {
            w.f(x);
        }
        w.u(self.fields.len() as u64);
        for field in &self.fields {
            let (kind, parameter) = match field.estimator {
                Estimator::Paper { grain_diameter } => (0, grain_diameter),
                Estimator::Gauss { width } => (1, width),
            };
            w.u(kind);
            w.f(parameter);
            let grid = &field.grid;
            w.f(grid.dr);
            w.f(grid.dz);
            w.u(grid.n_r as u64);
            w.u(grid.n_z as u64);
            w.f(grid.z0);
            w.f(grid.azimuth_spacing);
            for c in &field.cells {
                for x in c.stress {
                    w.f(x);
                }
                w.f(c.density);
                for x in c.velocity {
                    w.f(x);
                }
                w.f(c.contacts);
            }
        }
        w.0
    }

    pub fn decode(bytes: &[u8]) -> Result<FieldFrame, String> {
        if bytes.len() < 8 || &bytes[..8] != MAGIC {
            return Err("not a kphi field frame".into());
        }
        let mut r = Reader {
            rest: &bytes[8..],
            what: "field frame",
        };
        let geometry = FrameGeometry {
            depth: r.f()?,
            surface_height: r.f()?,
            intruder_bottom: r.f()?,
            intruder_radius: r.f()?,
            intruder_length: r.f()?,
            container_radius: r.f()?,
            grain_diameter: r.f()?,
            lithostatic_gradient: r.f()?,
        };
        let n = r.u()? as usize;
        let mut fields = Vec::with_capacity(n.min(16));
        for _ in 0..n {
            let kind = r.u()?;
            let parameter = r.f()?;
            let estimator = match kind {
                0 => Estimator::Paper {
                    grain_diameter: parameter,
                },
                1 => Estimator::Gauss { width: parameter },
                other => return Err(format!("unknown estimator code {other}")),
            };
            let grid = RingGrid {
                dr: r.f()?,
                dz: r.f()?,
                n_r: r.u()? as usize,
                n_z: r.u()? as usize,
                z0: r.f()?,
                azimuth_spacing: r.f()?,
            };
            let cells_count = grid.n_r.checked_mul(grid.n_z).ok_or("grid too large")?;
            if cells_count * 14 * 8 > r.rest.len() {
                return Err("field frame truncated".into());
            }
            let mut cells = Vec::with_capacity(cells_count);
            for _ in 0..cells_count {
                let mut c = CellField::default();
                for x in c.stress.iter_mut() {
                    *x = r.f()?;
                }
                c.density = r.f()?;
                for x in c.velocity.iter_mut() {
                    *x = r.f()?;
                }
                c.contacts = r.f()?;
                cells.push(c);
            }
            fields.push(FieldGrid {
                grid,
                estimator,
                cells,
            });
        }
        if !r.rest.is_empty() {
            return Err("trailing bytes after the field frame".into());
        }
        Ok(FieldFrame { geometry, fields })
    }
}
