//! What a report is made of, read from a session directory: the manifest, the
//! measured rows, and the fits in `fit/` when there are any.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::brdf::models::{self, Model};
use crate::session::manifest::Manifest;
use crate::session::{MANIFEST, MEASUREMENTS};

/// One measured row, as a report uses it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// Sample orientation ψ, degrees.
    pub orientation: f64,
    /// Nominal incidence (read back), degrees.
    pub inc: f64,
    /// Signed viewing angle (read back), degrees.
    pub rcv: f64,
    /// f_r of Y, sr⁻¹.
    pub fr: f64,
    /// Relative standard uncertainty of β.
    pub u_rel: f64,
    /// Tristimulus values (Y = 100 for the perfect diffuser).
    pub xyz: [f64; 3],
    /// θi, φi, θo, φo in the sample frame, degrees.
    pub geometry: [f64; 4],
    /// The row carries a flag (saturated, dark stale, …).
    pub flagged: bool,
    /// Angle between the view and the mirror direction, degrees.
    pub aspecular: f64,
    /// CIELAB L*, a*, b* (NaN where the row has none).
    pub lab: [f64; 3],
}

/// One fitted model, from `fit/summary.toml`.
#[derive(Clone)]
pub struct FitRecord {
    /// The model.
    pub model: &'static dyn Model,
    /// `joint`, or `ψ 0°` etc.
    pub group: String,
    /// Parameters in the model's order.
    pub params: Vec<f64>,
    /// Their standard uncertainties (NaN where the summary has none).
    pub u: Vec<f64>,
    /// The source each uncertainty mostly comes from.
    pub u_dominant: Vec<String>,
    /// Parameters the data cannot identify.
    pub unidentified: Vec<String>,
    /// Parameters at a bound of their range.
    pub pinned: Vec<String>,
    /// The objective.
    pub log: f64,
    /// Ngan's cosine-weighted RMS.
    pub rms_cos: f64,
    /// Cube-root RMS.
    pub rms_cbrt: f64,
    /// Largest error.
    pub max_err: f64,
    /// Mean ΔE00, if computed.
    pub de00: Option<f64>,
    /// Fitted in X, Y and Z (per-channel albedos) rather than Y alone.
    pub xyz: bool,
    /// Directional albedo at each measured incidence: (θi in degrees, albedo).
    pub albedo: Vec<(f64, f64)>,
}

/// What a simulated session measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Simulated {
    /// The simulator's sample model (`silk-crepe-de-chine`, `silk-ward`, …).
    pub sample: String,
    /// Whether the sample is a woven fabric of the cloth model rather than a fitted model.
    pub fabric: bool,
    /// When the sample is itself the fitted `silk-ward`: its parameters in Y
    /// (ρd the Y-weighted mean of its spectrum), in the model's order.
    pub truth: Option<Vec<f64>>,
}

/// Best cost per generation of one fit, from `fit/convergence.csv`.
#[derive(Debug, Clone, Default)]
pub struct Convergence {
    /// `joint`, or `ψ 0°` etc.
    pub group: String,
    /// Model name.
    pub model: String,
    /// Best cost of each generation.
    pub best: Vec<f64>,
    /// The final polish's cost at its start and after each accepted step (empty in
    /// files written before it was recorded).
    pub polish: Vec<f64>,
}

/// A session as the report sees it.
pub struct SessionData {
    /// The directory.
    pub dir: PathBuf,
    /// Its manifest.
    pub manifest: Manifest,
    /// The `# key: value` header of measurements.csv.
    pub meta: Vec<(String, String)>,
    /// Every measured row.
    pub points: Vec<Point>,
    /// Each row's spectral radiance factor β(λ), in the order of `points`
    /// (empty where the row has none).
    pub spectra: Vec<Vec<f64>>,
    /// The wavelengths of the spectra, nm.
    pub wavelengths: Vec<f64>,
    /// Every fit (empty when the session has not been fitted).
    pub fits: Vec<FitRecord>,
    /// Convergence of every fit.
    pub convergence: Vec<Convergence>,
    /// Flags seen, with how many rows carry each.
    pub flags: FlagCounts,
    /// An adaptive sweep's record (`adaptive.csv`), when the session has one.
    pub adaptive: Option<crate::session::adaptive::Record>,
}

impl SessionData {
    /// Reads the session in `dir`; missing fits are not an error.
    pub fn load(dir: &Path) -> Result<SessionData> {
        let manifest = Manifest::load(&dir.join(MANIFEST))?;
        let path = dir.join(MEASUREMENTS);
        if !path.exists() {
            return Err(crate::session::SessionError::Missing { path }.into());
        }
        let text = crate::session::read_text(&path)?;
        // A line without its end is a row a killed run was writing, not a
        // measured point (a resume cuts it).
        let whole = text.rfind('\n').map_or("", |i| &text[..=i]);
        // The session reader checks the format and version; the report reads the rest.
        let (meta, _) = crate::session::measurements::parse_keys(&path, whole)?;
        let Rows {
            points,
            flags,
            spectra,
            wavelengths,
        } = read_points(&path, whole)?;
        let fits = read_fits(&dir.join("fit/summary.toml"))?;
        let convergence = read_convergence(&dir.join("fit/convergence.csv"))?;
        let record = dir.join(crate::session::adaptive::FILE);
        let adaptive = if record.exists() {
            Some(crate::session::adaptive::read(&record)?)
        } else {
            None
        };
        Ok(SessionData {
            dir: dir.to_path_buf(),
            manifest,
            meta,
            points,
            spectra,
            wavelengths,
            fits,
            convergence,
            flags,
            adaptive,
        })
    }

