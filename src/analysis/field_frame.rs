//! One recorded frame of coarse-grained fields (geometry + one grid per estimator) and its
//! compact binary form, kept opaque by the kernel in checkpoints and stored in the database.
//! Format `kphiCG02`: the magic, then the serde form in postcard (every f64 as its 8
//! little-endian bytes, so a frame round-trips bit for bit; an unknown estimator is an error).
//! Format `kphiCG01` (field by field, before serde) is still read.

use super::coarse_grain::{CellField, Estimator, FieldGrid, RingGrid};
use super::friction_angle::FrameGeometry;

const MAGIC: &[u8; 8] = b"kphiCG02";
const MAGIC_V1: &[u8; 8] = b"kphiCG01";

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FieldFrame {
    pub geometry: FrameGeometry,
    pub fields: Vec<FieldGrid>,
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

/// The magic followed by the serde form of `value` in postcard; shared with the co-moving blob.
pub(super) fn encode_tagged<T: serde::Serialize>(magic: &[u8; 8], value: &T) -> Vec<u8> {
    postcard::to_extend(value, magic.to_vec()).expect("postcard writes into memory without failing")
}

/// Reads [`encode_tagged`]'s body (after the magic); trailing bytes are an error.
pub(super) fn decode_tagged<T: serde::de::DeserializeOwned>(
    body: &[u8],
    what: &str,
) -> Result<T, String> {
    let (value, rest) = postcard::take_from_bytes(body).map_err(|e| format!("{what}: {e}"))?;
    if !rest.is_empty() {
        return Err(format!("trailing bytes after the {what}"));
    }
    Ok(value)
}

impl FieldFrame {
    pub fn encode(&self) -> Vec<u8> {
        encode_tagged(MAGIC, self)
    }

    /// Reads a frame of format `kphiCG02` or `kphiCG01`.
    pub fn decode(bytes: &[u8]) -> Result<FieldFrame, String> {
        let frame: FieldFrame = match bytes.get(..8) {
            Some(m) if m == MAGIC => decode_tagged(&bytes[8..], "field frame")?,
            Some(m) if m == MAGIC_V1 => FieldFrame::decode_v1(&bytes[8..])?,
            _ => return Err("not a kphi field frame".into()),
        };
        for field in &frame.fields {
            if field.grid.n_r.checked_mul(field.grid.n_z) != Some(field.cells.len()) {
                return Err("field frame: cell count does not match its grid".into());
            }
        }
        Ok(frame)
    }

    /// Format `kphiCG01`: geometry, then per estimator its code and parameter, the grid and
    /// the cells, all as 8-byte little-endian words.
    fn decode_v1(body: &[u8]) -> Result<FieldFrame, String> {
        let mut r = Reader {
            rest: body,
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
