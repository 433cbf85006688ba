//! ALTA text data (`.dat`): the sample files of the ALTA BRDF library.
//!
//! A header of `#` lines, then one sample per line, whitespace-separated: the
//! input coordinates, then the values. The header lines read are `#DIM n m` (n
//! coordinates, m values), `#PARAM_IN NAME` (what the coordinates are),
//! `#PARAM_OUT NAME` (what the values are; optional), `#VS k` (k = 1: one, 2:
//! two confidence-interval columns after the first value, skipped), `#SAMPLE`
//! and `#WAVELENGTH`/`#LAMBDA` (nm) for the report; others (`#ORIGIN`, `#URL`,
//! …) are ignored, and `#FORMAT binary` (ALTA's binary data) is refused.
//!
//! # Coordinates
//!
//! As ALTA's `params::to_cartesian` converts them (belcour/alta,
//! `sources/core/params.cpp`, with the conventions of `sources/core/params.h`:
//! normal +z, tangent +x, angles in radians, and the CARTESIAN form packing the
//! view vector V before the light vector L):
//!
//! - `ISOTROPIC_TL_TV_PROJ_DPHI` [θl, x, y]: L = (sin θl, 0, cos θl); V at θv =
//!   √(x² + y²) towards (x, y): V = (x/θv · sin θv, y/θv · sin θv, cos θv), so
//!   x = θv cos Δφ, y = θv sin Δφ with Δφ = φv − φl;
//! - `ISOTROPIC_TV_PROJ_DPHI` [x, y]: the same with L the normal;
//! - `SPHERICAL_TL_PL_TV_PV` [θl, φl, θv, φv]: both directions in spherical coordinates;
//! - `ISOTROPIC_TV_TL_DPHI` [θv, θl, Δφ]: V at φ = 0, L at φ = Δφ;
//! - `ISOTROPIC_TV_TL` [θv, θl]: ALTA lists it without a conversion; read as
//!   `ISOTROPIC_TV_TL_DPHI` with Δφ = 0, so in the plane of incidence, a
//!   negative angle lying across the normal;
//! - `RUSIN_TH_PH_TD_PD` [θh, φh, θd, φd], `RUSIN_TH_TD_PD` [θh, θd, φd] (φh = 0),
//!   `RUSIN_TH_TD` [θh, θd] (φh = 0, φd = π/2, as ALTA sets it): Rusinkiewicz's
//!   half and difference angles; V is the difference vector turned by θh about y
//!   then by φh about z, and L its mirror image about the half vector;
//! - `CARTESIAN` [Vx, Vy, Vz, Lx, Ly, Lz].
//!
//! A sample with either direction below the surface is left out as invalid.
//!
//! # Values
//!
//! `#DIM n 1` with `#PARAM_OUT INV_STERADIAN` is f_r in sr⁻¹;
//! `INV_STERADIAN_COSINE_FACTOR` is f_r · cos θv, divided here by cos θv (at
//! θv = 90° there is no f_r: left out as invalid). `#DIM n 3` is read with
//! `RGB_COLOR` (linear sRGB, converted to XYZ by the inverse of
//! [`crate::color::linear_srgb`], so Y is f_r and `--channel XYZ` works) or
//! `XYZ_COLOR` (X, Y, Z in f_r units); any other value dimension or output is refused.
//!
//! A file without `#PARAM_OUT` (as `retro-gray-tape.dat`) does not say whether its
//! values carry the cosine factor. The reader decides from the data, at the
//! horizon: a value weighted by cos θv falls to zero there, an f_r does not. For
//! each incidence with samples at θv ≥ 89.5° and at 80°–88°, it takes the ratio of
//! their mean values; if the median ratio is below one half the values are taken
//! as f_r · cos θv (cos 84° is 0.10, so a BRDF flat near the horizon gives a
//! ratio near 0.05, widened by the detector's aperture to about 0.1; an f_r
//! continuous to the horizon gives about 1), otherwise as f_r. A file with no
//! samples at the horizon is read as f_r, and the summary says it was assumed.
//! The tape gives 0.11, 0.11 and 0.07 at 15°, 30° and 60°: cosine-weighted, as its
//! sibling measurement from the same instrument declares.
//!
//! Which side is specular needs no rule: ALTA's convention puts L at φ = 0 and V
//! at the azimuth of (x, y), and the tape's data agree — the sharp peak (3° wide)
//! lies at x = +θl, y = 0, on the source, and the broad lobe around x = −θl, the
//! mirror direction (see [`super::features`], and the test that fits the tape).

