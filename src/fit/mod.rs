//! Fitting BRDF models to measurements: GA, local polish, restarts, metrics.
//!
//! Layer 1, pure: no tokio, files or ports, so it is benchable and
//! deterministic. One pinned generator (ChaCha8) seeded explicitly drives
//! every random choice on one thread; costs are evaluated in parallel.
//! Two submodules sit above the rest: [`run`] (layer 2: a set of models over a
//! data set's groups, with colour differences from `color`) and [`results`]
//! (layer 4: the ranking and the files of `fit/`).

pub mod budget;
pub mod channels;
pub mod ga;
pub mod polish;
pub mod results;
pub mod run;
pub mod subsample;
pub mod uncertainty;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::brdf::Geom;
use crate::brdf::models::{Model, Param};
use crate::units::Vec3;
use channels::Problem;
pub use channels::{Channel, XyzFit};
pub use ga::{Crossover, GaConfig, Generation, Selection, Stop};

/// One measured value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Direction to the source, sample frame.
    pub l: Vec3,
    /// Direction to the detector, sample frame.
    pub v: Vec3,
    /// Measured f_r, sr⁻¹ (from Y).
    pub y: f64,
    /// Sample orientation it was measured at, degrees.
    pub orientation: f64,
    /// f_r of the X, Y and Z channels, sr⁻¹ (X/100/π, …), when the input has them.
    pub xyz: Option<[f64; 3]>,
}

/// One measured row as read from a file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// θi, φi, θo, φo in degrees, sample frame.
    pub geometry: [f64; 4],
    /// f_r of Y, sr⁻¹.
    pub fr: f64,
    /// Sample orientation, degrees.
    pub orientation: f64,
    /// f_r of X, Y and Z, sr⁻¹, if the file has them.
    pub xyz: Option<[f64; 3]>,
}

/// Measurements ready to fit, and what was left out.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Dataset {
    /// The samples used.
    pub samples: Vec<Sample>,
    /// Left out: NaN or negative values.
    pub excluded_invalid: usize,
    /// Left out: θi or θo beyond the limit.
    pub excluded_grazing: usize,
    /// Kept, but without usable X and Z values (NaN or negative), so not in an XYZ fit.
    pub without_xyz: usize,
    /// White point (Y = 100) of the tristimulus values, for CIELAB and ΔE00; None: D65/10°.
    pub white: Option<[f64; 3]>,
}

impl Dataset {
    /// Builds a dataset from rows, leaving out invalid values and angles beyond
    /// `max_theta_deg` by more than [`MAX_THETA_TOLERANCE_DEG`].
    pub fn from_rows(rows: impl IntoIterator<Item = Row>, max_theta_deg: f64) -> Dataset {
        let mut d = Dataset::default();
        let valid = |y: f64| y.is_finite() && y >= 0.0;
        for r in rows {
            let [ti, pi, to, po] = r.geometry;
            if !valid(r.fr) {
                d.excluded_invalid += 1;
            } else if ti > max_theta_deg + MAX_THETA_TOLERANCE_DEG || to > max_theta_deg + MAX_THETA_TOLERANCE_DEG {
                d.excluded_grazing += 1;
            } else {
                let xyz = r.xyz.filter(|v| v.iter().all(|y| valid(*y)));
                d.without_xyz += usize::from(xyz.is_none());
                d.samples.push(Sample {
                    l: Vec3::from_polar_deg(ti, pi),
                    v: Vec3::from_polar_deg(to, po),
                    y: r.fr,
                    orientation: r.orientation,
                    xyz,
                });
            }
        }
        d
    }
}

/// How far beyond the `max_theta` of [`Dataset::from_rows`] a sample may lie and be kept: the
/// read-back angles carry the encoder's error of a few millidegrees, so a point
/// planned at exactly the limit (80°) must not be dropped for reading 80.004°.
pub const MAX_THETA_TOLERANCE_DEG: f64 = 0.05;

/// How a model parameter is set in a fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Tie {
    /// Searched.
    Free,
    /// Equal to another parameter (by index).
    Same(usize),
    /// Held at a value.
    Fixed(f64),
}

/// A model with some parameters tied: the thing a fit searches.
#[derive(Clone, Copy)]
pub struct Spec<'a> {
    /// The model.
    pub model: &'a dyn Model,
    /// One tie per parameter.
    pub ties: &'a [Tie],
}