    /// The orientations measured, ascending.
    pub fn orientations(&self) -> Vec<f64> {
        distinct(self.points.iter().map(|p| p.orientation))
    }

    /// The incidences measured (to 1°), ascending.
    pub fn incidences(&self) -> Vec<f64> {
        distinct(self.points.iter().map(|p| p.inc.round()))
    }

    /// The simulator's sample, when any run of the session was simulated.
    pub fn simulated(&self) -> Option<Simulated> {
        let table = self.manifest.runs.iter().find_map(|r| r.sim.clone())?;
        let sim: crate::sim::config::SimConfig = toml::Value::Table(table).try_into().ok()?;
        let s = &sim.sample;
        let truth = (!s.model.is_fabric()).then(|| {
            let c = crate::session::measurements::colorimetry(&self.meta).unwrap_or_default();
            let channels: Vec<f64> = (0..41)
                .map(|i| crate::sim::optics::interpolate(&s.rho_d, 380.0 + 10.0 * f64::from(i)))
                .collect();
            let rho_d = crate::color::Weights::new(c).xyz(&channels).y / 100.0;
            let mut p = vec![rho_d, s.k, s.c_r, s.w_r, s.rho_s, s.alpha_x, s.alpha_y, s.phi0_deg];
            if let Ok(m) = models::model("silk-ward") {
                crate::fit::canonical(m, &mut p);
            }
            p
        });
        Some(Simulated {
            sample: s.model.name().to_string(),
            fabric: s.model.is_fabric(),
            truth,
        })
    }

    /// What the page calls the data: `measured`, or `simulated` when a simulator made them.
    pub fn word(&self) -> &'static str {
        if self.manifest.runs.iter().any(|r| r.sim.is_some()) {
            "simulated"
        } else {
            "measured"
        }
    }

    /// Half-width of the cone about the source the plan kept the detector out of, degrees.
    pub fn occlusion(&self) -> f64 {
        let g = &self.manifest.config.geometry;
        g.occlusion_min_deg + g.occlusion_margin_deg
    }

    /// The largest θi or θo of any row, degrees (90 without rows).
    pub fn max_theta(&self) -> f64 {
        let m = self
            .points
            .iter()
            .flat_map(|p| [p.geometry[0], p.geometry[2]])
            .filter(|t| t.is_finite())
            .fold(f64::NEG_INFINITY, f64::max);
        if m.is_finite() { m.min(90.0) } else { 90.0 }
    }

    /// The joint fits, best first.
    pub fn joint(&self) -> Vec<&FitRecord> {
        let mut v: Vec<&FitRecord> = self.fits.iter().filter(|f| f.group == "joint").collect();
        v.sort_by(|a, b| crate::fit::ga::order(a.log, b.log));
        v
    }
}

fn distinct(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    v.dedup();
    v
}

/// Each flag seen, with how many rows carry it.
pub type FlagCounts = Vec<(String, usize)>;

/// The rows of measurements.csv as the report reads them.
struct Rows {
    points: Vec<Point>,
    flags: FlagCounts,
    spectra: Vec<Vec<f64>>,
    wavelengths: Vec<f64>,
}

