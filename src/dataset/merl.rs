//! The MERL BRDF database's binary format (Matusik et al. 2003): its geometry.
//!
//! Three little-endian int32 dimensions (90, 90, 180), then 3 × 90 × 90 × 180
//! little-endian float64 values: the red block, the green block, the blue block.
//! Cell (i, j, k) of a block is at index (i · 90 + j) · 180 + k, over the
//! Rusinkiewicz half/difference angles with the standard indexing: i = √(θh/(π/2))
//! · 90 (square-root spaced), j = θd/(π/2) · 90, k = φd/π · 180 (reciprocity folds
//! φd into [0, π)). Stored values are divided by the standard scales 1/1500,
//! 1.15/1500 and 1.66/1500, so a reader multiplies them back; a negative value is
//! an invalid cell.

use std::f64::consts::PI;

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
