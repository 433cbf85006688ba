//! The MERL BRDF database's binary format (Matusik et al. 2003): three int32
//! dimensions (90, 90, 180) then 3 × 90 × 90 × 180 float64 values, red block,
//! green block, blue block, over the Rusinkiewicz half/difference angles
//! θh (square-root spaced), θd and φd (reciprocity folds φd into [0°, 180°)).
//! Stored values are divided by the standard scale factors 1/1500,
//! 1.15/1500 and 1.66/1500, so a reader multiplies them back. The geometry is
//! [`crate::dataset::merl`]'s, which also reads such a table as samples to fit.

use std::io::{Read, Write};

pub use crate::dataset::merl::{DIMS, SCALE, cell_angles, directions, index};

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
        crate::dataset::merl::check_header(dims)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))?;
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
