//! The MERL BRDF database's binary format (Matusik et al. 2003): three int32
//! dimensions (90, 90, 180) then 3 × 90 × 90 × 180 float64 values, red block,
//! green block, blue block, over the Rusinkiewicz half/difference angles
//! θh (square-root spaced), θd and φd (reciprocity folds φd into [0°, 180°)).
//! Stored values are divided by the standard scale factors 1/1500,
//! 1.15/1500 and 1.66/1500, so a reader multiplies them back.

use std::f64::consts::PI;
use std::io::{Read, Write};

use crate::units::Vec3;

/// Grid dimensions: θh, θd, φd.
pub const DIMS: [usize; 3] = [90, 90, 180];
/// The standard scale of each channel (red, green, blue).
pub const SCALE: [f64; 3] = [1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0];

/// The half/difference angles (radians) of grid cell (`i`, `j`, `k`): the
/// geometries a reader's lookup maps exactly to that cell.
pub fn cell_angles(i: usize, j: usize, k: usize) -> (f64, f64, f64) {
    let th = (i as f64 / DIMS[0] as f64).powi(2) * PI / 2.0;
    let td = j as f64 / DIMS[1] as f64 * PI / 2.0;
    let pd = k as f64 / DIMS[2] as f64 * PI;
    (th, td, pd)
}

/// (L, V) of half-vector angles (θh, φh) and difference angles (θd, φd).
pub fn directions(th: f64, ph: f64, td: f64, pd: f64) -> (Vec3, Vec3) {
    let d = Vec3::new(td.sin() * pd.cos(), td.sin() * pd.sin(), td.cos());
    // Rotate the difference vector from the half-vector frame: about y by θh, then about z by φh.
    let (st, ct) = th.sin_cos();
    let l = Vec3::new(ct * d.x + st * d.z, d.y, -st * d.x + ct * d.z);
    let (sp, cp) = ph.sin_cos();
    let l = Vec3::new(cp * l.x - sp * l.y, sp * l.x + cp * l.y, l.z);
    let h = Vec3::new(st * cp, st * sp, ct);
    let k = 2.0 * l.dot(h);
    (l, Vec3::new(k * h.x - l.x, k * h.y - l.y, k * h.z - l.z))
}

/// Index of cell (`i`, `j`, `k`) in one channel's block.
pub fn index(i: usize, j: usize, k: usize) -> usize {
    (i * DIMS[1] + j) * DIMS[2] + k
}

/// A tabulated BRDF: `rgb[c][index]` is f_r of channel `c`, sr⁻¹ (−1 where undefined).
pub struct Table {
    /// Red, green and blue blocks.
    pub rgb: [Vec<f64>; 3],
}

impl Table {
    /// Tabulates `f`, f_r per channel at half/difference angles (θh, θd, φd) in radians
    /// (−1 where undefined), at every cell's angles.
    pub fn from_fn(f: impl Fn(f64, f64, f64) -> [f64; 3] + Sync) -> Table {
        use rayon::prelude::*;
        let n = DIMS[0] * DIMS[1] * DIMS[2];
        let cells: Vec<[f64; 3]> = (0..n)
            .into_par_iter()
            .map(|c| {
                let (th, td, pd) = cell_angles(c / (DIMS[1] * DIMS[2]), (c / DIMS[2]) % DIMS[1], c % DIMS[2]);
                f(th, td, pd)
            })
            .collect();
        Table {
            rgb: [0, 1, 2].map(|ch| cells.iter().map(|c| c[ch]).collect()),
        }
    }

    /// Writes the binary file.
    pub fn write(&self, mut w: impl Write) -> std::io::Result<()> {
        for d in DIMS {
            w.write_all(&(d as i32).to_le_bytes())?;
        }
        for (ch, block) in self.rgb.iter().enumerate() {
            let mut buf = Vec::with_capacity(block.len() * 8);
            for v in block {
                let stored = if *v < 0.0 { -1.0 } else { v / SCALE[ch] };
                buf.extend_from_slice(&stored.to_le_bytes());
            }
            w.write_all(&buf)?;
        }
        Ok(())
    }

    /// Reads a binary file, checking its dimensions.
    pub fn read(mut r: impl Read) -> std::io::Result<Table> {
        let mut dims = [0u8; 12];
        r.read_exact(&mut dims)?;
        let got: Vec<i32> = dims
            .chunks(4)
            .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if got != DIMS.map(|d| d as i32) {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("MERL dimensions {got:?}, not {DIMS:?}"),
            ));
        }
        let n = DIMS[0] * DIMS[1] * DIMS[2];
        let mut block = |ch: usize| -> std::io::Result<Vec<f64>> {
            let mut buf = vec![0u8; n * 8];
            r.read_exact(&mut buf)?;
            Ok(buf
                .chunks(8)
                .map(|b| {
                    let v = f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]);
                    if v < 0.0 { -1.0 } else { v * SCALE[ch] }
                })
                .collect())
        };
        Ok(Table {
            rgb: [block(0)?, block(1)?, block(2)?],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_and_difference_angles_give_back_the_half_vector() {
        let (l, v) = directions(0.4, 0.7, 0.3, 1.1);
        let h = l.plus(v).normalized();
        let (th, ph) = h.to_polar_deg();
        assert!((th - 0.4f64.to_degrees()).abs() < 1e-9 && (ph - 0.7f64.to_degrees()).abs() < 1e-9);
        assert!((l.dot(h) - 0.3f64.cos()).abs() < 1e-12);
    }
}
