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
use crate::brdf::geom::Needs;
use crate::brdf::lanes;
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
    /// Its weight in the objective, the metrics and the uncertainties: 1, or
    /// for a row of an adaptive session the share of the plan's grid it stands
    /// for (`sweep::shares::grid_shares`), so the fit estimates the full grid's.
    pub weight: f64,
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
        for r in rows {
            d.push(Dataset::entry(r, max_theta_deg));
        }
        d
    }

    /// What [`Dataset::from_rows`] makes of row `r`: a sample, or the reason it is left out.
    pub fn entry(r: Row, max_theta_deg: f64) -> Entry {
        let valid = |y: f64| y.is_finite() && y >= 0.0;
        let [ti, pi, to, po] = r.geometry;
        if !valid(r.fr) {
            Entry::Invalid
        } else if ti > max_theta_deg + MAX_THETA_TOLERANCE_DEG || to > max_theta_deg + MAX_THETA_TOLERANCE_DEG {
            Entry::Grazing
        } else {
            Entry::Kept(Sample {
                l: Vec3::from_polar_deg(ti, pi),
                v: Vec3::from_polar_deg(to, po),
                y: r.fr,
                orientation: r.orientation,
                xyz: r.xyz.filter(|v| v.iter().all(|y| valid(*y))),
                weight: 1.0,
            })
        }
    }

    /// Adds an [`Entry`]: the sample, or one more left out.
    pub fn push(&mut self, e: Entry) {
        match e {
            Entry::Kept(s) => {
                self.without_xyz += usize::from(s.xyz.is_none());
                self.samples.push(s);
            }
            Entry::Invalid => self.excluded_invalid += 1,
            Entry::Grazing => self.excluded_grazing += 1,
        }
    }

    /// Each orientation with the range of samples holding it, in order, when
    /// every orientation's samples lie together; None when they do not.
    pub fn orientation_runs(&self) -> Option<Vec<(f64, std::ops::Range<usize>)>> {
        let mut runs: Vec<(f64, std::ops::Range<usize>)> = Vec::new();
        let mut seen = std::collections::HashSet::new();
        for (i, s) in self.samples.iter().enumerate() {
            match runs.last_mut() {
                Some((o, r)) if *o == s.orientation => r.end = i + 1,
                _ if !seen.insert((s.orientation + 0.0).to_bits()) => return None,
                _ => runs.push((s.orientation, i..i + 1)),
            }
        }
        Some(runs)
    }

    /// Puts the samples of each orientation together, orientations in the order
    /// they first appear and samples in their order within each, so that a fit
    /// per orientation works on slices of the data rather than copies. Data
    /// already in that order are left as they are.
    pub fn group_by_orientation(&mut self) {
        if self.orientation_runs().is_some() {
            return;
        }
        let mut rank = std::collections::HashMap::new();
        for s in &self.samples {
            let next = rank.len();
            rank.entry((s.orientation + 0.0).to_bits()).or_insert(next);
        }
        self.samples.sort_by_key(|s| rank[&(s.orientation + 0.0).to_bits()]);
    }
}

/// What becomes of one row in a [`Dataset`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Entry {
    /// Kept, as this sample.
    Kept(Sample),
    /// Left out: NaN or negative value.
    Invalid,
    /// Left out: θi or θo beyond the limit.
    Grazing,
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

/// d(parameter)/d(gene) of `p` at value `v`.
pub(crate) fn gene_slope(p: &Param, v: f64) -> f64 {
    if p.log { v * (p.hi / p.lo).ln() } else { p.hi - p.lo }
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

/// Which measured value of a sample a fit uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Value {
    /// f_r of Y.
    Y,
    /// f_r of channel X (0), Y (1) or Z (2); 0 where the sample has no tristimulus values.
    Xyz(usize),
}

impl Value {
    /// The value of `s`.
    pub fn of(self, s: &Sample) -> f64 {
        match self {
            Value::Y => s.y,
            Value::Xyz(c) => s.xyz.map_or(0.0, |v| v[c]),
        }
    }
}