use std::path::Path;

use anyhow::Result;

use super::{Input, Source, UsageError, at_line, read_input};
use crate::color::srgb_to_xyz;
use crate::fit::{Dataset, Row};
use crate::units::Vec3;

/// The input parametrisations read, with their ALTA names and dimensions.
const PARAMS: [(&str, usize); 9] = [
    ("ISOTROPIC_TL_TV_PROJ_DPHI", 3),
    ("ISOTROPIC_TV_PROJ_DPHI", 2),
    ("SPHERICAL_TL_PL_TV_PV", 4),
    ("ISOTROPIC_TV_TL_DPHI", 3),
    ("ISOTROPIC_TV_TL", 2),
    ("RUSIN_TH_PH_TD_PD", 4),
    ("RUSIN_TH_TD_PD", 3),
    ("RUSIN_TH_TD", 2),
    ("CARTESIAN", 6),
];

/// What the values are.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Output {
    /// f_r, sr⁻¹.
    InvSteradian,
    /// f_r · cos θv, sr⁻¹.
    CosineFactor,
    /// Linear sRGB f_r.
    Rgb,
    /// X, Y, Z f_r.
    Xyz,
}

impl Output {
    fn parse(name: &str) -> Option<Output> {
        Some(match name {
            "INV_STERADIAN" => Output::InvSteradian,
            "INV_STERADIAN_COSINE_FACTOR" => Output::CosineFactor,
            "RGB_COLOR" => Output::Rgb,
            "XYZ_COLOR" => Output::Xyz,
            _ => return None,
        })
    }

    fn dim(self) -> usize {
        match self {
            Output::InvSteradian | Output::CosineFactor => 1,
            Output::Rgb | Output::Xyz => 3,
        }
    }
}

/// (L, V) of the coordinates `c` of parametrisation `param` (one of [`PARAMS`]).
fn directions(param: &str, c: &[f64]) -> (Vec3, Vec3) {
    let spherical = |t: f64, p: f64| Vec3::new(p.cos() * t.sin(), p.sin() * t.sin(), t.cos());
    let projected = |x: f64, y: f64| {
        let t = x.hypot(y);
        if t > 0.0 {
            Vec3::new(x / t * t.sin(), y / t * t.sin(), t.cos())
        } else {
            Vec3::new(0.0, 0.0, 1.0)
        }
    };
    let half = |th: f64, ph: f64, td: f64, pd: f64| {
        let (v, l) = super::merl::directions(th, ph, td, pd);
        (l, v)
    };
    match param {
        "ISOTROPIC_TL_TV_PROJ_DPHI" => (spherical(c[0], 0.0), projected(c[1], c[2])),
        "ISOTROPIC_TV_PROJ_DPHI" => (Vec3::new(0.0, 0.0, 1.0), projected(c[0], c[1])),
        "SPHERICAL_TL_PL_TV_PV" => (spherical(c[0], c[1]), spherical(c[2], c[3])),
        "ISOTROPIC_TV_TL_DPHI" => (spherical(c[1], c[2]), spherical(c[0], 0.0)),
        "ISOTROPIC_TV_TL" => (spherical(c[1], 0.0), spherical(c[0], 0.0)),
        "RUSIN_TH_PH_TD_PD" => half(c[0], c[1], c[2], c[3]),
        "RUSIN_TH_TD_PD" => half(c[0], 0.0, c[1], c[2]),
        "RUSIN_TH_TD" => half(c[0], 0.0, c[1], std::f64::consts::FRAC_PI_2),
        _ => (Vec3::new(c[3], c[4], c[5]), Vec3::new(c[0], c[1], c[2])),
    }
}

/// One sample as read: light and view directions and the values.
struct Sample {
    l: Vec3,
    v: Vec3,
    values: Vec<f64>,
}