/// The isotropic variant of a model (αy tied to αx, φ0 held at 0), for fits of one orientation.
pub fn isotropic_ties(m: &dyn Model) -> Vec<Tie> {
    let names: Vec<&str> = m.params().iter().map(|p| p.name).collect();
    let ax = names.iter().position(|n| *n == "alpha_x");
    names
        .iter()
        .map(|n| match (*n, ax) {
            ("alpha_y", Some(i)) => Tie::Same(i),
            ("phi0_deg", _) => Tie::Fixed(0.0),
            _ => Tie::Free,
        })
        .collect()
}

pub(crate) fn from_gene(p: &Param, g: f64) -> f64 {
    if p.log {
        p.lo * (p.hi / p.lo).powf(g)
    } else {
        p.lo + (p.hi - p.lo) * g
    }
}

impl Spec<'_> {
    /// Indices of the searched parameters.
    pub fn free(&self) -> Vec<usize> {
        (0..self.ties.len()).filter(|i| self.ties[*i] == Tie::Free).collect()
    }

    /// Full parameter vector from normalised genes of the free parameters.
    pub fn params(&self, genes: &[f64]) -> Vec<f64> {
        let ps = self.model.params();
        let mut out = vec![0.0; ps.len()];
        let mut genes = genes.iter();
        for (i, t) in self.ties.iter().enumerate() {
            if *t == Tie::Free {
                out[i] = genes.next().map_or(0.0, |g| from_gene(&ps[i], *g));
            }
        }
        for (i, t) in self.ties.iter().enumerate() {
            match t {
                Tie::Fixed(v) => out[i] = *v,
                Tie::Same(j) => out[i] = out[*j],
                Tie::Free => {}
            }
        }
        out
    }
}

/// Samples made ready for the objective: the geometry terms, cosine weights and
/// log targets are computed once, so each evaluation costs only the model.
#[derive(Debug, Clone, Default)]
pub struct Prepared {
    geoms: Vec<Geom>,
    cos: Vec<f64>,
    target: Vec<f64>,
}

impl Prepared {
    /// Prepares `data` (its Y values).
    pub fn new(data: &[Sample]) -> Prepared {
        Prepared::with_values(data, |d| d.y)
    }

    /// Prepares the geometry of `data` with the values `value` picks (a channel).
    pub fn with_values(data: &[Sample], value: impl Fn(&Sample) -> f64) -> Prepared {
        Prepared {
            geoms: data.iter().map(|d| Geom::new(d.l, d.v)).collect(),
            cos: data.iter().map(|d| d.l.z).collect(),
            target: data.iter().map(|d| (1.0 + value(d) * d.l.z).ln()).collect(),
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.geoms.len()
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.geoms.is_empty()
    }

    /// Calls `each` with every sample's unscaled residual ln(1 + f cos θi) − ln(1 + y cos θi).
    fn for_each_residual(&self, m: &dyn Model, p: &[f64], mut each: impl FnMut(f64)) {
        // A stack buffer keeps the batch in L1 and the evaluation free of allocation.
        const CHUNK: usize = 128;
        let mut f = [0.0; CHUNK];
        let chunks = self
            .geoms
            .chunks(CHUNK)
            .zip(self.cos.chunks(CHUNK))
            .zip(self.target.chunks(CHUNK));
        for ((g, cos), target) in chunks {
            let f = &mut f[..g.len()];
            m.eval_batch(p, g, f);
            for ((f, c), t) in f.iter().zip(cos).zip(target) {
                each((1.0 + f * c).ln() - t);
            }
        }
    }

    /// The objective: the log metric of Löw et al. (2012) on cosine-weighted values,
    /// mean of [ln(1 + f cos θi) − ln(1 + y cos θi)]².
    pub fn log_metric(&self, m: &dyn Model, p: &[f64]) -> f64 {
        let mut s = 0.0;
        self.for_each_residual(m, p, |r| s += r * r);
        s / self.geoms.len().max(1) as f64
    }

    /// The objective's residuals, appended to `out`: (ln(1 + f cos θi) − ln(1 +
    /// y cos θi))/√n, so that their squares sum to [`Prepared::log_metric`].
    pub fn residuals_into(&self, m: &dyn Model, p: &[f64], out: &mut Vec<f64>) {
        let scale = 1.0 / (self.geoms.len().max(1) as f64).sqrt();
        self.for_each_residual(m, p, |r| out.push(r * scale));
    }
}

/// The objective on `data` (see [`Prepared::log_metric`], the form a fit uses).
pub fn log_metric(m: &dyn Model, p: &[f64], data: &[Sample]) -> f64 {
    Prepared::new(data).log_metric(m, p)
}

/// The metrics every fit reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Metrics {
    /// The objective (Löw's log metric on cosine-weighted values).
    pub log: f64,
    /// Ngan's cosine-weighted RMS: √mean(((f − y) cos θi)²), sr⁻¹.
    pub rms_cos: f64,
    /// RMS of cube roots: √mean((∛f − ∛y)²).
    pub rms_cbrt: f64,
    /// Largest |f − y|, sr⁻¹.
    pub max_err: f64,
}

