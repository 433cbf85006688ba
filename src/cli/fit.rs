//! `gonio fit`: fit the models to a session or a CSV file, rank them, and write `fit/`.

use std::fmt::Write as _;
use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use serde::Serialize;

use super::UsageError;
use crate::brdf::models::{self, AlbedoGrid, Model};
use crate::color::{Colorimetry, Lab, Weights, Xyz, delta_e00, lab};
use crate::domain::{AGE_S, Interval};
use crate::fit::ga;
use crate::fit::{Channel, Crossover, Dataset, Fit, FitConfig, Row, Sample, Selection, Spec, Tie, fit, isotropic_ties};

/// Which fits to make.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Each orientation alone, isotropic variants (the thesis's way).
    PerOrientation,
    /// All orientations together, anisotropic variants with φ0.
    Joint,
    /// Both.
    Both,
}

/// Options of `gonio fit`.
#[derive(Debug, Args)]
pub struct FitArgs {
    /// A session directory, or a CSV with theta_i_deg, phi_i_deg, theta_o_deg, phi_o_deg and brdf_Y_sr (or Y).
    pub input: PathBuf,
    /// Comma-separated model names, or `all`.
    #[arg(long, default_value = "all")]
    pub models: String,
    /// Per orientation, joint, or both.
    #[arg(long, value_enum, ignore_case = true, default_value = "both")]
    pub mode: Mode,
    /// Seed of the fitter.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Independent GA + polish runs per fit, 1–1000 [default: 4].
    #[arg(long, value_parser = whole(crate::fit::RESTARTS))]
    pub restarts: Option<usize>,
    /// Leave out samples with θi or θo above this, degrees, in (0, 90]; read-back
    /// angles up to 0.05° beyond it are kept (encoder error).
    #[arg(long, default_value_t = 80.0, value_parser = number(Interval::above(0.0, 90.0)))]
    pub max_theta: f64,
    /// Where to write the results (default: `fit/` in the session, or beside the CSV); created
    /// before the input is read, so a path that cannot be a directory is refused at once.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Parent selection: roulette, sus, rank[:s] (s in [1, 2]), tournament[:k] (k 1–100).
    #[arg(long, default_value = "tournament:3", value_parser = selection)]
    pub selection: Selection,
    /// Crossover: single-point, two-point, uniform, blend, extrapolate, heuristic.
    #[arg(long, default_value = "uniform", value_parser = crossover)]
    pub crossover: Crossover,
    /// GA population size, 4–100000 [default: the fitter's, see docs/ga-defaults.md].
    #[arg(long, value_parser = whole(ga::POPULATION))]
    pub population: Option<usize>,
    /// GA generation limit, 1–1000000 [default: the fitter's].
    #[arg(long, value_parser = whole(ga::GENERATIONS))]
    pub generations: Option<usize>,
    /// Stop each GA after this many seconds, in (0, 86400] (the fit is then not reproducible from its seed).
    #[arg(long, value_name = "SECONDS", value_parser = number(AGE_S))]
    pub time_limit: Option<f64>,
    /// Channels: Y, or XYZ (one lobe shape, an albedo per channel).
    #[arg(long, default_value = "Y", value_parser = channel)]
    pub channel: Channel,
    /// Bootstrap resamples for the parameters' uncertainty, 0–10000 (0: the spread of the restarts only).
    #[arg(long, default_value_t = 0, value_parser = whole(crate::fit::BOOTSTRAP))]
    pub bootstrap: usize,
}

/// A value parser for a whole number in `range`: clap's error then names the option.
fn whole(range: RangeInclusive<usize>) -> impl Fn(&str) -> Result<usize, String> + Clone + Send + Sync + 'static {
    move |text| match text.parse::<usize>() {
        Ok(n) if range.contains(&n) => Ok(n),
        _ => Err(format!(
            "must be a whole number from {} to {}",
            range.start(),
            range.end()
        )),
    }
}

/// A value parser for a number in `domain` (never NaN or infinite).
fn number(domain: Interval) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync + 'static {
    move |text| match text.parse::<f64>() {
        Ok(x) if domain.contains(x) => Ok(x),
        _ => Err(format!("must be a number in {domain}")),
    }
}

