//! The MERL BRDF database's binary format (Matusik et al. 2003), read as samples.
//!
//! Three little-endian int32 dimensions (90, 90, 180), then 3 × 90 × 90 × 180
//! little-endian float64 values: the red block, the green block, the blue block.
//! Cell (i, j, k) of a block is at index (i · 90 + j) · 180 + k, over the
//! Rusinkiewicz half/difference angles with the standard indexing: i = √(θh/(π/2))
//! · 90 (square-root spaced), j = θd/(π/2) · 90, k = φd/π · 180 (reciprocity folds
//! φd into [0, π)). Stored values are divided by the standard scales 1/1500,
//! 1.15/1500 and 1.66/1500, so a reader multiplies them back; a negative value is
//! an invalid cell.
//!
//! Each cell becomes one sample at the angles its lookup maps exactly to (the
//! cell's lower edges, [`cell_angles`]), with φh = 0 (the table is isotropic); L
//! is the difference vector turned into the half vector's frame, V its mirror
//! image ([`directions`]). Invalid cells, and cells whose directions lie below
//! the surface, are left out as invalid. The channels are linear sRGB (what
//! `gonio export --format merl` writes), converted to XYZ by the inverse of
//! [`crate::color::linear_srgb`]: Y is the f_r a `--channel Y` fit takes, and X,
//! Y, Z the channels of a `--channel XYZ` fit, with D65 as the white.
//!
//! A full table has about 1.5 million valid cells. The three blocks are read side
//! by side through three buffered readers, so nothing is held but the samples.

use std::f64::consts::PI;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;

use anyhow::Result;

use super::{Input, Source, UsageError};
use crate::color::srgb_to_xyz;
use crate::fit::{Dataset, Row};
use crate::units::Vec3;

/// Grid dimensions: θh, θd, φd.
pub const DIMS: [usize; 3] = [90, 90, 180];
/// The standard scale of each channel (red, green, blue).
pub const SCALE: [f64; 3] = [1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0];
/// Cells in one channel's block.
pub const CELLS: usize = DIMS[0] * DIMS[1] * DIMS[2];
/// Bytes of the header.
pub const HEADER_BYTES: u64 = 12;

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

/// The dimensions a header of `bytes` declares, checked against [`DIMS`]; the
/// error names the field.
pub fn check_header(bytes: [u8; 12]) -> Result<(), String> {
    let names = ["θh", "θd", "φd"];
    for (f, want) in DIMS.iter().enumerate() {
        let c = &bytes[4 * f..4 * f + 4];
        let got = i32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        if i64::from(got) != *want as i64 {
            return Err(format!(
                "header field {} (the {} count, bytes {}–{}) is {got}, not {want}: not a MERL table of {} × {} × {}",
                f + 1,
                names[f],
                4 * f,
                4 * f + 3,
                DIMS[0],
                DIMS[1],
                DIMS[2]
            ));
        }
    }
    Ok(())
}

/// The error of a MERL file at `path`.
fn bad(path: &Path, what: impl std::fmt::Display) -> anyhow::Error {
    UsageError(format!("{}: {what}", path.display())).into()
}

