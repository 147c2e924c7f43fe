//! Storage of co-moving sums: format `kphiCM03` is the magic followed by the serde form of the
//! configurations in postcard (f64 bit-exact; a window flag other than 0 or 1 is an error).
//! `kphiCM02` (with each configuration's depths and window flag) and `kphiCM01` (without: depths
//! unknown, every configuration in the window) were written field by field and are still read.

use super::super::field_frame::{decode_tagged, encode_tagged, Reader};
use super::{ComovingGrid, ComovingSums};

const MAGIC: &[u8; 8] = b"kphiCM03";

/// Compact binary form of a list of configurations, for storage.
pub fn encode_configurations(configurations: &[ComovingSums]) -> Vec<u8> {
    encode_tagged(MAGIC, &configurations)
}

/// Reads [`encode_configurations`]' output, or a blob of formats CM01 and CM02.
pub fn decode_configurations(bytes: &[u8]) -> Result<Vec<ComovingSums>, String> {
    let configurations: Vec<ComovingSums> = match bytes.get(..8) {
        Some(m) if m == MAGIC => decode_tagged(&bytes[8..], "co-moving field blob")?,
        Some(b"kphiCM01") => decode_word_format(&bytes[8..], 1)?,
        Some(b"kphiCM02") => decode_word_format(&bytes[8..], 2)?,
        _ => return Err("not a co-moving field blob".into()),
    };
    for c in &configurations {
        let n = c.grid.n_r.checked_mul(c.grid.n_z);
        let consistent = n.is_some_and(|n| {
            n <= 1 << 24
                && [
                    c.stress.len(),
                    c.stress_raw.len(),
                    c.velocity.len(),
                    c.density.len(),
                    c.contacts.len(),
                    c.count.len(),
                ]
                .iter()
                .all(|&len| len == n)
        });
        if !consistent {
            return Err("co-moving field blob: cell arrays do not match the grid".into());
        }
    }
    Ok(configurations)
}

/// Formats `kphiCM01` and `kphiCM02` (body after the magic), field by field as 8-byte
/// little-endian words: per configuration the grid, frame and configuration counts, (CM02 only)
/// the first and last depth and the window flag, then per cell the sums.
fn decode_word_format(rest: &[u8], version: u32) -> Result<Vec<ComovingSums>, String> {
    let mut r = Reader {
        rest,
        what: "co-moving field blob",
    };
    let n = r.u()? as usize;
    let mut out = Vec::with_capacity(n.min(1 << 16));
    for _ in 0..n {
        let dr = r.f()?;
        let dz = r.f()?;
        let n_r = r.u()? as usize;
        let j_min = r.u()? as i64;
        let n_z = r.u()? as usize;
        let frames = r.u()? as u32;
        let configurations = r.u()? as u32;
        if n_r.checked_mul(n_z).is_none_or(|c| c > 1 << 24) {
            return Err("co-moving grid too large".into());
        }
        let grid = ComovingGrid {
            dr,
            dz,
            n_r,
            j_min,
            n_z,
        };
        let mut c = ComovingSums::new(grid);
        c.frames = frames;
        c.configurations = configurations;
        if version >= 2 {
            c.first_depth = r.f()?;
            c.last_depth = r.f()?;
            c.in_window = match r.u()? {
                0 => false,
                1 => true,
                other => return Err(format!("co-moving field blob: window flag {other}")),
            };
        }
        for i in 0..grid.cells() {
            for a in 0..9 {
                c.stress[i][a] = r.f()?;
            }
            for a in 0..9 {
                c.stress_raw[i][a] = r.f()?;
            }
            for a in 0..3 {
                c.velocity[i][a] = r.f()?;
            }
            c.density[i] = r.f()?;
            c.contacts[i] = r.f()?;
            c.count[i] = r.u()? as u32;
        }
        out.push(c);
    }
    if !r.rest.is_empty() {
        return Err("trailing bytes after co-moving fields".into());
    }
    Ok(out)
}

#[cfg(test)]
mod storage_tests {
    use super::super::in_depth_window;
    use super::*;

    fn sums(first: f64, last: f64, in_window: bool, value: f64) -> ComovingSums {
        let grid = ComovingGrid {
            dr: 1e-3,
            dz: 1e-3,
            n_r: 2,
            j_min: -3,
            n_z: 2,
        };
        let mut c = ComovingSums::new(grid);
        c.frames = 3;
        c.configurations = 1;
        c.first_depth = first;
        c.last_depth = last;
        c.in_window = in_window;
        c.stress[1][4] = value;
        c.count[3] = 2;
        c
    }