/// Reads a channel choice, `Y` or `XYZ`.
pub fn channel(text: &str) -> Result<Channel, String> {
    match text.to_ascii_uppercase().as_str() {
        "Y" => Ok(Channel::Y),
        "XYZ" => Ok(Channel::Xyz),
        _ => Err(format!("unknown channel {text:?}; the channels are Y, XYZ")),
    }
}

/// Reads an operator name (`tournament:3`, `rank:1.7`, ...); the error lists the
/// valid names, or the domain of the argument: a rank pressure in [1, 2], a
/// tournament of 1 to 100 (refused outside them, not clamped).
pub fn selection(text: &str) -> Result<Selection, String> {
    let (name, arg) = text.split_once(':').map_or((text, None), |(n, a)| (n, Some(a)));
    Ok(match name.to_ascii_lowercase().as_str() {
        "roulette" => Selection::Roulette,
        "sus" => Selection::Sus,
        "rank" => {
            let a = arg.unwrap_or("1.7");
            let d = ga::RANK_PRESSURE;
            let s = a.parse::<f64>().ok().filter(|s| d.contains(*s));
            Selection::Rank {
                s: s.ok_or_else(|| format!("{text}: the pressure must be a number in {d}"))?,
            }
        }
        "tournament" => {
            let a = arg.unwrap_or("3");
            let r = ga::TOURNAMENT;
            let k = a.parse::<usize>().ok().filter(|k| r.contains(k)).ok_or_else(|| {
                format!(
                    "{text}: the tournament size must be a whole number from {} to {}",
                    r.start(),
                    r.end()
                )
            })?;
            Selection::Tournament { k }
        }
        _ => {
            return Err(format!(
                "unknown selection {text:?}; the selections are: {}",
                crate::fit::ga::SELECTIONS.join(", ")
            ));
        }
    })
}

/// Reads a crossover name; the error lists the valid names.
pub fn crossover(text: &str) -> Result<Crossover, String> {
    Ok(match text.to_ascii_lowercase().as_str() {
        "single-point" => Crossover::SinglePoint,
        "two-point" => Crossover::TwoPoint,
        "uniform" => Crossover::Uniform,
        "blend" => Crossover::Blend,
        "extrapolate" => Crossover::Extrapolate,
        "heuristic" => Crossover::Heuristic,
        _ => {
            return Err(format!(
                "unknown crossover {text:?}; the crossovers are: {}",
                crate::fit::ga::CROSSOVERS.join(", ")
            ));
        }
    })
}

/// Reads the rows of a gsp-csv file (or any CSV with the geometry columns and
/// `brdf_Y_sr` or `Y`; `X`, `Y` and `Z` together give the tristimulus channels);
/// errors name the file and line.
pub fn read_rows(path: &Path) -> Result<Vec<Row>> {
    let text = super::read_input(path)?;
    parse_rows(path, &text)
}

/// [`read_rows`] on text already read from `path`; every cell used is checked
/// against its column's domain ([`super::table`]).
fn parse_rows(path: &Path, text: &str) -> Result<Vec<Row>> {
    let csv = super::table::Csv::parse(path, text)?;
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
    let text = super::read_input(path)?;
    let text = super::table::without_bom(&text);
    let mut data = Dataset::from_rows(parse_rows(path, text)?, max_theta);
    if let Some(c) = crate::session::measurements::colorimetry(&crate::session::measurements::header_meta(text)) {
        let w = Weights::new(c).white;
        data.white = Some([w.x, w.y, w.z]);
    }
    Ok(data)
}

/// The row of a measured point event (None for any other event).
pub fn row_of(event: &crate::sweep::event::SweepEvent) -> Option<Row> {
    let crate::sweep::event::SweepEvent::Point { m, .. } = event else {
        return None;
    };
    let a = m.angles;
    let to_fr = |y: f64| y / 100.0 / std::f64::consts::PI;
    Some(Row {
        geometry: [a.theta_i, a.phi_i, a.theta_o, a.phi_o],
        fr: m.brdf_y,
        orientation: m.orientation,
        xyz: Some([to_fr(m.xyz.x), to_fr(m.xyz.y), to_fr(m.xyz.z)]),
    })
}

