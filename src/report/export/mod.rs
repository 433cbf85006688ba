//! `gonio export`: a session's fits and measurements in other tools' formats.
//!
//! - `toml`, `json`: every fitted model's parameters and metrics;
//! - `merl`: one fit tabulated in the MERL binary format ([`merl`]), averaged
//!   over the half-vector azimuth (MERL is isotropic), coloured with the
//!   sample's mean chromaticity;
//! - `explorer`: one fit as a BRDF Explorer `.brdf` file ([`explorer`]);
//! - `astm`: the measured data as an ASTM E1392-style table.

pub mod explorer;
pub mod merl;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Result, anyhow, bail};
use serde::Serialize;

use super::data::{FitRecord, SessionData};
use crate::error::UsageError;

/// The formats, by name.
pub const FORMATS: &[&str] = &["toml", "json", "merl", "explorer", "astm"];

#[derive(Serialize)]
struct ParamsOut {
    model: String,
    group: String,
    params: std::collections::BTreeMap<String, f64>,
    log: f64,
    rms_cos: f64,
    rms_cbrt: f64,
    max_err: f64,
}

fn params_of(data: &SessionData) -> Vec<ParamsOut> {
    data.fits
        .iter()
        .map(|f| ParamsOut {
            model: f.model.name().into(),
            group: f.group.clone(),
            params: f
                .model
                .params()
                .iter()
                .zip(&f.params)
                .map(|(q, v)| (q.name.to_string(), *v))
                .collect(),
            log: f.log,
            rms_cos: f.rms_cos,
            rms_cbrt: f.rms_cbrt,
            max_err: f.max_err,
        })
        .collect()
}

/// Whether the user's `asked` names fit group `group`: as the summary writes it
/// (`ψ 0°`), as the report's file names do (`psi0`), in any case and spacing.
pub fn same_group(group: &str, asked: &str) -> bool {
    let key = |g: &str| super::slug(&g.to_lowercase().replace("ψ", "psi"));
    key(group) == key(asked)
}

/// The fit to export: `model` in `group`, or the best of `group`.
fn pick<'a>(data: &'a SessionData, model: Option<&str>, group: &str) -> Result<&'a FitRecord> {
    let mut in_group: Vec<&FitRecord> = data.fits.iter().filter(|f| same_group(&f.group, group)).collect();
    in_group.sort_by(|a, b| crate::fit::ga::order(a.log, b.log));
    let found = match model {
        Some(m) => in_group.into_iter().find(|f| f.model.name().eq_ignore_ascii_case(m)),
        None => in_group.into_iter().next(),
    };
    found.ok_or_else(|| {
        let have: Vec<String> = data
            .fits
            .iter()
            .map(|f| format!("{} ({})", f.model.name(), f.group))
            .collect();
        anyhow!(UsageError(format!(
            "no fit of {} in group {group:?}; the session has: {}",
            model.unwrap_or("any model"),
            if have.is_empty() {
                "no fits (run gonio fit first)".into()
            } else {
                have.join(", ")
            }
        )))
    })
}

/// Linear sRGB of the sample's mean colour, scaled so its luminance is 1: the MERL
/// channels are these times the luminance f_r.
pub fn rgb_factors(data: &SessionData, white: [f64; 3]) -> [f64; 3] {
    let (xr, zr) = super::render::chromaticity(&data.points, white);
    super::render::linear_srgb([xr, 1.0, zr]).map(|c| c.max(0.0))
}

/// MERL value of a fit at half/difference angles: the mean over eight half-vector
/// azimuths; −1 (MERL's "undefined") where any of them puts the source or the
/// detector beyond `max_theta_deg` from the normal, outside what was measured.
pub fn merl_value(f: &FitRecord, th: f64, td: f64, pd: f64, max_theta_deg: f64) -> f64 {
    let n = 8;
    let mut sum = 0.0;
    let min_cos = max_theta_deg.to_radians().cos().max(0.0);
    for a in 0..n {
        let ph = 2.0 * std::f64::consts::PI * f64::from(a) / f64::from(n);
        let (l, v) = merl::directions(th, ph, td, pd);
        if l.z <= 0.0 || v.z <= 0.0 || l.z < min_cos || v.z < min_cos {
            return -1.0;
        }
        sum += f.model.eval(&f.params, l, v);
    }
    sum / f64::from(n)
}