/// The header as far as it is read.
#[derive(Default)]
struct Header {
    /// n, m and the line of `#DIM`.
    dim: Option<(usize, usize, usize)>,
    /// The parametrisation's name and line.
    param_in: Option<(&'static str, usize)>,
    /// What the values are, if declared.
    param_out: Option<Output>,
    /// Confidence-interval columns after the first value.
    vs: usize,
    /// `#SAMPLE`.
    sample: Option<String>,
    /// `#WAVELENGTH` or `#LAMBDA`, nm.
    wavelength: Option<f64>,
}

impl Header {
    /// Reads header line `line` (number `n`) of `path` into the header.
    fn read(&mut self, path: &Path, n: usize, line: &str) -> Result<()> {
        let body = line.trim_start_matches('#').trim();
        let (key, rest) = body.split_once(char::is_whitespace).unwrap_or((body, ""));
        let rest = rest.trim();
        match key {
            "DIM" => {
                let dims: Vec<Option<usize>> = rest.split_whitespace().map(|t| t.parse().ok()).collect();
                match dims[..] {
                    [Some(a), Some(b)] if a > 0 && b > 0 => self.dim = Some((a, b, n)),
                    _ => {
                        return Err(at_line(
                            path,
                            n,
                            format!("#DIM {rest:?} is not two positive whole numbers n m"),
                        ));
                    }
                }
            }
            "PARAM_IN" => {
                let (name, _) = PARAMS.iter().find(|(p, _)| *p == rest).ok_or_else(|| {
                    let known: Vec<&str> = PARAMS.iter().map(|(p, _)| *p).collect();
                    at_line(
                        path,
                        n,
                        format!("#PARAM_IN {rest} is not one gonio reads; it reads {}", known.join(", ")),
                    )
                })?;
                self.param_in = Some((name, n));
            }
            "PARAM_OUT" => {
                self.param_out = Some(Output::parse(rest).ok_or_else(|| {
                    at_line(
                        path,
                        n,
                        format!(
                            "#PARAM_OUT {rest} is not one gonio reads; it reads INV_STERADIAN, \
                             INV_STERADIAN_COSINE_FACTOR, RGB_COLOR, XYZ_COLOR"
                        ),
                    )
                })?);
            }
            "VS" => {
                self.vs = match rest {
                    "0" => 0,
                    "1" => 1,
                    "2" => 2,
                    _ => return Err(at_line(path, n, format!("#VS {rest:?} is not 0, 1 or 2"))),
                }
            }
            "FORMAT" if rest.eq_ignore_ascii_case("binary") => {
                return Err(at_line(path, n, "ALTA binary data is not read; only ALTA text data"));
            }
            "SAMPLE" => self.sample = Some(rest.trim_matches('"').to_string()),
            "WAVELENGTH" | "LAMBDA" => self.wavelength = rest.split_whitespace().next().and_then(|t| t.parse().ok()),
            _ => {}
        }
        Ok(())
    }

