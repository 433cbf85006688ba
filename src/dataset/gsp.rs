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

use super::{Input, Source, UsageError, table};
use crate::color::Weights;
use crate::fit::{Dataset, Row};
use crate::session::measurements::{colorimetry, header_meta};

/// Reads the rows of a gsp-csv file (or any CSV with the geometry columns and
/// `brdf_Y_sr` or `Y`; `X`, `Y` and `Z` together give the tristimulus channels);
/// errors name the file and line.
pub fn read_rows(path: &Path) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    stream(path, table::Stream::open(path)?, |r| r, |r| rows.push(r))?;
    Ok(rows)
}

/// Which column gives f_r, and how.
#[derive(Clone, Copy)]
enum Value {
    /// f_r in sr⁻¹.
    Fr(usize),
    /// The luminance factor Y = 100 π f_r.
    Y(usize),
}

/// The columns a row is read from.
#[derive(Clone, Copy)]
struct Columns {
    geometry: [usize; 4],
    value: Value,
    orientation: Option<usize>,
    tristimulus: Option<[usize; 3]>,
}

impl Columns {
    /// The columns of the header `csv` holds (from `path`).
    fn of(path: &Path, csv: &table::Csv<'_>) -> Result<Columns> {
        let geometry = csv.geometry()?;
        let value = match (csv.find("brdf_Y_sr"), csv.col("Y")) {
            (Some(i), _) => Value::Fr(i),
            (None, Some(i)) => Value::Y(i),
            _ => bail!(UsageError(format!(
                "{}:{}: the header needs brdf_Y_sr (or f_r) or Y",
                path.display(),
                csv.header_line
            ))),
        };
        let tristimulus = match (csv.col("X"), csv.col("Y"), csv.col("Z")) {
            (Some(x), Some(y), Some(z)) => Some([x, y, z]),
            _ => None,
        };
        Ok(Columns {
            geometry,
            value,
            orientation: csv.col("orientation_deg"),
            tristimulus,
        })
    }

    /// The row at `line` (1-based) of `text`, every cell used checked against its
    /// column's domain ([`table`]).
    fn row(&self, csv: &table::Csv<'_>, line: usize, text: &str) -> Result<Row> {
        // The cells on the stack: no allocation per row.
        let mut cells = [""; 64];
        let mut count = 0;
        for (slot, cell) in cells.iter_mut().zip(table::cells(text)) {
            *slot = cell;
            count += 1;
        }
        let many;
        let f: &[&str] = if count == cells.len() && table::cells(text).nth(cells.len()).is_some() {
            many = table::cells(text).collect::<Vec<&str>>();
            &many
        } else {
            &cells[..count]
        };
        let num = |i: usize| csv.number(line, f, i);
        let to_fr = |y: f64| y / 100.0 / std::f64::consts::PI;
        let fr = match self.value {
            Value::Fr(i) => num(i)?,
            Value::Y(i) => to_fr(num(i)?),
        };
        let xyz = match self.tristimulus {
            Some([x, y, z]) => Some([to_fr(num(x)?), to_fr(num(y)?), to_fr(num(z)?)]),
            None => None,
        };
        let [a, b, c, d] = self.geometry;
        Ok(Row {
            geometry: [num(a)?, num(b)?, num(c)?, num(d)?],
            fr,
            orientation: self.orientation.map(num).transpose()?.unwrap_or(0.0),
            xyz,
        })
    }
}

/// The rows of `stream` (opened on `path`) through `map`, side by side, and
/// the results to `sink` in file order; returns the columns used.
fn stream<T: Send>(
    path: &Path,
    stream: table::Stream,
    map: impl Fn(Row) -> T + Sync,
    sink: impl FnMut(T),
) -> Result<Columns> {
    let head = stream.head.clone();
    let csv = table::Csv::parse(path, &head)?;
    let cols = Columns::of(path, &csv)?;
    stream.rows(|n, line| Ok(map(cols.row(&csv, n, line)?)), sink)?;
    Ok(cols)
}

/// The dataset of a gsp-csv (or foreign) file: its rows, and the white point of the
/// colorimetry its header names (`# colorimetry: D65/10°, …`), if it names one.
pub fn read_dataset(path: &Path, max_theta: f64) -> Result<Dataset> {
    Ok(read(path, max_theta)?.data)
}

/// [`read_dataset`], with what the file is.
pub fn read(path: &Path, max_theta: f64) -> Result<Input> {
    read_stream(path, table::Stream::open(path)?, max_theta)
}

/// [`read`] on a stream already opened on `path` (its head read).
pub fn read_stream(path: &Path, s: table::Stream, max_theta: f64) -> Result<Input> {
    let meta = header_meta(&s.head);
    let mut data = Dataset::default();
    // Reserved once, a little over the estimate: a large file's samples are most of the memory.
    let estimate = s.estimated_lines();
    data.samples.reserve(estimate + estimate / 64);
    let mut n = 0;
    let cols = stream(
        path,
        s,
        |r| Dataset::entry(r, max_theta),
        |e| {
            n += 1;
            data.push(e);
        },
    )?;
    if data.samples.capacity() > data.samples.len() + data.samples.len() / 32 + 1024 {
        data.samples.shrink_to_fit();
    }
    let tristimulus = cols.tristimulus.is_some();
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
    let (channel, units) = match cols.value {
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
            weights: None,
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
