//! The CSV files `gonio fit` and `gonio eval` read: the header found past a
//! byte-order mark, comments and blank lines, and every cell they use checked
//! against its column's domain, with errors naming the file, line and column.

use std::path::Path;

use anyhow::Result;

use crate::domain::Interval;
use crate::error::UsageError;

/// The geometry columns, degrees.
pub const GEOMETRY: [&str; 4] = ["theta_i_deg", "phi_i_deg", "theta_o_deg", "phi_o_deg"];

/// Other spellings of a column, read in any case: each canonical name (read as
/// written) with the names a foreign file may give it instead.
pub const SPELLINGS: [(&str, &[&str]); 9] = [
    (
        "theta_i_deg",
        &["theta_i", "thetai", "theta_in", "theta_l", "incidence_deg"],
    ),
    ("phi_i_deg", &["phi_i", "phii", "phi_in", "phi_l"]),
    ("theta_o_deg", &["theta_o", "thetao", "theta_out", "theta_v", "theta_r"]),
    ("phi_o_deg", &["phi_o", "phio", "phi_out", "phi_v", "phi_r"]),
    ("brdf_Y_sr", &["f_r", "fr", "f_r_sr", "brdf"]),
    ("theta_s_deg", &["theta_s", "thetas", "scatter_deg"]),
    ("phi_s_deg", &["phi_s", "phis"]),
    ("brdf_sr", &["brdf_1_sr"]),
    ("cc_brdf_sr", &["cc_brdf", "ccbrdf", "cc-brdf", "cosine_corrected_brdf"]),
];

/// The canonical name of column `name`: itself if canonical, else the one it is a
/// spelling of (in any case), else itself.
pub fn canonical(name: &str) -> &str {
    if SPELLINGS.iter().any(|(c, _)| *c == name) {
        return name;
    }
    SPELLINGS
        .iter()
        .find(|(c, other)| c.eq_ignore_ascii_case(name) || other.iter().any(|o| o.eq_ignore_ascii_case(name)))
        .map_or(name, |(c, _)| c)
}

/// The domain of a column's cells, and whether NaN is allowed as a value that was
/// not measured (the sweep writes NaN for a point it could not reduce; such rows
/// are left out of a fit and counted).
fn domain(column: &str) -> Option<(Interval, bool)> {
    Some(match column {
        "theta_i_deg" | "theta_o_deg" => (Interval::closed(0.0, 90.0), false),
        // A scatter angle may be signed: negative on the source's side of the normal.
        "theta_s_deg" => (Interval::closed(-90.0, 90.0), false),
        "phi_i_deg" | "phi_o_deg" | "phi_s_deg" | "orientation_deg" => (Interval::closed(-360.0, 360.0), false),
        // f_r up to 10⁶ sr⁻¹ (a mirror-like lobe peaks near 10⁴); Y = 100 π f_r.
        // Slightly negative values are measurement noise, left out of a fit.
        "brdf_Y_sr" | "brdf_sr" | "cc_brdf_sr" => (Interval::closed(-1e6, 1e6), true),
        "X" | "Y" | "Z" => (Interval::closed(-1e8, 1e8), true),
        _ => return None,
    })
}

/// `text` without the UTF-8 byte-order mark spreadsheets put at its start.
pub fn without_bom(text: &str) -> &str {
    text.strip_prefix('\u{feff}').unwrap_or(text)
}

/// A CSV file's text split into its header and rows.
pub struct Csv<'a> {
    path: &'a Path,
    /// The header row as written.
    pub header: &'a str,
    /// 1-based line of the header row.
    pub header_line: usize,
    /// The column names.
    pub cols: Vec<&'a str>,
    /// Each data row: its 1-based line and its text.
    pub rows: Vec<(usize, &'a str)>,
}

impl<'a> Csv<'a> {
    /// Splits `text` (read from `path`); a leading UTF-8 byte-order mark, as
    /// spreadsheets write, is not part of the first column's name.
    pub fn parse(path: &'a Path, text: &'a str) -> Result<Csv<'a>> {
        let text = without_bom(text);
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.starts_with('#') && !l.trim().is_empty())
            .map(|(n, l)| (n + 1, l));
        let Some((header_line, header)) = lines.next() else {
            return Err(UsageError(format!("{}: no header row", path.display())).into());
        };
        Ok(Csv {
            path,
            header,
            header_line,
            cols: header.split(',').map(str::trim).collect(),
            rows: lines.collect(),
        })
    }

    /// The index of column `name`.
    pub fn col(&self, name: &str) -> Option<usize> {
        self.cols.iter().position(|c| *c == name)
    }

    /// The index of the first column named `canonical` or one of its [`SPELLINGS`].
    pub fn find(&self, canonical_name: &str) -> Option<usize> {
        self.cols.iter().position(|c| canonical(c) == canonical_name)
    }

    /// The indices of the geometry columns, or an error naming the header line.
    pub fn geometry(&self) -> Result<[usize; 4]> {
        match GEOMETRY.map(|c| self.find(c)) {
            [Some(a), Some(b), Some(c), Some(d)] => Ok([a, b, c, d]),
            _ => Err(UsageError(format!(
                "{}:{}: the header needs {} (or theta_i, phi_i, theta_o, phi_o; see README, Input formats)",
                self.path.display(),
                self.header_line,
                GEOMETRY.join(", ")
            ))
            .into()),
        }
    }

    /// The number in column `i` of the row at `line` split into `fields`, checked
    /// against the domain of the column's canonical name; errors name the file,
    /// line and column as the header spells it.
    pub fn number(&self, line: usize, fields: &[&str], i: usize) -> Result<f64> {
        let name = self.cols.get(i).copied().unwrap_or("");
        let cell = fields.get(i).copied().unwrap_or("");
        let bad = |what: String| UsageError(format!("{}:{line}: {name} is {what}", self.path.display()));
        let x: f64 = cell.parse().map_err(|_| bad(format!("{cell:?}, not a number")))?;
        match domain(canonical(name)) {
            Some((_, true)) if x.is_nan() => Ok(x),
            Some((d, _)) if !d.contains(x) => Err(bad(format!("{cell}, not a number in {d}")).into()),
            _ => Ok(x),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_byte_order_mark_does_not_hide_the_first_column() {
        let text = "\u{feff}theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,Y\n30,0,10,180,60\n";
        let csv = Csv::parse(Path::new("a.csv"), text).unwrap();
        assert_eq!(csv.geometry().unwrap(), [0, 1, 2, 3]);
        assert_eq!(csv.rows, [(2, "30,0,10,180,60")]);
    }

    #[test]
    fn angles_out_of_their_domain_are_refused_naming_file_line_and_column() {
        let text = "# c\ntheta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,brdf_Y_sr\n";
        let csv = Csv::parse(Path::new("a.csv"), text).unwrap();
        for (cell, col) in [("NaN", 0), ("inf", 1), ("-inf", 2), ("1e300", 3), ("-5", 0), ("95", 2)] {
            let mut f = vec!["30", "0", "10", "180", "0.1"];
            f[col] = cell;
            let e = csv.number(7, &f, col).unwrap_err().to_string();
            assert!(
                e.starts_with(&format!("a.csv:7: {} is {cell}, not a number in ", GEOMETRY[col])),
                "{e}"
            );
        }
        let f = ["30", "0", "10", "180", "NaN"];
        assert!(csv.number(7, &f, 4).unwrap().is_nan());
        let f = ["30", "0", "10", "180", "inf"];
        assert!(csv.number(7, &f, 4).is_err());
    }
}