fn read_points(path: &Path, text: &str) -> Result<Rows> {
    let mut r = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    let headers = r.headers()?.clone();
    let col = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .with_context(|| format!("{}: no column {name}", path.display()))
    };
    let cols = [
        col("orientation_deg")?,
        col("pos_inc_deg")?,
        col("pos_rcv_deg")?,
        col("brdf_Y_sr")?,
        col("u_beta_rel")?,
        col("X")?,
        col("Y")?,
        col("Z")?,
        col("theta_i_deg")?,
        col("phi_i_deg")?,
        col("theta_o_deg")?,
        col("phi_o_deg")?,
    ];
    let flag_col = col("flags")?;
    // Optional columns: older or foreign files may lack them.
    let optional = |name: &str| headers.iter().position(|h| h == name);
    let extra = [optional("aspecular_deg"), optional("L"), optional("a"), optional("b")];
    let bands: Vec<(usize, f64)> = headers
        .iter()
        .enumerate()
        .filter_map(|(i, h)| Some((i, h.strip_prefix("beta_")?.strip_suffix("nm")?.parse().ok()?)))
        .collect();
    let mut spectra = Vec::new();
    let mut points = Vec::new();
    let mut flags = FlagCounts::new();
    for rec in r.records() {
        // A damaged row is named by its line in the file.
        let rec = rec.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line());
            anyhow::anyhow!("{}:{line}: {e}", path.display())
        })?;
        let v: Vec<f64> = cols
            .iter()
            .map(|c| rec.get(*c).and_then(|s| s.parse().ok()).unwrap_or(f64::NAN))
            .collect();
        let row_flags = rec.get(flag_col).unwrap_or_default();
        let e: Vec<f64> = extra
            .iter()
            .map(|c| {
                c.and_then(|c| rec.get(c))
                    .and_then(|s| s.parse().ok())
                    .unwrap_or(f64::NAN)
            })
            .collect();
        spectra.push(
            bands
                .iter()
                .map(|(c, _)| rec.get(*c).and_then(|s| s.parse().ok()).unwrap_or(f64::NAN))
                .collect(),
        );
        points.push(Point {
            orientation: v[0],
            inc: v[1],
            rcv: v[2],
            fr: v[3],
            u_rel: v[4],
            xyz: [v[5], v[6], v[7]],
            geometry: [v[8], v[9], v[10], v[11]],
            flagged: !row_flags.trim().is_empty(),
            aspecular: e[0],
            lab: [e[1], e[2], e[3]],
        });
        for f in row_flags.split_whitespace() {
            match flags.iter_mut().find(|(n, _)| n == f) {
                Some(e) => e.1 += 1,
                None => flags.push((f.to_string(), 1)),
            }
        }
    }
    Ok(Rows {
        points,
        flags,
        spectra,
        wavelengths: bands.iter().map(|b| b.1).collect(),
    })
}

fn read_fits(path: &Path) -> Result<Vec<FitRecord>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text = crate::session::read_text(path)?;
    let t: toml::Table = toml::from_str(&text).with_context(|| format!("{}", path.display()))?;
    let mut out = Vec::new();
    for f in t.get("fits").and_then(|v| v.as_array()).into_iter().flatten() {
        let Some(model) = f
            .get("model")
            .and_then(|m| m.as_str())
            .and_then(|m| models::any_model(m).ok())
        else {
            continue;
        };
        let num = |k: &str| f.get(k).and_then(|v| v.as_float()).unwrap_or(f64::NAN);
        let per = |key: &str| -> Vec<f64> {
            let t = f.get(key).and_then(|p| p.as_table());
            model
                .params()
                .iter()
                .map(|q| {
                    t.and_then(|p| p.get(q.name))
                        .and_then(|v| v.as_float())
                        .unwrap_or(f64::NAN)
                })
                .collect()
        };
        let words = |key: &str| -> Vec<String> {
            f.get(key)
                .and_then(|v| v.as_array())
                .into_iter()
                .flatten()
                .filter_map(|v| v.as_str().map(str::to_string))
                .collect()
        };
        let dominant = f.get("u_dominant").and_then(|p| p.as_table());
        let u_dominant = model
            .params()
            .iter()
            .map(|q| {
                dominant
                    .and_then(|t| t.get(q.name))
                    .and_then(|v| v.as_str())
                    .unwrap_or("")
                    .to_string()
            })
            .collect();
        out.push(FitRecord {
            model,
            group: f.get("group").and_then(|g| g.as_str()).unwrap_or("joint").to_string(),
            params: per("params"),
            u: per("u"),
            u_dominant,
            unidentified: words("unidentified"),
            pinned: words("pinned"),
            log: num("log"),
            rms_cos: num("rms_cos"),
            rms_cbrt: num("rms_cbrt"),
            max_err: num("max_err"),
            de00: f.get("de00_mean").and_then(|v| v.as_float()),
            xyz: f.get("params_x").is_some(),
            albedo: {
                let mut a: Vec<(f64, f64)> = f
                    .get("albedo")
                    .and_then(|t| t.as_table())
                    .into_iter()
                    .flatten()
                    .filter_map(|(k, v)| Some((k.parse().ok()?, v.as_float()?)))
                    .collect();
                a.sort_by(|x, y| x.0.total_cmp(&y.0));
                a
            },
        });
    }
    Ok(out)
}

fn read_convergence(path: &Path) -> Result<Vec<Convergence>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let mut r = csv::Reader::from_path(path).with_context(|| format!("{}", path.display()))?;
    let mut out: Vec<Convergence> = Vec::new();
    for rec in r.records() {
        let rec = rec?;
        let (group, model) = (rec.get(0).unwrap_or_default(), rec.get(1).unwrap_or_default());
        let best: f64 = rec.get(3).and_then(|s| s.parse().ok()).unwrap_or(f64::NAN);
        let polish = rec.get(6) == Some("polish");
        let c = match out.iter_mut().position(|c| c.group == group && c.model == model) {
            Some(i) => &mut out[i],
            None => {
                out.push(Convergence {
                    group: group.to_string(),
                    model: model.to_string(),
                    ..Convergence::default()
                });
                let last = out.len() - 1;
                &mut out[last]
            }
        };
        if polish {
            c.polish.push(best);
        } else {
            c.best.push(best);
        }
    }
    Ok(out)
}
