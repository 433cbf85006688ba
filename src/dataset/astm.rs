//! ASTM E1392-style tables of angle-resolved scatter.
//!
//! E1392 (Standard Practice for Angle Resolved Optical Scatter Measurements on
//! Specular or Diffuse Surfaces) reports, per measured direction, the incidence
//! angle θi, the scatter angles θs (from the sample normal) and φs, the BRDF in
//! sr⁻¹ and often the cosine-corrected BRDF (CC-BRDF = BRDF · cos θs), with the
//! wavelength, the sample and the instrument in a header. The table read here is
//! that shape as CSV:
//!
//! - `#` lines first: free text, and `# key: value` lines, of which `wavelength`
//!   names the channel;
//! - a column row, then one row per direction, comma-separated, angles in
//!   degrees. Columns, by name in any case (others, such as `u_rel`, are ignored):
//!   `theta_i_deg` (or `theta_i`, …), optionally `phi_i_deg` (default 180°: the
//!   source in the −x half-plane, so the specular direction is θs = θi, φs = 0°,
//!   as in E1392's figures and in a gonio session), `theta_s_deg` (or `theta_s`),
//!   optionally `phi_s_deg` (or `phi_s`; default 0°), `brdf_sr` (or `brdf`,
//!   `f_r`) or else `cc_brdf_sr` (or `cc_brdf`, `CC-BRDF`), divided by cos θs;
//!   optionally `orientation_deg`.
//!   A negative θs is the direction |θs| at φs + 180°, so a table of signed
//!   in-plane scatter angles needs no φs column.
//!
//! `gonio export --format astm` writes this shape (`astm-e1392.csv`), in a
//! session's sample frame; reading it back gives the session's rows.

use std::path::Path;

use anyhow::{Result, bail};

use super::{Input, Source, UsageError, table};
use crate::fit::{Dataset, Row};
use crate::session::measurements::header_meta;

/// Whether `text` is an E1392-style table: a `#` line names E1392, or the column
/// row has a scatter-angle column.
pub fn is_astm(text: &str) -> bool {
    let text = table::without_bom(text);
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    lines
        .clone()
        .take_while(|l| l.starts_with('#'))
        .any(|l| l.contains("E1392"))
        || lines
            .find(|l| !l.starts_with('#'))
            .is_some_and(|h| h.split(',').any(|c| table::canonical(c.trim()) == "theta_s_deg"))
}

/// Reads the table in `text` (from `path`); samples beyond `max_theta` are left out.
pub fn parse(path: &Path, text: &str, max_theta: f64) -> Result<Input> {
    let text = table::without_bom(text);
    let csv = table::Csv::parse(path, text)?;
    let need = |canonical: &str, what: &str| {
        csv.find(canonical).ok_or_else(|| {
            UsageError(format!(
                "{}:{}: an E1392 table needs {what}",
                path.display(),
                csv.header_line
            ))
        })
    };
    let ti = need("theta_i_deg", "theta_i_deg")?;
    let ts = need("theta_s_deg", "theta_s_deg")?;
    let (pi, ps) = (csv.find("phi_i_deg"), csv.find("phi_s_deg"));
    let orient = csv.col("orientation_deg");
    let (value, cosine) = match (csv.find("brdf_sr").or(csv.find("brdf_Y_sr")), csv.find("cc_brdf_sr")) {
        (Some(i), _) => (i, false),
        (None, Some(i)) => (i, true),
        _ => bail!(UsageError(format!(
            "{}:{}: an E1392 table needs brdf_sr (or brdf) or cc_brdf_sr",
            path.display(),
            csv.header_line
        ))),
    };
    let mut rows = Vec::new();
    for &(n, line) in &csv.rows {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |i: usize| csv.number(n, &f, i);
        let opt = |i: Option<usize>, default: f64| i.map_or(Ok(default), num);
        let (theta_s, phi_s) = (num(ts)?, opt(ps, 0.0)?);
        let (theta_s, phi_s) = if theta_s < 0.0 {
            (-theta_s, phi_s + 180.0)
        } else {
            (theta_s, phi_s)
        };
        let v = num(value)?;
        let fr = if !cosine {
            v
        } else if theta_s.to_radians().cos() > 1e-6 {
            v / theta_s.to_radians().cos()
        } else {
            // At the horizon a cosine-corrected value has no f_r: left out as invalid.
            f64::NAN
        };
        rows.push(Row {
            geometry: [num(ti)?, opt(pi, 180.0)?, theta_s, phi_s],
            fr,
            orientation: opt(orient, 0.0)?,
            xyz: None,
        });
    }
    let meta = header_meta(text);
    let wavelength = meta.iter().find(|(k, _)| k == "wavelength").map(|(_, v)| v.clone());
    let n = rows.len();
    Ok(Input {
        data: Dataset::from_rows(rows, max_theta),
        source: Source {
            path: path.display().to_string(),
            format: "ASTM E1392-style table".into(),
            channel: wavelength.unwrap_or_else(|| "as given (the header names no wavelength)".into()),
            units: if cosine {
                "f_r = CC-BRDF / cos θs, sr⁻¹: cosine factor removed".into()
            } else {
                "f_r (the BRDF column), sr⁻¹, no cosine factor".into()
            },
            rows: n,
            weights: None,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_signed_scatter_angle_and_a_cosine_corrected_value_give_the_direction_and_f_r() {
        let text = "# Angle-resolved scatter, after ASTM E1392\ntheta_i,theta_s,CC-BRDF\n30,-20,0.5\n30,60,0.25\n";
        let input = parse(Path::new("t.csv"), text, 80.0).unwrap();
        assert!(is_astm(text));
        let s = &input.data.samples;
        assert_eq!(s.len(), 2);
        let (t, p) = s[0].v.to_polar_deg();
        assert!((t - 20.0).abs() < 1e-9 && (p - 180.0).abs() < 1e-9, "{t} {p}");
        assert!((s[0].y - 0.5 / 20f64.to_radians().cos()).abs() < 1e-12);
        assert!((s[1].y - 0.5).abs() < 1e-12);
        assert!(input.source.units.contains("cosine factor removed"));
    }

    #[test]
    fn a_table_without_a_value_column_is_refused_at_its_header_line() {
        let text = "# E1392\n\ntheta_i_deg,theta_s_deg,u_rel\n30,10,0.01\n";
        let e = parse(Path::new("t.csv"), text, 80.0).unwrap_err().to_string();
        assert!(e.starts_with("t.csv:3: an E1392 table needs brdf_sr"), "{e}");
    }
}
