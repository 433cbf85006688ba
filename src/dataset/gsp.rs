//! gsp-csv, a session's `measurements.csv`, and any CSV with its geometry columns
//! (`theta_i_deg, phi_i_deg, theta_o_deg, phi_o_deg`) and `brdf_Y_sr` or `Y`.

use std::path::Path;

use anyhow::{Result, bail};

use super::{UsageError, read_input, table};
use crate::color::Weights;
use crate::fit::{Dataset, Row};

/// Reads the rows of a gsp-csv file (or any CSV with the geometry columns and
/// `brdf_Y_sr` or `Y`; `X`, `Y` and `Z` together give the tristimulus channels);
/// errors name the file and line.
pub fn read_rows(path: &Path) -> Result<Vec<Row>> {
    let text = read_input(path)?;
    parse_rows(path, &text)
}

/// [`read_rows`] on text already read from `path`; every cell used is checked
/// against its column's domain ([`table`]).
fn parse_rows(path: &Path, text: &str) -> Result<Vec<Row>> {
    let csv = table::Csv::parse(path, text)?;
    let [a, b, c, d] = csv.geometry()?;
    let (value, from_y) = match (csv.col("brdf_Y_sr"), csv.col("Y")) {
        (Some(i), _) => (i, false),
        (None, Some(i)) => (i, true),
        _ => bail!(UsageError(format!(
            "{}:{}: the header needs brdf_Y_sr or Y",
            path.display(),
            csv.header_line
        ))),
    };
    let orient = csv.col("orientation_deg");
    let tristimulus = match (csv.col("X"), csv.col("Y"), csv.col("Z")) {
        (Some(x), Some(y), Some(z)) => Some([x, y, z]),
        _ => None,
    };
    let mut rows = Vec::new();
    for &(n, line) in &csv.rows {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |i: usize| csv.number(n, &f, i);
        let y = num(value)?;
        let to_fr = |y: f64| y / 100.0 / std::f64::consts::PI;
        let fr = if from_y { to_fr(y) } else { y };
        let xyz = match tristimulus {
            Some([x, y, z]) => Some([to_fr(num(x)?), to_fr(num(y)?), to_fr(num(z)?)]),
            None => None,
        };
        rows.push(Row {
            geometry: [num(a)?, num(b)?, num(c)?, num(d)?],
            fr,
            orientation: orient.map(num).transpose()?.unwrap_or(0.0),
            xyz,
        });
    }
    Ok(rows)
}

/// The dataset of a gsp-csv (or foreign) file: its rows, and the white point of the
/// colorimetry its header names (`# colorimetry: D65/10°, …`), if it names one.
pub fn read_dataset(path: &Path, max_theta: f64) -> Result<Dataset> {
    let text = read_input(path)?;
    let text = table::without_bom(&text);
    let mut data = Dataset::from_rows(parse_rows(path, text)?, max_theta);
    if let Some(c) = crate::session::measurements::colorimetry(&crate::session::measurements::header_meta(text)) {
        let w = Weights::new(c).white;
        data.white = Some([w.x, w.y, w.z]);
    }
    Ok(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_byte_order_mark_hides_neither_the_header_lines_nor_the_columns() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bom.csv");
        let text = "\u{feff}# colorimetry: A/2°, CIE 15\ntheta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,brdf_Y_sr\n30,0,10,180,0.2\n";
        std::fs::write(&path, text).unwrap();
        let data = read_dataset(&path, 80.0).unwrap();
        assert_eq!(data.samples.len(), 1);
        let a = Weights::new("A/2°".parse().unwrap()).white;
        assert_eq!(data.white, Some([a.x, a.y, a.z]));
    }
}