/// The samples of the points a sweep (live or replayed) emitted, as the fitter takes them.
pub fn dataset_from_events(events: &[crate::sweep::event::SweepEvent], max_theta: f64) -> Dataset {
    Dataset::from_rows(events.iter().filter_map(row_of), max_theta)
}

/// One fit with what it was fitted to.
pub struct Fitted {
    /// Per orientation (with the orientation) or joint (None).
    pub orientation: Option<f64>,
    /// The fit.
    pub fit: Fit,
    /// Directional albedo at each measured incidence.
    pub albedo: Vec<(f64, f64)>,
    /// Mean and largest ΔE00 between measured and predicted colour over the samples
    /// with tristimulus values (a Y fit predicts the measured chromaticity).
    pub de00: Option<(f64, f64)>,
}

/// Mean and largest ΔE00 of fit `f` on `samples`: the predicted XYZ is each channel's
/// model for an XYZ fit, and the measured XYZ scaled by predicted/measured Y for a Y fit.
fn colour_difference(m: &dyn Model, f: &Fit, samples: &[Sample], white: [f64; 3]) -> Option<(f64, f64)> {
    let white = Xyz {
        x: white[0],
        y: white[1],
        z: white[2],
    };
    let to_xyz = |v: [f64; 3]| {
        let k = 100.0 * std::f64::consts::PI;
        Xyz {
            x: v[0] * k,
            y: v[1] * k,
            z: v[2] * k,
        }
    };
    let des: Vec<f64> = samples
        .iter()
        .filter_map(|s| {
            let measured = s.xyz?;
            let predicted = match &f.xyz {
                Some(x) => x.params.clone().map(|p| m.eval(&p, s.l, s.v)),
                None if s.y > 0.0 => measured.map(|c| c * m.eval(&f.params, s.l, s.v) / s.y),
                None => return None,
            };
            let (a, b): (Lab, Lab) = (lab(to_xyz(measured), white), lab(to_xyz(predicted), white));
            Some(delta_e00(a, b))
        })
        .collect();
    (!des.is_empty()).then(|| {
        (
            des.iter().sum::<f64>() / des.len() as f64,
            des.iter().copied().fold(0.0, f64::max),
        )
    })
}

/// The models a list names (`all`, or comma-separated names). `all` is the
/// fitted set; the cloth models (`microcylinder`, `sheen`) are fitted when named.
pub fn chosen(models: &str) -> Result<Vec<&'static dyn Model>> {
    if models.trim().eq_ignore_ascii_case("all") {
        return Ok(models::MODELS.to_vec());
    }
    models
        .split(',')
        .map(|n| models::any_model(n.trim()).map_err(|e| UsageError(e.to_string()).into()))
        .collect()
}

/// Fits every chosen model in every chosen mode with the default settings.
pub fn fit_all(data: &Dataset, names: &str, mode: Mode, seed: u64) -> Result<Vec<Fitted>> {
    fit_all_with(data, names, mode, seed, &FitConfig::default())
}