/// Writes `format` for the session in `session` into `out` (default `session/export`); returns the file.
pub fn write(
    session: &Path,
    format: &str,
    model: Option<&str>,
    group: Option<&str>,
    out: Option<&Path>,
) -> Result<PathBuf> {
    // Choices are read in any case (`JSON`), as `--channel` and `--mode` are.
    let format = format.to_ascii_lowercase();
    let format = format.as_str();
    if !FORMATS.contains(&format) {
        bail!(UsageError(format!(
            "unknown export format {format:?}; the formats are: {}",
            FORMATS.join(", ")
        )));
    }
    // Only merl and explorer export one fit; elsewhere a choice of fit would be silently ignored.
    if matches!(format, "toml" | "json" | "astm") && (model.is_some() || group.is_some()) {
        bail!(UsageError(format!(
            "--model and --group choose the fit for merl and explorer; {format} exports {}",
            if format == "astm" {
                "the measurements"
            } else {
                "every fit"
            }
        )));
    }
    let group = group.unwrap_or("joint");
    let data = SessionData::load(session)?;
    // An empty table would look like a session whose every fit failed.
    if matches!(format, "toml" | "json") && data.fits.is_empty() {
        bail!(UsageError(format!(
            "{} has no fits to export; run `gonio fit {}` first",
            session.display(),
            session.display()
        )));
    }
    let dir = out.map_or_else(|| session.join("export"), Path::to_path_buf);
    std::fs::create_dir_all(&dir)
        .map_err(|e| UsageError(format!("cannot create the output directory {}: {e}", dir.display())))?;
    let save = |name: &str, bytes: &[u8]| -> Result<PathBuf> {
        let p = dir.join(name);
        std::fs::write(&p, bytes).map_err(crate::session::io_err(&p))?;
        Ok(p)
    };
    match format {
        "toml" => {
            let mut t = toml::Table::new();
            t.insert("fits".into(), toml::Value::try_from(params_of(&data))?);
            save("params.toml", toml::to_string(&t)?.as_bytes())
        }
        "json" => save(
            "params.json",
            serde_json::to_string_pretty(&params_of(&data))?.as_bytes(),
        ),
        "merl" => {
            let f = pick(&data, model.or(Some("silk-ward")), group)?;
            let k = rgb_factors(&data, super::white(&data));
            let max_theta = data.max_theta();
            let table = merl::Table::from_fn(|th, td, pd| {
                let v = merl_value(f, th, td, pd, max_theta);
                if v < 0.0 { [-1.0; 3] } else { k.map(|c| c * v) }
            });
            let mut bytes = Vec::new();
            table.write(&mut bytes)?;
            let undefined = table.rgb[1].iter().filter(|v| **v < 0.0).count();
            save(
                &format!("{}.binary.txt", f.model.name()),
                merl_sidecar(&data, f, max_theta, undefined, table.rgb[1].len()).as_bytes(),
            )?;
            save(&format!("{}.binary", f.model.name()), &bytes)
        }
        "explorer" => {
            let f = pick(&data, model.or(Some("silk-ward")), group)?;
            let text = explorer::brdf_file(f.model, &f.params).ok_or_else(|| {
                anyhow!(UsageError(format!(
                    "no BRDF Explorer shader for {}; the models with one are: {}",
                    f.model.name(),
                    explorer::MODELS.join(", ")
                )))
            })?;
            save(&format!("{}.brdf", f.model.name()), text.as_bytes())
        }
        _ => save("astm-e1392.csv", astm(&data).as_bytes()),
    }
}

