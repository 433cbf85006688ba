//! gsp-csv, a session's `measurements.csv`, and plain CSV: any CSV whose header
//! names the geometry and a value.
//!
//! Columns, by name in any order (other columns are ignored):
//!
//! - θi, φi, θo, φo in degrees, sample frame: `theta_i_deg, phi_i_deg,
//!   theta_o_deg, phi_o_deg`, or a spelling of [`table::SPELLINGS`] in any
//!   case (`theta_i`, `thetai`, `theta_in`, `theta_l`; `phi_i`, …; `theta_o`,
//!   `theta_out`, `theta_v`, `theta_r`; `phi_o`, …);
//! - the value: `brdf_Y_sr`, or `f_r`, `fr`, `f_r_sr`, `brdf` — f_r in sr⁻¹, no
//!   cosine factor; or, without any of them, `Y`, the luminance factor of a
//!   session (Y = 100 π f_r);
//! - optionally `X`, `Y` and `Z` together, tristimulus values scaled as a
//!   session's (Y = 100 π f_r; a perfect diffuser has Y = 100), for `--channel XYZ`;
//! - optionally `orientation_deg`, the sample's orientation (0 without it).
//!
//! `#` lines are comments; a `# key: value` header before the column row is read
//! for `format` (a gonio session says `gsp-csv`) and `colorimetry`.

use std::path::Path;

use anyhow::{Result, bail};

use super::{Input, Source, UsageError, read_input, table};
use crate::color::Weights;
use crate::fit::{Dataset, Row};
use crate::session::measurements::{colorimetry, header_meta};

/// Reads the rows of a gsp-csv file (or any CSV with the geometry columns and
/// `brdf_Y_sr` or `Y`; `X`, `Y` and `Z` together give the tristimulus channels);
/// errors name the file and line.
pub fn read_rows(path: &Path) -> Result<Vec<Row>> {
    let text = read_input(path)?;
    Ok(parse_rows(path, &text)?.0)
}

/// Which column gives f_r, and how.
#[derive(Clone, Copy)]
enum Value {
    /// f_r in sr⁻¹.
    Fr(usize),
    /// The luminance factor Y = 100 π f_r.
    Y(usize),
}

/// [`read_rows`] on text already read from `path`, with the value column used;
/// every cell used is checked against its column's domain ([`table`]).
fn parse_rows(path: &Path, text: &str) -> Result<(Vec<Row>, Value, bool)> {
    let csv = table::Csv::parse(path, text)?;
    let [a, b, c, d] = csv.geometry()?;
    let value = match (csv.find("brdf_Y_sr"), csv.col("Y")) {
        (Some(i), _) => Value::Fr(i),
        (None, Some(i)) => Value::Y(i),
        _ => bail!(UsageError(format!(
            "{}:{}: the header needs brdf_Y_sr (or f_r) or Y",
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
        let to_fr = |y: f64| y / 100.0 / std::f64::consts::PI;
        let fr = match value {
            Value::Fr(i) => num(i)?,
            Value::Y(i) => to_fr(num(i)?),
        };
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
    Ok((rows, value, tristimulus.is_some()))
}

/// The dataset of a gsp-csv (or foreign) file: its rows, and the white point of the
/// colorimetry its header names (`# colorimetry: D65/10°, …`), if it names one.
pub fn read_dataset(path: &Path, max_theta: f64) -> Result<Dataset> {
    Ok(read(path, max_theta)?.data)
}

/// [`read_dataset`], with what the file is.
pub fn read(path: &Path, max_theta: f64) -> Result<Input> {
    let text = read_input(path)?;
    parse(path, &text, max_theta)
}

/// [`read`] on text already read from `path`.
pub fn parse(path: &Path, text: &str, max_theta: f64) -> Result<Input> {
    let text = table::without_bom(text);
    let (rows, value, tristimulus) = parse_rows(path, text)?;
    let n = rows.len();
    let mut data = Dataset::from_rows(rows, max_theta);
    let meta = header_meta(text);
    let colours = colorimetry(&meta);
    if let Some(c) = colours {
        let w = Weights::new(c).white;
        data.white = Some([w.x, w.y, w.z]);
    }
    let key = |k: &str| meta.iter().find(|(m, _)| m == k).map(|(_, v)| v.as_str());
    let format = match (key("format"), key("version")) {
        (Some("gsp-csv"), v) => format!("gonio session (gsp-csv {})", v.unwrap_or("?")),
        _ => "plain CSV".to_string(),
    };
    let colours = colours.map_or(String::new(), |c| format!(", {c}"));
    let (channel, units) = match value {
        Value::Fr(_) if tristimulus => (format!("Y (with X and Z{colours})"), "f_r, sr⁻¹"),
        Value::Fr(_) => ("as given (one value per row)".to_string(), "f_r, sr⁻¹"),
        Value::Y(_) => (format!("Y{colours}"), "f_r = Y/100/π, sr⁻¹"),
    };
    Ok(Input {
        data,
        source: Source {
            path: path.display().to_string(),
            format,
            channel,
            units: format!("{units}, no cosine factor"),
            rows: n,
        },
    })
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