/// All metrics of parameters `p` on `data`.
pub fn metrics(m: &dyn Model, p: &[f64], data: &[Sample]) -> Metrics {
    let n = data.len().max(1) as f64;
    let (mut a, mut b, mut mx) = (0.0, 0.0, 0.0f64);
    for d in data {
        let f = m.eval(p, d.l, d.v);
        a += ((f - d.y) * d.l.z).powi(2);
        b += (f.cbrt() - d.y.cbrt()).powi(2);
        mx = mx.max((f - d.y).abs());
    }
    Metrics {
        log: log_metric(m, p, data),
        rms_cos: (a / n).sqrt(),
        rms_cbrt: (b / n).sqrt(),
        max_err: mx,
    }
}

/// Restarts a fit takes (the command line refuses others).
pub const RESTARTS: std::ops::RangeInclusive<usize> = 1..=1000;
/// Bootstrap resamples a fit takes.
pub const BOOTSTRAP: std::ops::RangeInclusive<usize> = 0..=10_000;

/// Settings of a fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FitConfig {
    /// The GA of each restart.
    pub ga: GaConfig,
    /// Independent GA + polish runs; their spread gives the uncertainty.
    pub restarts: usize,
    /// Cost evaluations of the local polish after each GA run.
    pub polish_evals: usize,
    /// Bootstrap resamples (0 = none): the data are resampled with replacement and the
    /// best fit polished again on each, and the spread of those fits is the uncertainty.
    pub bootstrap: usize,
    /// Y alone, or X, Y and Z with per-channel albedos.
    pub channel: Channel,
    /// The measurement's systematic uncertainties, propagated to the parameters.
    pub budget: budget::Budget,
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig {
            ga: GaConfig::default(),
            restarts: 4,
            polish_evals: 1000,
            bootstrap: 0,
            channel: Channel::Y,
            budget: budget::Budget::default(),
        }
    }
}

/// One restart's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// Parameters found.
    pub params: Vec<f64>,
    /// Objective on the restart's data: the GA's stratified subsample
    /// ([`subsample::stratified`]), so comparable between restarts only.
    pub cost: f64,
    /// Why its GA stopped.
    pub stop: Stop,
}

/// A fitted model.
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    /// Model name.
    pub model: &'static str,
    /// Best parameters, anisotropy in canonical form (φ0 in [−45°, 45°)).
    pub params: Vec<f64>,
    /// Standard deviation of each parameter over the restarts that reached the best cost.
    pub spread: Vec<f64>,
    /// Bootstrap standard deviation of each parameter (empty without `bootstrap`).
    pub bootstrap_sd: Vec<f64>,
    /// Standard uncertainty of each parameter, from the points' scatter and the
    /// budget's systematic sources ([`uncertainty::propagate`]).
    pub uncertainty: Vec<uncertainty::ParamUncertainty>,
    /// Each systematic source's relative RMS effect on the measured values (to
    /// first order, geometry sources through this fit's slopes).
    pub value_uncertainty: Vec<(budget::Source, f64)>,
    /// Parameters the data do not pin down: the restarts' spread above 5 % of
    /// the range, or unidentified by the linearisation (see [`uncertainty::ParamUncertainty`]).
    pub unidentified: Vec<&'static str>,
    /// Free parameters at a bound of their search range (within 1e-4 of its
    /// width, or of its log-width for log-scaled ones): the data would take them
    /// beyond what the model allows, so their value and spread are the bound's.
    pub pinned: Vec<&'static str>,
    /// Metrics of the best parameters.
    pub metrics: Metrics,
    /// Every restart.
    pub runs: Vec<Run>,
    /// Best cost per generation of the best restart's GA.
    pub convergence: Vec<Generation>,
    /// Cost evaluations in all.
    pub evaluations: usize,
    /// The per-channel parameters and metrics of an XYZ fit.
    pub xyz: Option<XyzFit>,
}