/// Residuals are evaluated this many at a time, in a stack buffer kept in L1.
const CHUNK: usize = 128;
/// Samples per block: a data set is summed block by block, blocks side by side when
/// there are several, and their sums added in block order, so a sum is the same at
/// any thread count (and, up to one block, the plain running sum).
const BLOCK: usize = 8192;
/// Data sets up to this size keep their geometry terms between evaluations (the
/// GA's subsample, any measured session); larger ones compute them block by
/// block on each pass, so their memory stays what the samples take.
pub const CACHED_SAMPLES: usize = 1 << 18;

/// The geometry terms, cosine weights, log targets and samples' weights of a data set.
#[derive(Debug, Clone, Default)]
struct Terms {
    geoms: Vec<Geom>,
    cos: Vec<f64>,
    target: Vec<f64>,
    weight: Vec<f64>,
}

impl Terms {
    /// The terms of `data`, geometry terms as far as `needs` goes.
    fn new(data: &[Sample], value: Value, needs: Needs) -> Terms {
        let mut t = Terms::default();
        t.fill(data, value, needs);
        t
    }

    /// These terms replaced by those of `data`, in the memory they hold.
    fn fill(&mut self, data: &[Sample], value: Value, needs: Needs) {
        self.geoms.resize(data.len(), Geom::ZERO);
        for (g, d) in self.geoms.iter_mut().zip(data) {
            g.set(d.l, d.v, needs);
        }
        self.cos.clear();
        self.cos.extend(data.iter().map(|d| d.l.z));
        self.target.clear();
        self.target.extend(data.iter().map(|d| 1.0 + value.of(d) * d.l.z));
        lanes::ln_in_place(&mut self.target);
        self.weight.clear();
        self.weight.extend(data.iter().map(|d| d.weight));
    }
}

/// Samples made ready for the objective: the geometry terms, cosine weights and
/// log targets are computed once (block by block on every pass for a data set
/// above [`CACHED_SAMPLES`]), so each evaluation costs only the model.
#[derive(Debug, Clone)]
pub struct Prepared<'a> {
    samples: &'a [Sample],
    value: Value,
    cached: Option<Terms>,
    /// Σ of the samples' weights (their number when every weight is 1), by
    /// which the sums are divided.
    total_weight: f64,
}

/// What a block of data adds to the normal equations of the objective's residuals.
#[derive(Debug, Clone, PartialEq)]
pub struct Normal {
    /// Σ r², the objective.
    pub cost: f64,
    /// JᵀJ, row-major, k × k.
    pub jtj: Vec<f64>,
    /// Jᵀr, k.
    pub jtr: Vec<f64>,
    /// Residual evaluations these sums took (k + 1 by differences, 1 with a gradient).
    pub evaluations: usize,
}

impl Normal {
    /// Zeros for `k` unknowns.
    pub fn zeros(k: usize) -> Normal {
        Normal {
            cost: 0.0,
            jtj: vec![0.0; k * k],
            jtr: vec![0.0; k],
            evaluations: 0,
        }
    }

    /// The blocks' sums `sums` (upper triangles of JᵀJ) added in order, scaled by
    /// `scale` (1/n, so the cost is the mean) and JᵀJ made symmetric.
    fn total(k: usize, sums: &[Normal], scale: f64) -> Normal {
        let mut total = Normal::zeros(k);
        for s in sums {
            total.add(s);
        }
        total.cost *= scale;
        total.jtr.iter_mut().for_each(|v| *v *= scale);
        for a in 0..k {
            for b in a..k {
                total.jtj[a * k + b] *= scale;
                total.jtj[b * k + a] = total.jtj[a * k + b];
            }
        }
        total
    }

    /// Adds `o` to these sums.
    pub fn add(&mut self, o: &Normal) {
        self.cost += o.cost;
        self.jtj.iter_mut().zip(&o.jtj).for_each(|(a, b)| *a += b);
        self.jtr.iter_mut().zip(&o.jtr).for_each(|(a, b)| *a += b);
    }
}