    /// Depths and window flags survive storage bit for bit; blobs of format 1 (no depths) still
    /// read, all in the window, and never match an analysis-time depth window.
    #[test]
    fn configurations_keep_their_depths_and_old_blobs_still_read() {
        let stored = vec![sums(0.01, 0.02, false, 1.5), sums(0.025, 0.03, true, -0.0)];
        let decoded = decode_configurations(&encode_configurations(&stored)).unwrap();
        assert_eq!(decoded.len(), 2);
        for (a, b) in stored.iter().zip(&decoded) {
            assert_eq!(a.first_depth.to_bits(), b.first_depth.to_bits());
            assert_eq!(a.last_depth.to_bits(), b.last_depth.to_bits());
            assert_eq!(a.in_window, b.in_window);
            assert_eq!(a.stress[1][4].to_bits(), b.stress[1][4].to_bits());
            assert_eq!(a.count, b.count);
        }
        let chosen = in_depth_window(&decoded, 0.022, 0.05);
        assert_eq!(chosen.len(), 1);
        assert_eq!(chosen[0].first_depth, 0.025);
        // Format 1: the word layout without the depth fields.
        let old = word_format_blob(&stored[0], 1);
        let legacy = decode_configurations(&old).unwrap();
        assert_eq!(legacy.len(), 1);
        assert!(legacy[0].first_depth.is_nan() && legacy[0].in_window);
        assert_eq!(legacy[0].stress[1][4], 1.5);
        assert!(in_depth_window(&legacy, 0.0, 1.0).is_empty());
        // Format 2 reads back the depths and flags as written.
        let cm02 = decode_configurations(&word_format_blob(&stored[1], 2)).unwrap();
        assert_eq!(cm02[0], stored[1]);
        // A corrupt window flag is an error, not a default: in CM02 and in CM03 (postcard's bool
        // is the blob's last byte for one configuration).
        let mut bad = word_format_blob(&stored[0], 2);
        let flag_at = 8 + 8 + 16 + 40 + 16;
        bad[flag_at] = 7;
        assert!(decode_configurations(&bad).is_err());
        let mut bad = encode_configurations(&stored[..1]);
        *bad.last_mut().unwrap() = 7;
        assert!(decode_configurations(&bad).is_err());
        // A blob whose cell arrays do not fit its grid is refused.
        let mut short = stored[0].clone();
        short.count.pop();
        assert!(decode_configurations(&encode_configurations(&[short])).is_err());
    }

    /// One configuration in the word layout of CM01 (no depths) or CM02.
    fn word_format_blob(c: &ComovingSums, version: u32) -> Vec<u8> {
        let mut old = if version == 1 {
            b"kphiCM01"
        } else {
            b"kphiCM02"
        }
        .to_vec();
        old.extend_from_slice(&1u64.to_le_bytes());
        for x in [c.grid.dr, c.grid.dz] {
            old.extend_from_slice(&x.to_le_bytes());
        }
        let g = c.grid;
        for x in [
            g.n_r as u64,
            g.j_min as u64,
            g.n_z as u64,
            c.frames as u64,
            c.configurations as u64,
        ] {
            old.extend_from_slice(&x.to_le_bytes());
        }
        if version >= 2 {
            old.extend_from_slice(&c.first_depth.to_le_bytes());
            old.extend_from_slice(&c.last_depth.to_le_bytes());
            old.extend_from_slice(&(c.in_window as u64).to_le_bytes());
        }
        for i in 0..g.cells() {
            for a in 0..9 {
                old.extend_from_slice(&c.stress[i][a].to_le_bytes());
            }
            for a in 0..9 {
                old.extend_from_slice(&c.stress_raw[i][a].to_le_bytes());
            }
            for a in 0..3 {
                old.extend_from_slice(&c.velocity[i][a].to_le_bytes());
            }
            old.extend_from_slice(&c.density[i].to_le_bytes());
            old.extend_from_slice(&c.contacts[i].to_le_bytes());
            old.extend_from_slice(&(c.count[i] as u64).to_le_bytes());
        }
        old
    }
}