/// Puts a model with a yarn axis φ0 in the form with φ0 in [−45°, 45°). A
/// quarter turn of the axis is the same BRDF with the two directions' roles
/// exchanged: (αx, αy, φ0) and (αy, αx, φ0 ± 90°) for the anisotropic Ward
/// models; (a1, A1, A2, ψ1, ψ2, φ0) and (1 − a1, A2, A1, ψ2, ψ1, φ0 ± 90°) for
/// `microcylinder`, whose two thread sets trade places.
pub fn canonical(m: &dyn Model, p: &mut [f64]) {
    let names: Vec<&str> = m.params().iter().map(|q| q.name).collect();
    let at = |name: &str| names.iter().position(|n| *n == name);
    let Some(ph) = at("phi0_deg") else {
        return;
    };
    let mut phi = (p[ph] + 90.0).rem_euclid(180.0) - 90.0;
    let quarter = !(-45.0..45.0).contains(&phi);
    if phi >= 45.0 {
        phi -= 90.0;
    } else if phi < -45.0 {
        phi += 90.0;
    }
    p[ph] = phi;
    if quarter {
        for (a, b) in [("alpha_x", "alpha_y"), ("A1", "A2"), ("psi1_deg", "psi2_deg")] {
            if let (Some(i), Some(j)) = (at(a), at(b)) {
                p.swap(i, j);
            }
        }
        if let Some(i) = at("a1") {
            p[i] = 1.0 - p[i];
        }
    }
}

/// Whether `v` lies at a bound of `q`'s range: within 1e-4 of its width (of its
/// width in ln for a log-scaled parameter). A periodic angle (φ0) has no bound.
fn at_bound(q: &crate::brdf::models::Param, v: f64) -> bool {
    if q.name == "phi0_deg" {
        return false;
    }
    let near = |a: f64, b: f64, w: f64| (a - b).abs() <= 1e-4 * w;
    if q.log && q.lo > 0.0 && v > 0.0 {
        let w = (q.hi / q.lo).ln();
        near(v.ln(), q.lo.ln(), w) || near(v.ln(), q.hi.ln(), w)
    } else {
        let w = q.hi - q.lo;
        near(v, q.lo, w) || near(v, q.hi, w)
    }
}