/// Reads the MERL table at `path`; samples beyond `max_theta` are left out.
pub fn read(path: &Path, max_theta: f64) -> Result<Input> {
    let open = || File::open(path).map_err(|e| bad(path, format!("cannot read: {e}")));
    let mut file = open()?;
    let len = file
        .metadata()
        .map_err(|e| bad(path, format!("cannot read: {e}")))?
        .len();
    let block = (CELLS * 8) as u64;
    let want = HEADER_BYTES + 3 * block;
    let mut header = [0u8; 12];
    if len < HEADER_BYTES {
        return Err(bad(
            path,
            format!("{len} bytes: a MERL table starts with three int32 dimensions (12 bytes)"),
        ));
    }
    file.read_exact(&mut header).map_err(|e| bad(path, e))?;
    check_header(header).map_err(|e| bad(path, e))?;
    if len != want {
        let at = if len < want {
            let off = len - HEADER_BYTES;
            let ch = ["red", "green", "blue"][(off / block) as usize];
            format!(
                "it ends at offset {len}, in the {ch} block at cell {}",
                (off % block) / 8
            )
        } else {
            format!("it has {} bytes after the blue block", len - want)
        };
        return Err(bad(
            path,
            format!(
                "{len} bytes; a {} × {} × {} table needs {want}: {at}",
                DIMS[0], DIMS[1], DIMS[2]
            ),
        ));
    }
    let mut blocks = Vec::with_capacity(3);
    for c in 0..3u64 {
        let mut f = open()?;
        f.seek(SeekFrom::Start(HEADER_BYTES + c * block))
            .map_err(|e| bad(path, e))?;
        blocks.push(BufReader::with_capacity(1 << 16, f));
    }
    let m = srgb_to_xyz();
    let mut failure: Option<anyhow::Error> = None;
    let mut cell = 0;
    let rows = std::iter::from_fn(|| {
        if cell == CELLS || failure.is_some() {
            return None;
        }
        let mut rgb = [0.0; 3];
        for (c, r) in blocks.iter_mut().enumerate() {
            let mut b = [0u8; 8];
            let offset = HEADER_BYTES + c as u64 * block + cell as u64 * 8;
            if let Err(e) = r.read_exact(&mut b) {
                failure = Some(bad(path, format!("offset {offset}: {e}")));
                return None;
            }
            let v = f64::from_le_bytes(b);
            if !v.is_finite() {
                let (i, j, k) = (cell / (DIMS[1] * DIMS[2]), cell / DIMS[2] % DIMS[1], cell % DIMS[2]);
                failure = Some(bad(
                    path,
                    format!(
                        "offset {offset} (cell ({i}, {j}, {k}) of the {} block): {v} is not a value",
                        ["red", "green", "blue"][c]
                    ),
                ));
                return None;
            }
            rgb[c] = v * SCALE[c];
        }
        let row = cell_row(cell, rgb, &m);
        cell += 1;
        Some(row)
    });
    let data = Dataset::from_rows(rows, max_theta);
    if let Some(e) = failure {
        return Err(e);
    }
    let mut data = data;
    data.white = Some(m.map(|r| 100.0 * (r[0] + r[1] + r[2])));
    Ok(Input {
        data,
        source: Source {
            path: path.display().to_string(),
            format: format!(
                "MERL binary table ({} × {} × {} cells, half/difference angles)",
                DIMS[0], DIMS[1], DIMS[2]
            ),
            channel: "Y from RGB (linear sRGB, D65)".into(),
            units: "f_r, sr⁻¹ (the standard scales applied), no cosine factor".into(),
            rows: CELLS,
            weights: None,
        },
    })
}

/// The sample of cell number `cell` with channel values `rgb` (f_r, sr⁻¹): NaN
/// (left out) for an invalid cell or one below the surface.
fn cell_row(cell: usize, rgb: [f64; 3], srgb_to_xyz: &[[f64; 3]; 3]) -> Row {
    let (th, td, pd) = cell_angles(cell / (DIMS[1] * DIMS[2]), cell / DIMS[2] % DIMS[1], cell % DIMS[2]);
    let (l, v) = directions(th, 0.0, td, pd);
    let (ti, pi) = l.to_polar_deg();
    let (to, po) = v.to_polar_deg();
    let valid = rgb.iter().all(|c| *c >= 0.0) && l.z > 0.0 && v.z > 0.0;
    let xyz = srgb_to_xyz.map(|r| r[0] * rgb[0] + r[1] * rgb[1] + r[2] * rgb[2]);
    Row {
        geometry: [ti, pi, to, po],
        fr: if valid { xyz[1] } else { f64::NAN },
        orientation: 0.0,
        xyz: valid.then_some(xyz),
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

    #[test]
    fn a_header_with_other_dimensions_is_refused_naming_the_field() {
        let mut h = [0u8; 12];
        for (f, d) in [90i32, 45, 180].iter().enumerate() {
            h[4 * f..4 * f + 4].copy_from_slice(&d.to_le_bytes());
        }
        let e = check_header(h).unwrap_err();
        assert!(
            e.starts_with("header field 2 (the θd count, bytes 4–7) is 45, not 90"),
            "{e}"
        );
    }
}