/// What a MERL export holds and how it was made, for the text file beside it
/// (the binary format has no room for it).
fn merl_sidecar(data: &SessionData, f: &FitRecord, max_theta: f64, undefined: usize, cells: usize) -> String {
    let out_of_plane = data
        .points
        .iter()
        .filter(|p| {
            let d = (p.geometry[3] - p.geometry[1]).rem_euclid(180.0);
            d.min(180.0 - d) > 1.0
        })
        .count();
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}.binary: MERL BRDF table (Matusik et al. 2003), 90 x 90 x 180 cells of",
        f.model.name()
    );
    let _ = writeln!(
        s,
        "float64 red, green, blue over theta_h, theta_d, phi_d; divided by 1/1500, 1.15/1500, 1.66/1500."
    );
    let _ = writeln!(s);
    let _ = writeln!(s, "model: {} ({} fit)", f.model.name(), f.group);
    for (q, v) in f.model.params().iter().zip(&f.params) {
        let _ = writeln!(s, "  {} = {v}", q.name);
    }
    let _ = writeln!(
        s,
        "session: {} ({} data, {} points)",
        data.dir.display(),
        data.word(),
        data.points.len()
    );
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "How it was made: each cell is the fitted model, not the data: its f_r averaged over"
    );
    let _ = writeln!(
        s,
        "eight half-vector azimuths (MERL is isotropic; the fit need not be), in the sample's"
    );
    let _ = writeln!(
        s,
        "mean colour. The data span theta_i and theta_o up to {max_theta:.1} deg; cells needing a"
    );
    let _ = writeln!(s, "direction beyond that are -1 (undefined): {undefined} of {cells}.");
    if out_of_plane == 0 {
        let _ = writeln!(
            s,
            "Every point was measured in the plane of incidence, so every cell off that plane"
        );
        let _ = writeln!(s, "is the model's extrapolation from in-plane data, not a measurement.");
    } else {
        let _ = writeln!(
            s,
            "{out_of_plane} of the points lie out of the plane of incidence; cells far from every"
        );
        let _ = writeln!(s, "measured geometry are the model's extrapolation, not a measurement.");
    }
    s
}

/// The measured data as an ASTM E1392-style table: incidence and scatter angles in the
/// sample frame, BRDF and cosine-corrected BRDF of the CIE Y channel, and uncertainty.
fn astm(data: &SessionData) -> String {
    let m = &data.manifest;
    let meta = |k: &str| {
        data.meta
            .iter()
            .find(|(n, _)| n == k)
            .map_or("", |(_, v)| v.as_str())
            .to_string()
    };
    let mut s = String::new();
    let _ = writeln!(s, "# Angle-resolved scatter, after ASTM E1392");
    let _ = writeln!(s, "# sample: {}", meta("sample"));
    let _ = writeln!(s, "# instrument: {}", m.instrument);
    let _ = writeln!(s, "# measured: {}", meta("start_time"));
    let _ = writeln!(s, "# wavelength: CIE Y channel, {}", meta("colorimetry"));
    let _ = writeln!(s, "# reference: {}", meta("white_standard"));
    let _ = writeln!(
        s,
        "# angles in degrees, sample frame; BRDF in 1/sr; CC-BRDF = BRDF cos(theta_s)"
    );
    s.push_str("orientation_deg,theta_i_deg,phi_i_deg,theta_s_deg,phi_s_deg,brdf_sr,cc_brdf_sr,u_rel\n");
    for p in &data.points {
        let [ti, pi, ts, ps] = p.geometry;
        let _ = writeln!(
            s,
            "{:.1},{ti:.4},{pi:.4},{ts:.4},{ps:.4},{:.6e},{:.6e},{:.4}",
            p.orientation,
            p.fr,
            p.fr * ts.to_radians().cos(),
            p.u_rel
        );
    }
    s
}