/// Fits every chosen model in every chosen mode.
pub fn fit_all_with(data: &Dataset, names: &str, mode: Mode, seed: u64, cfg: &FitConfig) -> Result<Vec<Fitted>> {
    let ms = chosen(names)?;
    if data.samples.is_empty() {
        bail!(UsageError("no usable samples to fit".into()));
    }
    let xyz_only;
    let data = if cfg.channel == Channel::Xyz {
        // An XYZ fit uses the samples that have all three channels.
        xyz_only = Dataset {
            samples: data.samples.iter().filter(|s| s.xyz.is_some()).copied().collect(),
            ..data.clone()
        };
        if xyz_only.samples.is_empty() {
            bail!(UsageError(
                "an XYZ fit needs X, Y and Z columns with valid values; the input has none".into()
            ));
        }
        &xyz_only
    } else {
        data
    };
    let white = data.white.unwrap_or_else(|| {
        let w = Weights::new(Colorimetry::default()).white;
        [w.x, w.y, w.z]
    });
    let mut orientations: Vec<f64> = data.samples.iter().map(|s| s.orientation).collect();
    orientations.sort_by(f64::total_cmp);
    orientations.dedup();
    let mut incidences: Vec<f64> = data
        .samples
        .iter()
        .map(|s| (s.l.z.acos().to_degrees() * 10.0).round() / 10.0)
        .collect();
    incidences.sort_by(f64::total_cmp);
    incidences.dedup();
    let grids: Vec<(f64, AlbedoGrid)> = incidences.iter().map(|i| (*i, AlbedoGrid::new(*i))).collect();
    let mut out = Vec::new();
    let mut groups: Vec<(Option<f64>, Vec<Sample>)> = Vec::new();
    if mode != Mode::Joint {
        for o in &orientations {
            groups.push((
                Some(*o),
                data.samples.iter().filter(|s| s.orientation == *o).copied().collect(),
            ));
        }
    }
    if mode != Mode::PerOrientation {
        groups.push((None, data.samples.clone()));
    }
    for (orientation, samples) in &groups {
        for m in &ms {
            let ties = if orientation.is_some() {
                isotropic_ties(*m)
            } else {
                vec![Tie::Free; m.params().len()]
            };
            let f = fit(Spec { model: *m, ties: &ties }, samples, cfg, seed, &mut |_| {});
            let albedo = grids.iter().map(|(i, g)| (*i, g.albedo(*m, &f.params))).collect();
            let de00 = colour_difference(*m, &f, samples, white);
            out.push(Fitted {
                orientation: *orientation,
                fit: f,
                albedo,
                de00,
            });
        }
    }
    Ok(out)
}

fn group(f: &Fitted) -> String {
    f.orientation.map_or("joint".to_string(), |o| format!("ψ {o:.0}°"))
}

/// The ranking table, best first within each group.
pub fn ranking_table(fits: &[Fitted]) -> String {
    let mut s = String::new();
    let mut groups: Vec<String> = fits.iter().map(group).collect();
    groups.dedup();
    for g in groups {
        let mut rows: Vec<&Fitted> = fits.iter().filter(|f| group(f) == g).collect();
        rows.sort_by(|a, b| crate::fit::ga::order(a.fit.metrics.log, b.fit.metrics.log));
        let _ = writeln!(s, "{g}");
        let _ = writeln!(
            s,
            "  {:<3} {:<14} {:>10} {:>10} {:>9} {:>9} {:>6}  parameters (± bootstrap sd, else restart spread)",
            "#", "model", "log", "rms_cos", "rms_cbrt", "max_err", "ΔE00"
        );
        for (k, f) in rows.iter().enumerate() {
            let m = models::model(f.fit.model).ok();
            let names: Vec<&str> = m
                .map(|m| m.params().iter().map(|p| p.name).collect())
                .unwrap_or_default();
            // The bootstrap's spread when there is one, else the restarts'.
            let sd = if f.fit.bootstrap_sd.is_empty() {
                &f.fit.spread
            } else {
                &f.fit.bootstrap_sd
            };
            let ps: Vec<String> = names
                .iter()
                .zip(f.fit.params.iter().zip(sd))
                .map(|(n, (v, sd))| {
                    let mark = if f.fit.unidentified.contains(n) { "?" } else { "" };
                    format!("{n}={v:.4}±{sd:.1e}{mark}")
                })
                .collect();
            let de = f.de00.map_or("-".to_string(), |d| format!("{:.2}", d.0));
            let _ = writeln!(
                s,
                "  {:<3} {:<14} {:>10.3e} {:>10.3e} {:>9.4} {:>9.4} {:>6}  {}",
                k + 1,
                f.fit.model,
                f.fit.metrics.log,
                f.fit.metrics.rms_cos,
                f.fit.metrics.rms_cbrt,
                f.fit.metrics.max_err,
                de,
                ps.join(" ")
            );
            if let Some(x) = &f.fit.xyz {
                let per: Vec<String> = names
                    .iter()
                    .enumerate()
                    .filter(|(_, n)| crate::fit::channels::ALBEDOS.contains(n))
                    .map(|(i, n)| {
                        format!(
                            "{n} X/Y/Z={:.4}/{:.4}/{:.4}",
                            x.params[0][i], x.params[1][i], x.params[2][i]
                        )
                    })
                    .collect();
                let _ = writeln!(s, "      channels {}", per.join("  "));
            }
            let al: Vec<String> = f.albedo.iter().map(|(i, a)| format!("{i:.0}°:{a:.3}")).collect();
            let _ = writeln!(s, "      albedo (Y) {}", al.join(" "));
        }
    }
    s.push_str("(? marks a parameter the restarts did not agree on: not identifiable from these data)\n");
    s
}