    /// The parametrisation and the columns of a row, checked when the first row comes (line `n`).
    fn layout(&self, path: &Path, n: usize) -> Result<(&'static str, usize, usize)> {
        let Some((dx, dy, dim_line)) = self.dim else {
            return Err(at_line(
                path,
                n,
                "a data row before #DIM: ALTA text data declares #DIM n m first",
            ));
        };
        let Some((param, _)) = self.param_in else {
            return Err(at_line(
                path,
                n,
                "a data row before #PARAM_IN: gonio needs to know what the coordinates are",
            ));
        };
        let want = PARAMS.iter().find(|(p, _)| *p == param).map_or(0, |(_, d)| *d);
        if dx != want {
            return Err(at_line(
                path,
                dim_line,
                format!("#DIM {dx} {dy}: {param} has {want} coordinates, not {dx}"),
            ));
        }
        match (dy, self.param_out) {
            (1, None | Some(Output::InvSteradian | Output::CosineFactor)) | (3, Some(Output::Rgb | Output::Xyz)) => {}
            (3, _) => {
                return Err(at_line(
                    path,
                    dim_line,
                    format!("#DIM {dx} 3: three values per sample are read with #PARAM_OUT RGB_COLOR or XYZ_COLOR"),
                ));
            }
            (m, out) => {
                return Err(at_line(
                    path,
                    dim_line,
                    format!(
                        "#DIM {dx} {m}: gonio fits one value per sample (or RGB, XYZ), not {m}{}",
                        out.map_or(String::new(), |o| format!(" (#PARAM_OUT has {})", o.dim()))
                    ),
                ));
            }
        }
        Ok((param, dx, dy))
    }
}

/// Reads the ALTA text data file at `path`.
pub fn read(path: &Path, max_theta: f64) -> Result<Input> {
    let text = read_input(path)?;
    parse(path, &text, max_theta)
}

/// [`read`] on text already read from `path`.
pub fn parse(path: &Path, text: &str, max_theta: f64) -> Result<Input> {
    let mut header = Header::default();
    let mut layout = None;
    let mut samples = Vec::new();
    for (i, line) in super::table::without_bom(text).lines().enumerate() {
        let n = i + 1;
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        if line.starts_with('#') {
            header.read(path, n, line)?;
            continue;
        }
        let (param, dx, dy) = match layout {
            Some(l) => l,
            None => *layout.insert(header.layout(path, n)?),
        };
        let cols = dx + dy + header.vs;
        let tokens: Vec<&str> = line.split_whitespace().collect();
        if tokens.len() != cols {
            return Err(at_line(
                path,
                n,
                format!(
                    "{} numbers; #DIM {dx} {dy} with #VS {} needs {cols}",
                    tokens.len(),
                    header.vs
                ),
            ));
        }
        let mut x = Vec::with_capacity(cols);
        for (k, t) in tokens.iter().enumerate() {
            let v: f64 = t
                .parse()
                .map_err(|_| at_line(path, n, format!("column {} is {t:?}, not a number", k + 1)))?;
            // Coordinates must be finite; a value may be NaN (not measured), never infinite.
            if v.is_infinite() || (k < dx && v.is_nan()) {
                return Err(at_line(
                    path,
                    n,
                    format!("column {} is {t}, not a finite number", k + 1),
                ));
            }
            x.push(v);
        }
        let (l, v) = directions(param, &x[..dx]);
        samples.push(Sample {
            l,
            v,
            values: x[dx..dx + dy].to_vec(),
        });
    }
    let Some((param, dx, dy)) = layout else {
        let what = if header.dim.is_none() {
            "not ALTA text data: no #DIM line"
        } else {
            "no data rows after the header"
        };
        return Err(UsageError(format!("{}: {what}", path.display())).into());
    };
    let (output, inferred) = match header.param_out {
        Some(o) => (o, None),
        None => {
            let ratio = horizon_ratio(&samples);
            let o = if ratio.is_some_and(|r| r < 0.5) {
                Output::CosineFactor
            } else {
                Output::InvSteradian
            };
            (o, Some(ratio))
        }
    };
    let m = srgb_to_xyz();
    let rows: Vec<Row> = samples.iter().map(|s| row(s, output, &m)).collect();
    let n = rows.len();
    let mut data = Dataset::from_rows(rows, max_theta);
    if output == Output::Rgb {
        data.white = Some(m.map(|r| 100.0 * (r[0] + r[1] + r[2])));
    }
    let sample = header.sample.map_or(String::new(), |s| format!(", sample \"{s}\""));
    Ok(Input {
        data,
        source: Source {
            path: path.display().to_string(),
            format: format!("ALTA text data (#PARAM_IN {param}, #DIM {dx} {dy}){sample}"),
            channel: match (output, header.wavelength) {
                (Output::Rgb, _) => "Y from RGB (linear sRGB, D65)".into(),
                (Output::Xyz, _) => "Y (X, Y, Z as given)".into(),
                (_, Some(w)) => format!("{w} nm, monochrome"),
                (_, None) => "monochrome (the file names no wavelength)".into(),
            },
            units: units(output, inferred),
            rows: n,
            weights: None,
        },
    })
}

/// What the units line says, for the output read and, without `#PARAM_OUT`, the horizon ratio found.
fn units(output: Output, inferred: Option<Option<f64>>) -> String {
    let removed = "f_r = value / cos θv, sr⁻¹: cosine factor removed";
    let as_is = "f_r, sr⁻¹, no cosine factor";
    match (output, inferred) {
        (Output::CosineFactor, None) => format!("{removed} (#PARAM_OUT INV_STERADIAN_COSINE_FACTOR)"),
        (Output::CosineFactor, Some(r)) => format!(
            "{removed} (no #PARAM_OUT; at the horizon, θv ≥ 89.5°, the values are {:.2} of those at 80–88°, \
             as values weighted by cos θv are)",
            r.unwrap_or(f64::NAN)
        ),
        (_, Some(Some(r))) => format!(
            "{as_is} (no #PARAM_OUT; at the horizon, θv ≥ 89.5°, the values are {r:.2} of those at 80–88°, as an f_r's are)"
        ),
        (_, Some(None)) => format!("{as_is}, assumed (no #PARAM_OUT, and no samples at the horizon to tell)"),
        (Output::InvSteradian, None) => format!("{as_is} (#PARAM_OUT INV_STERADIAN)"),
        (Output::Rgb | Output::Xyz, None) => format!("{as_is} (per channel)"),
    }
}

/// The median over incidences of the mean value at θv ≥ 89.5° over the mean at
/// 80°–88° (None when no incidence has samples in both).
fn horizon_ratio(samples: &[Sample]) -> Option<f64> {
    let mut groups: std::collections::BTreeMap<i64, [(f64, usize); 2]> = Default::default();
    for s in samples {
        let theta_v = s.v.z.clamp(-1.0, 1.0).acos().to_degrees();
        let band = if theta_v >= 89.5 {
            0
        } else if (80.0..=88.0).contains(&theta_v) {
            1
        } else {
            continue;
        };
        let key = (s.l.z.clamp(-1.0, 1.0).acos().to_degrees() * 10.0).round() as i64;
        let g = groups.entry(key).or_default();
        if s.values[0].is_finite() {
            g[band].0 += s.values[0];
            g[band].1 += 1;
        }
    }
    let mut ratios: Vec<f64> = groups
        .values()
        .filter(|[h, n]| h.1 > 0 && n.1 > 0 && n.0 > 0.0)
        .map(|[h, n]| (h.0 / h.1 as f64) / (n.0 / n.1 as f64))
        .collect();
    ratios.sort_by(f64::total_cmp);
    (!ratios.is_empty()).then(|| ratios[ratios.len() / 2])
}

/// The row of one sample: its geometry in degrees and f_r (NaN, left out, when
/// either direction is below the surface or a cosine factor cannot be removed).
fn row(s: &Sample, output: Output, srgb_to_xyz: &[[f64; 3]; 3]) -> Row {
    let below = s.l.z < -1e-9 || s.v.z < -1e-9;
    let (ti, pi) = s.l.to_polar_deg();
    let (to, po) = s.v.to_polar_deg();
    let (fr, xyz) = match output {
        Output::InvSteradian => (s.values[0], None),
        Output::CosineFactor if s.v.z > 1e-6 => (s.values[0] / s.v.z, None),
        Output::CosineFactor => (f64::NAN, None),
        Output::Rgb => {
            let c = &s.values;
            let xyz = srgb_to_xyz.map(|r| r[0] * c[0] + r[1] * c[1] + r[2] * c[2]);
            (xyz[1], Some(xyz))
        }
        Output::Xyz => (s.values[1], Some([s.values[0], s.values[1], s.values[2]])),
    };
    Row {
        geometry: [ti, pi, to.min(90.0), po],
        fr: if below { f64::NAN } else { fr },
        orientation: 0.0,
        xyz,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_text(text: &str) -> Result<Input> {
        parse(Path::new("t.dat"), text, 90.0)
    }

    #[test]
    fn each_parametrisation_gives_alta_s_directions() {
        let d = std::f64::consts::PI / 180.0;
        // L at θ 30°, φ 0°; V at θ 40°, φ 180°: the plane of incidence, specular side.
        let (l, v) = (Vec3::from_polar_deg(30.0, 0.0), Vec3::from_polar_deg(40.0, 180.0));
        // The half vector, and V turned into its frame (by −φh about z, then −θh about y).
        let (th, ph) = l.plus(v).normalized().to_polar_deg();
        let r = v.rotate_z(-ph);
        let (s, c) = (-th * d).sin_cos();
        let (td, pd) = Vec3::new(c * r.x + s * r.z, r.y, -s * r.x + c * r.z).to_polar_deg();
        let cases: [(&str, Vec<f64>); 6] = [
            ("ISOTROPIC_TL_TV_PROJ_DPHI", vec![30.0 * d, -40.0 * d, 0.0]),
            ("SPHERICAL_TL_PL_TV_PV", vec![30.0 * d, 0.0, 40.0 * d, 180.0 * d]),
            ("ISOTROPIC_TV_TL_DPHI", vec![40.0 * d, 30.0 * d, 180.0 * d]),
            ("ISOTROPIC_TV_TL", vec![-40.0 * d, 30.0 * d]),
            ("RUSIN_TH_PH_TD_PD", vec![th * d, ph * d, td * d, pd * d]),
            ("CARTESIAN", vec![v.x, v.y, v.z, l.x, l.y, l.z]),
        ];
        for (param, c) in cases {
            let (gl, gv) = directions(param, &c);
            // TV_TL_DPHI puts V at φ 0 and L at Δφ: the same pair turned by 180° about the normal.
            let (gl, gv) = if param == "ISOTROPIC_TV_TL_DPHI" {
                (gl.rotate_z(180.0), gv.rotate_z(180.0))
            } else {
                (gl, gv)
            };
            for (a, b) in [(gl, l), (gv, v)] {
                assert!(a.plus(b.scale(-1.0)).norm() < 1e-9, "{param}: {a:?} vs {b:?}");
            }
        }
    }

    #[test]
    fn known_rows_are_read_with_their_geometry_and_f_r() {
        let text = "#DIM 3 1\n#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI\n#PARAM_OUT INV_STERADIAN_COSINE_FACTOR\n\
                    0.5235987755982988 -0.6981317007977318 0 0.25\n";
        let input = parse_text(text).unwrap();
        let s = input.data.samples[0];
        let (ti, pi) = s.l.to_polar_deg();
        let (to, po) = s.v.to_polar_deg();
        assert!((ti - 30.0).abs() < 1e-9 && pi.abs() < 1e-9);
        assert!((to - 40.0).abs() < 1e-9 && (po - 180.0).abs() < 1e-9);
        assert!((s.y - 0.25 / 40f64.to_radians().cos()).abs() < 1e-12);
        assert!(input.source.units.contains("cosine factor removed"));
    }

    #[test]
    fn rgb_values_become_xyz_with_y_the_luminance() {
        let text = "#DIM 4 3\n#PARAM_IN SPHERICAL_TL_PL_TV_PV\n#PARAM_OUT RGB_COLOR\n0.5 0 0.3 3 0.1 0.1 0.1\n";
        let input = parse_text(text).unwrap();
        let s = input.data.samples[0];
        assert!((s.y - 0.1).abs() < 1e-3, "{}", s.y);
        assert!(s.xyz.is_some() && input.source.channel.starts_with("Y from RGB"));
    }

    #[test]
    fn malformed_files_are_refused_naming_file_and_line() {
        let cases = [
            ("0.1 0.2 0.3 0.4\n", "t.dat:1: a data row before #DIM"),
            (
                "#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI\n",
                "t.dat: not ALTA text data: no #DIM line",
            ),
            (
                "#DIM 3 1\n#PARAM_IN FOO\n",
                "t.dat:2: #PARAM_IN FOO is not one gonio reads",
            ),
            (
                "#DIM 3 2\n#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI\n0 0 0 1 1\n",
                "t.dat:1: #DIM 3 2: gonio fits one value",
            ),
            (
                "#DIM 4 1\n#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI\n0 0 0 1 1\n",
                "t.dat:1: #DIM 4 1: ISOTROPIC_TL_TV_PROJ_DPHI has 3",
            ),
            (
                "#DIM 3 1\n#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI\n0 0 0 1\n0 0 1\n",
                "t.dat:4: 3 numbers; #DIM 3 1 with #VS 0 needs 4",
            ),
            (
                "#DIM 3 1\n#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI\n0 0 x 1\n",
                "t.dat:3: column 3 is \"x\", not a number",
            ),
            (
                "#DIM 3 1\n#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI\n#PARAM_OUT ENERGY\n",
                "t.dat:3: #PARAM_OUT ENERGY is not one",
            ),
            ("#DIM 3 1\n#FORMAT binary\n", "t.dat:2: ALTA binary data is not read"),
        ];
        for (text, want) in cases {
            let e = parse_text(text).unwrap_err().to_string();
            assert!(e.starts_with(want), "{text:?}: {e}");
        }
    }
}