impl<'a> Prepared<'a> {
    /// Prepares `data` (its Y values).
    pub fn new(data: &'a [Sample]) -> Prepared<'a> {
        Prepared::with_value(data, Value::Y)
    }

    /// Prepares the geometry of `data` with the values `value` picks (a channel).
    pub fn with_value(data: &'a [Sample], value: Value) -> Prepared<'a> {
        Prepared {
            samples: data,
            value,
            cached: (data.len() <= CACHED_SAMPLES).then(|| Terms::new(data, value, Needs::ALL)),
            total_weight: total_weight(data),
        }
    }

    /// [`Prepared::with_value`] that computes its terms on each pass, whatever the size.
    #[cfg(test)]
    fn uncached(data: &'a [Sample], value: Value) -> Prepared<'a> {
        Prepared {
            samples: data,
            value,
            cached: None,
            total_weight: total_weight(data),
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// `f` of each block's terms (geometry terms as far as `needs` goes), in
    /// block order; blocks side by side when there are several.
    fn blocks<T: Send>(&self, needs: Needs, f: impl Fn(&[Geom], &[f64], &[f64], &[f64]) -> T + Sync) -> Vec<T> {
        let n = self.samples.len();
        let range = |b: usize| b * BLOCK..((b + 1) * BLOCK).min(n);
        let blocks = n.div_ceil(BLOCK);
        match &self.cached {
            Some(t) => {
                let one = |b: usize| {
                    let r = range(b);
                    f(
                        &t.geoms[r.clone()],
                        &t.cos[r.clone()],
                        &t.target[r.clone()],
                        &t.weight[r],
                    )
                };
                if blocks <= 1 {
                    (0..blocks).map(one).collect()
                } else {
                    (0..blocks).into_par_iter().map(one).collect()
                }
            }
            // Each thread fills one set of terms block after block.
            None => (0..blocks)
                .into_par_iter()
                .map_init(Terms::default, |t, b| {
                    t.fill(&self.samples[range(b)], self.value, needs);
                    f(&t.geoms, &t.cos, &t.target, &t.weight)
                })
                .collect(),
        }
    }

    /// The objective: the log metric of Löw et al. (2012) on cosine-weighted values,
    /// the mean of [ln(1 + f cos θi) − ln(1 + y cos θi)]² weighted by the samples' weights.
    pub fn log_metric(&self, m: &dyn Model, p: &[f64]) -> f64 {
        let sums = self.blocks(m.needs(), |geoms, cos, target, weight| {
            let mut s = 0.0;
            let mut f = [0.0; CHUNK];
            for (g, cos, target, weight) in chunks(geoms, cos, target, weight) {
                let f = &mut f[..g.len()];
                m.eval_batch(p, g, f);
                log1_cos(f, cos);
                for ((f, t), w) in f.iter().zip(target).zip(weight) {
                    let r = f - t;
                    s += w * r * r;
                }
            }
            s
        });
        sums.iter().sum::<f64>() / self.scale_base()
    }

    /// What the sums are divided by: the samples' total weight (at least 1, so
    /// an empty set gives 0 rather than NaN).
    fn scale_base(&self) -> f64 {
        if self.samples.is_empty() {
            1.0
        } else {
            self.total_weight
        }
    }

    /// The normal equations of the objective's residuals (ln(1 + f cos θi) − ln(1 +
    /// y cos θi))/√n at `p`, their Jacobian by forward differences: column j is
    /// the change to parameters `steps[j].0`, over the step `steps[j].1` in the
    /// unknown it stands for.
    pub fn normal(&self, m: &dyn Model, p: &[f64], steps: &[(Vec<f64>, f64)]) -> Normal {
        let k = steps.len();
        let scale = 1.0 / self.scale_base();
        let sums = self.blocks(m.needs(), |geoms, cos, target, weight| {
            let mut acc = Normal::zeros(k);
            let (mut f0, mut fj) = ([0.0; CHUNK], [0.0; CHUNK]);
            let mut cols = vec![[0.0; CHUNK]; k];
            for (g, cos, target, weight) in chunks(geoms, cos, target, weight) {
                let len = g.len();
                m.eval_batch(p, g, &mut f0[..len]);
                log1_cos(&mut f0[..len], cos);
                let r0: Vec<f64> = (0..len).map(|i| f0[i] - target[i]).collect();
                for ((q, h), col) in steps.iter().zip(&mut cols) {
                    m.eval_batch(q, g, &mut fj[..len]);
                    log1_cos(&mut fj[..len], cos);
                    for i in 0..len {
                        col[i] = (fj[i] - target[i] - r0[i]) / h;
                    }
                }
                for i in 0..len {
                    // Each sum weighted by the sample's weight (exact when it is 1).
                    let (w, wr) = (weight[i], weight[i] * r0[i]);
                    acc.cost += wr * r0[i];
                    for a in 0..k {
                        acc.jtr[a] += cols[a][i] * wr;
                        let wa = w * cols[a][i];
                        for (b, col) in cols.iter().enumerate().skip(a) {
                            acc.jtj[a * k + b] += wa * col[i];
                        }
                    }
                }
            }
            acc
        });
        Normal::total(k, &sums, scale)
    }
}

impl Prepared<'_> {
    /// [`Prepared::normal`] with the model's analytic gradient, None where it has
    /// none: `k` unknowns, parameter `i` moving with unknown `j` at the rate `r`
    /// for each `(i, j, r)` of `map`.
    pub fn normal_analytic(&self, m: &dyn Model, p: &[f64], map: &[(usize, usize, f64)], k: usize) -> Option<Normal> {
        self.jacobian_pass(m, p, None, map, k)
    }

    /// Jᵀ r: the residuals' Jacobian at `p` (as [`Prepared::normal_analytic`]
    /// forms it from the model's gradient) times the residuals at `q`, scaled
    /// as its Jᵀr; None for a model without a gradient. Two points' Jᵀr differ
    /// by the residuals' curvature along the line between them, from which the
    /// polish's secant update estimates their second-order term.
    pub fn jt_residuals(
        &self,
        m: &dyn Model,
        p: &[f64],
        q: &[f64],
        map: &[(usize, usize, f64)],
        k: usize,
    ) -> Option<Vec<f64>> {
        self.jacobian_pass(m, p, Some(q), map, k).map(|n| n.jtr)
    }

    /// One pass of the analytic Jacobian at `p`: with `at` None, Σ r², JᵀJ and
    /// Jᵀr of the residuals at `p`; with `at` Some(q), Jᵀr of the residuals at
    /// q alone (the rest left 0).
    fn jacobian_pass(
        &self,
        m: &dyn Model,
        p: &[f64],
        at: Option<&[f64]>,
        map: &[(usize, usize, f64)],
        k: usize,
    ) -> Option<Normal> {
        if !m.grad_batch(p, &[], &mut [], &mut []) {
            return None;
        }
        let np = p.len();
        let scale = 1.0 / self.scale_base();
        let sums = self.blocks(m.needs(), |geoms, cos, target, weight| {
            let mut acc = Normal::zeros(k);
            let (mut f, mut logs) = ([0.0; CHUNK], [0.0; CHUNK]);
            let mut df = vec![0.0; CHUNK * np];
            let mut row = vec![0.0; k];
            for (g, cos, target, weight) in chunks(geoms, cos, target, weight) {
                let len = g.len();
                m.grad_batch(p, g, &mut f[..len], &mut df[..len * np]);
                // ln(1 + f cos θi) at the point whose residuals these are.
                match at {
                    Some(q) => m.eval_batch(q, g, &mut logs[..len]),
                    None => logs[..len].copy_from_slice(&f[..len]),
                }
                log1_cos(&mut logs[..len], cos);
                for i in 0..len {
                    let u = 1.0 + f[i] * cos[i];
                    let drdf = cos[i] / u;
                    row.fill(0.0);
                    for &(q, j, rate) in map {
                        row[j] += drdf * df[i * np + q] * rate;
                    }
                    let r = logs[i] - target[i];
                    // Each sum weighted by the sample's weight (exact when it is 1).
                    let (w, wr) = (weight[i], weight[i] * r);
                    acc.jtr.iter_mut().zip(&row).for_each(|(t, v)| *t += v * wr);
                    if at.is_none() {
                        acc.cost += wr * r;
                        for a in 0..k {
                            let wa = w * row[a];
                            for (b, rb) in row.iter().enumerate().skip(a) {
                                acc.jtj[a * k + b] += wa * rb;
                            }
                        }
                    }
                }
            }
            acc
        });
        Some(Normal::total(k, &sums, scale))
    }
}

/// A block's terms `CHUNK` samples at a time: geometry terms, cosines, log
/// targets and weights side by side.
fn chunks<'t>(
    geoms: &'t [Geom],
    cos: &'t [f64],
    target: &'t [f64],
    weight: &'t [f64],
) -> impl Iterator<Item = (&'t [Geom], &'t [f64], &'t [f64], &'t [f64])> {
    geoms
        .chunks(CHUNK)
        .zip(cos.chunks(CHUNK))
        .zip(target.chunks(CHUNK).zip(weight.chunks(CHUNK)))
        .map(|((g, c), (t, w))| (g, c, t, w))
}

/// The samples' total weight, summed in order.
pub(crate) fn total_weight(data: &[Sample]) -> f64 {
    data.iter().map(|s| s.weight).sum()
}

/// Each value f of `f` made ln(1 + f cos θi) with the cosines `cos`, the
/// logarithms side by side ([`lanes::ln_in_place`]): the objective's residual
/// before its target is taken off.
fn log1_cos(f: &mut [f64], cos: &[f64]) {
    for (f, c) in f.iter_mut().zip(cos) {
        *f = 1.0 + *f * c;
    }
    lanes::ln_in_place(f);
}

/// The objective on `data` (see [`Prepared::log_metric`], the form a fit uses).
pub fn log_metric(m: &dyn Model, p: &[f64], data: &[Sample]) -> f64 {
    Prepared::new(data).log_metric(m, p)
}

/// The metrics every fit reports; each mean is weighted by the samples' weights.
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
    metrics_of(m, p, data, Value::Y)
}

/// All metrics of parameters `p` on the values `value` picks from `data`.
pub fn metrics_of(m: &dyn Model, p: &[f64], data: &[Sample], value: Value) -> Metrics {
    let prepared = Prepared::with_value(data, value);
    let n = prepared.scale_base();
    let block = |part: &[Sample]| {
        let (mut a, mut b, mut mx) = (0.0, 0.0, 0.0f64);
        for d in part {
            let (f, y) = (m.eval(p, d.l, d.v), value.of(d));
            a += d.weight * ((f - y) * d.l.z).powi(2);
            b += d.weight * (f.cbrt() - y.cbrt()).powi(2);
            mx = mx.max((f - y).abs());
        }
        (a, b, mx)
    };
    // Blocks side by side, summed in order: the same at any thread count.
    let sums: Vec<(f64, f64, f64)> = if data.len() <= BLOCK {
        vec![block(data)]
    } else {
        data.par_chunks(BLOCK).map(block).collect()
    };
    let (mut a, mut b, mut mx) = (0.0, 0.0, 0.0f64);
    for s in &sums {
        a += s.0;
        b += s.1;
        mx = mx.max(s.2);
    }
    Metrics {
        log: prepared.log_metric(m, p),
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
    /// The GA and the restarts' polishes search every sample rather than a
    /// stratified subsample (slower; for checking what the subsample finds).
    pub full_search: bool,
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
            full_search: false,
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
    /// The final polish on every sample: its cost at the start and after each accepted step.
    pub polish: Vec<f64>,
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

/// Whether `q` is periodic over its range: the yarn axis φ0, whose range is
/// its half-turn period (a lobe's axis is the same turned by 180°), so it has
/// no bound.
pub(crate) fn periodic(q: &crate::brdf::models::Param) -> bool {
    q.name == "phi0_deg"
}

/// Whether `v` lies at a bound of `q`'s range: within 1e-4 of its width (of its
/// width in ln for a log-scaled parameter). A periodic angle (φ0) has no bound.
fn at_bound(q: &crate::brdf::models::Param, v: f64) -> bool {
    if periodic(q) {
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
    let target = if cfg.full_search {
        data.len()
    } else {
        subsample::target(dim)
    };
    // One stratification serves the search's subsample and the propagation's.
    let strata = (data.len() > target.min(subsample::PROPAGATED)).then(|| subsample::Strata::of(data));
    let at_most = |n: usize| match &strata {
        Some(s) => s.take(n),
        None => std::borrow::Cow::Borrowed(data),
    };
    let sub = at_most(target);
    let search = Problem::new(spec, &sub, Channel::Y);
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
            let (genes, c, e) = polish::levenberg_marquardt(&search, &ga.best, cfg.polish_evals, polish::COARSE);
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
    // The restarts are compared on every sample: a subsample's best may lie in a
    // basin that is not the best on all the data.
    let costs: Vec<f64> = if sub.len() == data.len() {
        restarts.iter().map(|r| r.0.cost).collect()
    } else {
        evaluations += restarts.len();
        restarts.par_iter().map(|r| full.cost(&r.2)).collect()
    };
    let best = (0..restarts.len()).reduce(|a, b| if ga::order(costs[b], costs[a]).is_lt() { b } else { a });
    let (best_cost, convergence, sub_genes) = best
        .map(|i| (costs[i], restarts[i].1.clone(), restarts[i].2.clone()))
        .unwrap_or_default();
    let runs: Vec<Run> = restarts.into_iter().map(|r| r.0).collect();
    // The best restart polished on every sample (an XYZ fit then on every channel).
    let mut polish_trace = Vec::new();
    let (mut best_genes, _, e) =
        polish::levenberg_marquardt_traced(full, &sub_genes, cfg.polish_evals, polish::FINE, &mut polish_trace);
    evaluations += e;
    if problem.is_xyz() {
        let (g, _, e) = polish::levenberg_marquardt(
            &problem,
            &problem.extend(&best_genes),
            2 * cfg.polish_evals,
            polish::FINE,
        );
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
                let (g, _, e) = polish::levenberg_marquardt(&resample, &best_genes, cfg.polish_evals, polish::FINE);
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
    let close: Vec<&Run> = runs
        .iter()
        .zip(&costs)
        .filter(|(_, c)| **c <= best_cost * 1.05 + 1e-12)
        .map(|(r, _)| r)
        .collect();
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
    // Both propagations work on at most `subsample::PROPAGATED` samples, which stand for all.
    let linear = at_most(subsample::PROPAGATED);
    let ctx = budget::Context::new(m, &params, &linear, &cfg.budget);
    let uncertainty = uncertainty::propagate(
        spec,
        &linear,
        data.len(),
        &params,
        &pinned,
        &bootstrap_sd,
        &ctx,
        rng.random(),
    );
    let value_uncertainty =
        uncertainty::value_uncertainty_rms(&uncertainty::value_uncertainty(m, &params, &linear, &ctx), &linear);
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
        let metrics = [0, 1, 2].map(|c| metrics_of(m, &params[c], data, Value::Xyz(c)));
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
        polish: polish_trace,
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
                        weight: 1.0,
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
                    weight: 1.0,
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

    /// `n` samples over the hemisphere, values from a silk-ward lobe.
    fn scattered(n: usize) -> Vec<Sample> {
        let m = model("silk-ward").unwrap();
        let p = [0.5, 0.8, 1.5, 0.3, 0.05, 0.15, 0.35, 10.0];
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        (0..n)
            .map(|i| {
                let l = Vec3::from_polar_deg(rng.random::<f64>() * 80.0, rng.random::<f64>() * 360.0);
                let v = Vec3::from_polar_deg(rng.random::<f64>() * 80.0, rng.random::<f64>() * 360.0);
                Sample {
                    l,
                    v,
                    y: m.eval(&p, l, v) * (1.0 + 0.01 * rng.random::<f64>()),
                    orientation: [0.0, 45.0, 90.0][i * 3 / n],
                    xyz: Some([0.1, 0.2, 0.3]),
                    weight: 1.0,
                }
            })
            .collect()
    }

    /// Forward-difference steps of 1e-6 in each parameter of `p`.
    fn forward_steps(p: &[f64]) -> Vec<(Vec<f64>, f64)> {
        (0..p.len())
            .map(|j| {
                let mut q = p.to_vec();
                q[j] += 1e-6;
                (q, 1e-6)
            })
            .collect()
    }

    #[test]
    fn sums_over_blocks_are_the_same_cached_or_not_and_at_any_thread_count() {
        let data = scattered(3 * BLOCK + 17);
        let m = model("silk-ward").unwrap();
        let p = [0.4, 0.9, 1.0, 0.2, 0.08, 0.2, 0.3, 5.0];
        let steps = forward_steps(&p);
        let run = |threads: usize, cached: bool| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let prep = if cached {
                    Prepared::with_value(&data, Value::Xyz(2))
                } else {
                    Prepared::uncached(&data, Value::Xyz(2))
                };
                (prep.log_metric(m, &p), prep.normal(m, &p, &steps))
            })
        };
        let want = run(1, true);
        assert_eq!(run(2, true), want);
        assert_eq!(run(2, false), want);
        assert_eq!(run(1, false), want);
        // The normal equations' cost is the objective.
        assert_eq!(want.1.cost.to_bits(), want.0.to_bits());
        assert!(want.1.jtj.iter().all(|v| v.is_finite()) && want.1.jtj[0] > 0.0);
    }

    #[test]
    fn a_sample_of_weight_two_counts_as_two_in_the_objective_its_jacobian_and_the_uncertainties() {
        let m = model("silk-ward").unwrap();
        let p = [0.4, 0.9, 1.0, 0.2, 0.08, 0.2, 0.3, 5.0];
        let once = scattered(300);
        // Every third sample twice, and the same data with those weighing 2.
        let twice: Vec<Sample> = once
            .iter()
            .enumerate()
            .flat_map(|(i, s)| std::iter::repeat_n(*s, if i % 3 == 0 { 2 } else { 1 }))
            .collect();
        let weighed: Vec<Sample> = once
            .iter()
            .enumerate()
            .map(|(i, s)| Sample {
                weight: if i % 3 == 0 { 2.0 } else { 1.0 },
                ..*s
            })
            .collect();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(b.abs());
        let (a, b) = (Prepared::new(&twice), Prepared::new(&weighed));
        assert!(close(a.log_metric(m, &p), b.log_metric(m, &p)));
        let map: Vec<(usize, usize, f64)> = (0..p.len()).map(|j| (j, j, 1.0)).collect();
        let (na, nb) = (
            a.normal_analytic(m, &p, &map, p.len()).unwrap(),
            b.normal_analytic(m, &p, &map, p.len()).unwrap(),
        );
        assert!(close(na.cost, nb.cost));
        assert!(na.jtj.iter().zip(&nb.jtj).all(|(x, y)| close(*x, *y)));
        assert!(na.jtr.iter().zip(&nb.jtr).all(|(x, y)| close(*x, *y)));
        let steps = forward_steps(&p);
        let (da, db) = (a.normal(m, &p, &steps), b.normal(m, &p, &steps));
        assert!(da.jtj.iter().zip(&db.jtj).all(|(x, y)| close(*x, *y)));
        let (ma, mb) = (metrics(m, &p, &twice), metrics(m, &p, &weighed));
        assert!(close(ma.rms_cos, mb.rms_cos) && close(ma.rms_cbrt, mb.rms_cbrt) && ma.max_err == mb.max_err);
        // Weights all 2 are weights all 1: the same optimum and uncertainties.
        let doubled: Vec<Sample> = once.iter().map(|s| Sample { weight: 2.0, ..*s }).collect();
        let ties = vec![Tie::Free; p.len()];
        let spec = Spec { model: m, ties: &ties };
        let ctx = |d: &[Sample]| budget::Context::new(m, &p, d, &budget::Budget::default());
        let u = |d: &[Sample]| uncertainty::propagate(spec, d, d.len(), &p, &[], &[], &ctx(d), 1);
        for (x, y) in u(&once).iter().zip(u(&doubled)) {
            assert!((x.u - y.u).abs() <= 1e-9 * x.u, "{} against {}", x.u, y.u);
        }
    }

    #[test]
    fn a_full_search_runs_the_restarts_on_every_sample() {
        let data = scattered(1500);
        let m = model("ward-iso").unwrap();
        let ties = vec![Tie::Free; 3];
        let spec = Spec { model: m, ties: &ties };
        let run = |full_search: bool| {
            let cfg = FitConfig {
                restarts: 2,
                full_search,
                ..FitConfig::default()
            };
            fit(spec, &data, &cfg, 3, &mut |_| {})
        };
        let on_all = |f: &Fit| {
            f.runs
                .iter()
                .map(|r| (r.cost / log_metric(m, &r.params, &data) - 1.0).abs())
                .fold(0.0, f64::max)
        };
        // A restart's cost is the objective on the samples it searched.
        assert!(on_all(&run(true)) < 1e-9, "{}", on_all(&run(true)));
        assert!(on_all(&run(false)) > 1e-6, "the default searches a subsample");
    }

    #[test]
    fn grouping_by_orientation_keeps_each_orientations_order_and_their_first_appearance() {
        let mut d = Dataset {
            samples: scattered(30),
            ..Dataset::default()
        };
        assert_eq!(
            d.orientation_runs().unwrap(),
            vec![(0.0, 0..10), (45.0, 10..20), (90.0, 20..30)]
        );
        let before = d.clone();
        d.group_by_orientation();
        assert_eq!(d, before, "data already grouped are left alone");
        // Interleave: 90 first, then 0 and 45 alternating.
        let mut mixed = before.clone();
        mixed.samples = before.samples[20..].to_vec();
        for i in 0..10 {
            mixed.samples.push(before.samples[i]);
            mixed.samples.push(before.samples[10 + i]);
        }
        assert_eq!(mixed.orientation_runs(), None);
        mixed.group_by_orientation();
        let want: Vec<Sample> = [&before.samples[20..], &before.samples[..10], &before.samples[10..20]].concat();
        assert_eq!(mixed.samples, want);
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

    #[test]
    fn the_polish_converges_on_data_its_model_does_not_fit() {
        // silk-ward's values bent by a factor no silk-ward parameter reproduces:
        // the residuals stay large at the optimum, where Gauss–Newton alone crawls.
        let mut data = synthetic(&[0.5, 0.8, 1.5, 0.3, 0.05, 0.15, 0.35, 10.0]);
        for s in &mut data {
            s.y *= 1.0 + 0.6 * (3.0 * s.v.z.acos()).sin();
        }
        let m = model("silk-ward").unwrap();
        let ties = vec![Tie::Free; 8];
        let problem = Problem::new(Spec { model: m, ties: &ties }, &data, Channel::Y);
        let (genes, c, e) = polish::levenberg_marquardt(&problem, &[0.5; 8], 1000, polish::FINE);
        assert!(e < 300, "{e} evaluations to {c} at {genes:?}");
        // It stopped at a minimum: no gene moved alone lowers the cost.
        for j in 0..8 {
            for h in [-1e-4, 1e-4] {
                let mut g = genes.clone();
                g[j] = (g[j] + h).clamp(0.0, 1.0);
                assert!(
                    problem.cost(&g) >= c * (1.0 - 1e-9),
                    "gene {j} by {h}: {} < {c}",
                    problem.cost(&g)
                );
            }
        }
    }
}