#[derive(Serialize)]
struct SummaryFit<'a> {
    model: &'a str,
    group: String,
    params: toml::Table,
    spread: toml::Table,
    bootstrap_sd: toml::Table,
    unidentified: Vec<&'a str>,
    log: f64,
    rms_cos: f64,
    rms_cbrt: f64,
    max_err: f64,
    de00_mean: Option<f64>,
    de00_max: Option<f64>,
    params_x: Option<toml::Table>,
    params_z: Option<toml::Table>,
    stops: Vec<String>,
    evaluations: usize,
    albedo: toml::Table,
}

/// Writes `summary.toml`, `ranking.csv`, `predictions.csv` and `convergence.csv` into `dir`.
pub fn write_results(dir: &Path, data: &Dataset, fits: &[Fitted], seed: u64) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| UsageError(format!("cannot create {}: {e}", dir.display())))?;
    let mut summary = toml::Table::new();
    summary.insert("seed".into(), toml::Value::Integer(seed as i64));
    summary.insert("samples".into(), toml::Value::Integer(data.samples.len() as i64));
    summary.insert(
        "excluded_invalid".into(),
        toml::Value::Integer(data.excluded_invalid as i64),
    );
    summary.insert(
        "excluded_grazing".into(),
        toml::Value::Integer(data.excluded_grazing as i64),
    );
    let mut list = Vec::new();
    let mut ranking = String::from("group,rank,model,log,rms_cos,rms_cbrt,max_err,de00_mean,de00_max,params\n");
    let mut ranked: Vec<&Fitted> = fits.iter().collect();
    ranked.sort_by(|a, b| {
        let ga = fits.iter().position(|f| group(f) == group(a));
        let gb = fits.iter().position(|f| group(f) == group(b));
        ga.cmp(&gb)
            .then(crate::fit::ga::order(a.fit.metrics.log, b.fit.metrics.log))
    });
    let mut last = String::new();
    let mut rank = 0;
    for f in &ranked {
        if group(f) != last {
            last = group(f);
            rank = 0;
        }
        rank += 1;
        let names: Vec<&str> = models::model(f.fit.model)?.params().iter().map(|p| p.name).collect();
        let ps: Vec<String> = names
            .iter()
            .zip(&f.fit.params)
            .map(|(n, v)| format!("{n}={v}"))
            .collect();
        let m = &f.fit.metrics;
        let (de_mean, de_max) = f
            .de00
            .map_or((String::new(), String::new()), |d| (d.0.to_string(), d.1.to_string()));
        let line = format!(
            "{},{rank},{},{},{},{},{},{de_mean},{de_max},{}",
            group(f),
            f.fit.model,
            m.log,
            m.rms_cos,
            m.rms_cbrt,
            m.max_err,
            ps.join(";")
        );
        ranking.push_str(&line);
        ranking.push('\n');
    }
    let mut conv = String::from("group,model,generation,best,mean,diversity\n");
    for f in fits {
        let m = models::model(f.fit.model)?;
        let names: Vec<&str> = m.params().iter().map(|p| p.name).collect();
        let table = |v: &[f64]| {
            names
                .iter()
                .zip(v)
                .map(|(n, x)| (n.to_string(), toml::Value::Float(*x)))
                .collect::<toml::Table>()
        };
        let sf = SummaryFit {
            model: f.fit.model,
            group: group(f),
            params: table(&f.fit.params),
            spread: table(&f.fit.spread),
            bootstrap_sd: table(&f.fit.bootstrap_sd),
            unidentified: f.fit.unidentified.clone(),
            log: f.fit.metrics.log,
            rms_cos: f.fit.metrics.rms_cos,
            rms_cbrt: f.fit.metrics.rms_cbrt,
            max_err: f.fit.metrics.max_err,
            de00_mean: f.de00.map(|d| d.0),
            de00_max: f.de00.map(|d| d.1),
            params_x: f.fit.xyz.as_ref().map(|x| table(&x.params[0])),
            params_z: f.fit.xyz.as_ref().map(|x| table(&x.params[2])),
            stops: f.fit.runs.iter().map(|r| r.stop.word().to_string()).collect(),
            evaluations: f.fit.evaluations,
            albedo: f
                .albedo
                .iter()
                .map(|(i, a)| (format!("{i:.0}"), toml::Value::Float(*a)))
                .collect(),
        };
        list.push(toml::Value::try_from(sf)?);
        for g in &f.fit.convergence {
            let _ = writeln!(
                conv,
                "{},{},{},{},{},{}",
                group(f),
                f.fit.model,
                g.n,
                g.best,
                g.mean,
                g.diversity
            );
        }
    }
    summary.insert("fits".into(), toml::Value::Array(list));
    let mut pred = String::from("theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,orientation_deg,measured");
    let joint: Vec<&Fitted> = fits.iter().filter(|f| f.orientation.is_none()).collect();
    let shown: Vec<&Fitted> = if joint.is_empty() { fits.iter().collect() } else { joint };
    for f in &shown {
        let _ = write!(pred, ",{}@{}", f.fit.model, group(f).replace(' ', ""));
    }
    pred.push('\n');
    for s in &data.samples {
        let (ti, pi) = s.l.to_polar_deg();
        let (to, po) = s.v.to_polar_deg();
        let _ = write!(pred, "{ti:.4},{pi:.4},{to:.4},{po:.4},{},{}", s.orientation, s.y);
        for f in &shown {
            let v = if f.orientation.is_none_or(|o| o == s.orientation) {
                models::model(f.fit.model)
                    .map(|m| m.eval(&f.fit.params, s.l, s.v))
                    .unwrap_or(f64::NAN)
            } else {
                f64::NAN
            };
            let _ = write!(pred, ",{v}");
        }
        pred.push('\n');
    }
    let write = |name: &str, text: &str| -> Result<()> {
        let p = dir.join(name);
        Ok(std::fs::write(&p, text).map_err(crate::session::io_err(&p))?)
    };
    write("summary.toml", &toml::to_string(&summary)?)?;
    write("ranking.csv", &ranking)?;
    write("predictions.csv", &pred)?;
    write("convergence.csv", &conv)?;
    Ok(())
}