/// Fits `spec` to `data`: `cfg.restarts` GA runs, each polished, from one seeded generator.
pub fn fit(spec: Spec<'_>, data: &[Sample], cfg: &FitConfig, seed: u64, observer: &mut dyn FnMut(&Generation)) -> Fit {
    let m = spec.model;
    let problem = Problem::new(spec, data, cfg.channel);
    // The GA searches the Y problem; an XYZ fit then polishes all channels from its
    // result, which is far more reliable than a GA over the wider gene space.
    let y_problem = problem.is_xyz().then(|| Problem::new(spec, data, Channel::Y));
    let full = y_problem.as_ref().unwrap_or(&problem);
    // The restarts search a stratified subsample; the best is then polished on all samples.
    let dim = full.dim();
    let sub = subsample::stratified(data, subsample::target(dim));
    let search = Problem::new(spec, &sub, Channel::Y);
    let res = |g: &[f64], out: &mut Vec<f64>| problem.residuals(g, out);
    let search_res = |g: &[f64], out: &mut Vec<f64>| search.residuals(g, out);
    let search_cost = |g: &[f64]| search.cost(g);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Each restart has its own stream, seeded here in order, so the restarts can run
    // side by side (their polishes are sequential) and still give the same result.
    let seeds: Vec<u64> = (0..cfg.restarts.max(1)).map(|_| rng.random()).collect();
    let restarts: Vec<(Run, Vec<Generation>, Vec<f64>, usize)> = seeds
        .par_iter()
        .map(|s| {
            let mut stream = ChaCha8Rng::seed_from_u64(*s);
            let mut gens = Vec::new();
            let ga = ga::run(&cfg.ga, dim, &search_cost, &mut stream, &mut |g| gens.push(*g));
            let (genes, c, e) = polish::levenberg_marquardt(&search_res, &ga.best, cfg.polish_evals, polish::COARSE);
            let mut params = search.params(&genes);
            canonical(m, &mut params);
            let run = Run {
                params,
                cost: c,
                stop: ga.stop,
            };
            (run, gens, genes, ga.evaluations + e)
        })
        .collect();
    let mut evaluations: usize = restarts.iter().map(|r| r.3).sum();
    let best = restarts
        .iter()
        .reduce(|a, b| if ga::order(b.0.cost, a.0.cost).is_lt() { b } else { a });
    let (best_cost, convergence, sub_genes) = best
        .map(|(r, g, genes, _)| (r.cost, g.clone(), genes.clone()))
        .unwrap_or_default();
    let runs: Vec<Run> = restarts.into_iter().map(|r| r.0).collect();
    // The best restart polished on every sample (an XYZ fit then on every channel).
    let full_res = |g: &[f64], out: &mut Vec<f64>| full.residuals(g, out);
    let (mut best_genes, _, e) = polish::levenberg_marquardt(&full_res, &sub_genes, cfg.polish_evals, polish::FINE);
    evaluations += e;
    if problem.is_xyz() {
        let (g, _, e) =
            polish::levenberg_marquardt(&res, &problem.extend(&best_genes), 2 * cfg.polish_evals, polish::FINE);
        (best_genes, evaluations) = (g, evaluations + e);
    }
    let mut params = problem.params(&best_genes);
    canonical(m, &mut params);
    let bootstrap_sd = if cfg.bootstrap > 0 && !data.is_empty() {
        let resamples: Vec<Vec<Sample>> = (0..cfg.bootstrap)
            .map(|_| (0..data.len()).map(|_| data[rng.random_range(0..data.len())]).collect())
            .collect();
        let polished: Vec<(Vec<f64>, usize)> = resamples
            .par_iter()
            .map(|resample| {
                let resample = Problem::new(spec, resample, cfg.channel);
                let (g, _, e) = polish::levenberg_marquardt(
                    &|g: &[f64], out: &mut Vec<f64>| resample.residuals(g, out),
                    &best_genes,
                    cfg.polish_evals,
                    polish::FINE,
                );
                let mut p = resample.params(&g);
                canonical(m, &mut p);
                (p, e)
            })
            .collect();
        evaluations += polished.iter().map(|p| p.1).sum::<usize>();
        let fits: Vec<Vec<f64>> = polished.into_iter().map(|p| p.0).collect();
        (0..params.len())
            .map(|i| {
                let mean = fits.iter().map(|p| p[i]).sum::<f64>() / fits.len() as f64;
                (fits.iter().map(|p| (p[i] - mean).powi(2)).sum::<f64>() / (fits.len().max(2) - 1) as f64).sqrt()
            })
            .collect()
    } else {
        Vec::new()
    };
    for g in &convergence {
        observer(g);
    }
    // Restarts that reached (nearly) the same optimum say how well each parameter is pinned.
    let close: Vec<&Run> = runs.iter().filter(|r| r.cost <= best_cost * 1.05 + 1e-12).collect();
    let ps = m.params();
    let spread: Vec<f64> = (0..ps.len())
        .map(|i| {
            let mean = close.iter().map(|r| r.params[i]).sum::<f64>() / close.len().max(1) as f64;
            (close.iter().map(|r| (r.params[i] - mean).powi(2)).sum::<f64>() / close.len().max(1) as f64).sqrt()
        })
        .collect();
    let pinned: Vec<&'static str> = ps
        .iter()
        .zip(&params)
        .zip(spec.ties)
        .filter(|((q, v), t)| **t == Tie::Free && at_bound(q, **v))
        .map(|((q, _), _)| q.name)
        .collect();
    // The fitted model's cone averages serve both propagations.
    let ctx = budget::Context::new(m, &params, data, &cfg.budget);
    let uncertainty = uncertainty::propagate(spec, data, &params, &pinned, &bootstrap_sd, &ctx, rng.random());
    let value_uncertainty =
        uncertainty::value_uncertainty_rms(&uncertainty::value_uncertainty(m, &params, data, &ctx), data);
    let unidentified = ps
        .iter()
        .zip(&spread)
        .zip(spec.ties)
        .zip(&uncertainty)
        .filter(|(((q, s), t), u)| **t == Tie::Free && (**s > 0.05 * (q.hi - q.lo) || u.unidentified))
        .map(|(((q, _), _), _)| q.name)
        .collect();
    let xyz = problem.xyz_params(&best_genes).map(|mut params| {
        for p in &mut params {
            canonical(m, p);
        }
        let metrics = [0, 1, 2].map(|c| {
            let channel: Vec<Sample> = data
                .iter()
                .map(|s| Sample {
                    y: s.xyz.map_or(0.0, |v| v[c]),
                    ..*s
                })
                .collect();
            metrics(m, &params[c], &channel)
        });
        XyzFit { params, metrics }
    });
    Fit {
        model: m.name(),
        metrics: metrics(m, &params, data),
        params,
        spread,
        bootstrap_sd,
        uncertainty,
        value_uncertainty,
        unidentified,
        pinned,
        runs,
        convergence,
        evaluations,
        xyz,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::brdf::models::model;

    /// Noise-free silk-ward values over an in-plane grid at three orientations.
    pub fn synthetic(p: &[f64]) -> Vec<Sample> {
        let m = model("silk-ward").unwrap();
        let mut out = Vec::new();
        for o in [0.0, 45.0, 90.0] {
            for inc in [15.0, 30.0, 45.0, 60.0] {
                for k in -38..=38 {
                    let rcv = 2.0 * f64::from(k);
                    if (inc + rcv).abs() < 5.0 {
                        continue;
                    }
                    let (l, v) = crate::units::sample_directions(inc, rcv, 0.0, o);
                    out.push(Sample {
                        l,
                        v,
                        y: m.eval(p, l, v),
                        orientation: o,
                        xyz: None,
                    });
                }
            }
        }
        out
    }

    #[test]
    fn canonical_form_keeps_phi0_within_45_degrees_and_the_brdf_unchanged() {
        let m = model("ward-aniso").unwrap();
        let mut p = vec![0.1, 0.3, 0.1, 0.3, 80.0];
        let before = m.eval(&p, Vec3::from_polar_deg(40.0, 10.0), Vec3::from_polar_deg(30.0, 200.0));
        canonical(m, &mut p);
        assert_eq!(p, vec![0.1, 0.3, 0.3, 0.1, -10.0]);
        let after = m.eval(&p, Vec3::from_polar_deg(40.0, 10.0), Vec3::from_polar_deg(30.0, 200.0));
        assert!((before - after).abs() < 1e-12 * before);
    }

    #[test]
    fn canonical_form_of_microcylinder_trades_the_thread_sets_and_keeps_the_brdf() {
        let m: &dyn Model = &crate::brdf::cloth::Microcylinder;
        let mut p = vec![0.6, 0.15, 0.3, 0.25, 6.0, 14.0, 30.0, 10.0, 80.0];
        let (l, v) = (Vec3::from_polar_deg(40.0, 10.0), Vec3::from_polar_deg(30.0, 200.0));
        let before = m.eval(&p, l, v);
        canonical(m, &mut p);
        let want = [0.4, 0.3, 0.15, 0.25, 6.0, 14.0, 10.0, 30.0, -10.0];
        assert!(p.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12), "{p:?}");
        let after = m.eval(&p, l, v);
        assert!((before - after).abs() < 1e-12 * before, "{before} vs {after}");
    }

    #[test]
    fn with_one_percent_noise_the_truth_lies_within_the_bootstrap_uncertainty() {
        use rand_distr::{Distribution, StandardNormal};
        let truth = [0.6, 0.04, 0.12];
        let m = model("ward-iso").unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut data = Vec::new();
        for inc in [15.0, 30.0, 45.0, 60.0] {
            for k in -30..=30 {
                let rcv = 2.5 * f64::from(k);
                if (inc + rcv).abs() < 5.0 {
                    continue;
                }
                let (l, v) = crate::units::sample_directions(inc, rcv, 0.0, 0.0);
                let z: f64 = StandardNormal.sample(&mut rng);
                data.push(Sample {
                    l,
                    v,
                    y: m.eval(&truth, l, v) * (1.0 + 0.01 * z),
                    orientation: 0.0,
                    xyz: None,
                });
            }
        }
        let ties = vec![Tie::Free; 3];
        let cfg = FitConfig {
            restarts: 2,
            bootstrap: 40,
            ..FitConfig::default()
        };
        let f = fit(Spec { model: m, ties: &ties }, &data, &cfg, 2, &mut |_| {});
        for (i, want) in truth.iter().enumerate() {
            let (got, sd) = (f.params[i], f.bootstrap_sd[i]);
            let name = m.params()[i].name;
            assert!(
                sd > 0.0 && (got - want).abs() <= 3.0 * sd,
                "{name}: {got} ± {sd}, truth {want}"
            );
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_fit_at_any_thread_count() {
        let data = synthetic(&[0.5, 0.8, 1.5, 0.3, 0.05, 0.15, 0.35, 10.0]);
        let m = model("ward-iso").unwrap();
        let ties = vec![Tie::Free; 3];
        let cfg = FitConfig {
            restarts: 2,
            ..FitConfig::default()
        };
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| fit(Spec { model: m, ties: &ties }, &data, &cfg, 7, &mut |_| {}))
        };
        assert_eq!(run(1), run(2));
    }
}