/// `gonio fit`.
pub fn run(args: FitArgs) -> Result<()> {
    let (csv, default_out) = if args.input.is_dir() {
        (args.input.join(crate::session::MEASUREMENTS), args.input.join("fit"))
    } else {
        (args.input.clone(), args.input.with_extension("fit"))
    };
    // The output directory and the models before any work, so a mistyped one costs nothing.
    let out = args.out.clone().unwrap_or(default_out);
    std::fs::create_dir_all(&out).map_err(|e| UsageError(format!("--out {}: {e}", out.display())))?;
    chosen(&args.models)?;
    let data = read_dataset(&csv, args.max_theta)?;
    let d = FitConfig::default();
    let cfg = FitConfig {
        restarts: args.restarts.unwrap_or(d.restarts),
        bootstrap: args.bootstrap,
        ga: crate::fit::GaConfig {
            selection: args.selection,
            crossover: args.crossover,
            population: args.population.unwrap_or(d.ga.population),
            generations: args.generations.unwrap_or(d.ga.generations),
            time_limit_s: args.time_limit,
            ..d.ga.clone()
        },
        channel: args.channel,
        ..d.clone()
    };
    let fits = fit_all_with(&data, &args.models, args.mode, args.seed, &cfg)?;
    // The files first: a reader that stops early (`| head`) must not cost the results.
    write_results(&out, &data, &fits, args.seed)?;
    outln!(
        "fitted {} samples ({} left out as invalid, {} beyond {}°), seed {}",
        data.samples.len(),
        data.excluded_invalid,
        data.excluded_grazing,
        args.max_theta,
        args.seed
    );
    out!("{}", ranking_table(&fits));
    outln!("results in {}", out.display());
    Ok(())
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
