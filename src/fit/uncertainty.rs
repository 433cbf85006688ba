//! Standard uncertainties of fitted parameters: the points' scatter and each
//! systematic source of the [`Budget`](super::budget::Budget), combined in quadrature.
//!
//! The fit is linearised at its optimum: with J the Jacobian of the residuals
//! r_i = ln(1 + f_i cos θi) − ln(1 + y_i cos θi) in the searched (normalised)
//! parameters, a change δr of the residuals moves the least-squares optimum by
//! δg = −J⁺ δr. The points' scatter about the fit (their noise and the model's
//! lack of fit) is the bootstrap's spread when the fit has one, else
//! s²·(JᵀJ)⁻¹ with s² the residuals' variance. Each systematic source is drawn
//! `budget.draws` times from its distribution; each draw's data (values or
//! geometry changed as the source would change them, [`Source::perturb`]) give
//! the residual change at the fitted parameters, taken to first order (central
//! differences at ±1σ), and J⁺ maps it to the parameters. J⁺ is applied as
//! (JᵀJ)⁺Jᵀ, and JᵀJ and each source's Jᵀd are summed over the data in chunks,
//! so memory does not grow with the number of samples. Parameters pinned at a bound are left out of the linearisation
//! (their value is the bound's) and reported with no uncertainty.
//!
//! Samples with weights other than 1 (an adaptive session's grid shares) are a
//! weighted least-squares fit: JᵀJ becomes JᵀWJ, a source moves the optimum by
//! −(JᵀWJ)⁺JᵀW d, and the scatter's covariance is s²·(JᵀWJ)⁺ JᵀW²J (JᵀWJ)⁺
//! with s² the weighted mean square residual over n − k degrees of freedom.

use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::Serialize;

use super::budget::{Context, Source};
use super::{Sample, Spec, Tie, from_gene, gene_slope, total_weight};
use crate::brdf::models::{Param, eval_pairs};

/// One parameter's standard uncertainty and where it comes from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParamUncertainty {
    /// Combined standard uncertainty, in the parameter's unit.
    pub u: f64,
    /// The part from the points' scatter about the fit, their noise and the
    /// model's lack of fit (the bootstrap's spread, or its linearised estimate).
    pub scatter: f64,
    /// The part from each systematic source, in [`Source::ALL`]'s order.
    pub sources: Vec<(Source, f64)>,
    /// The data cannot pin it down: it moves along a direction the residuals do
    /// not see (a singular value below 1e-6 of the largest), or its uncertainty
    /// exceeds a quarter of its search range.
    pub unidentified: bool,
}

impl ParamUncertainty {
    /// The largest contribution's name: `scatter` or a source's.
    pub fn dominant(&self) -> &'static str {
        let mut best = ("scatter", self.scatter);
        for (s, u) in &self.sources {
            if *u > best.1 {
                best = (s.name(), *u);
            }
        }
        if best.1 > 0.0 { best.0 } else { "none" }
    }
}

/// A normalised gene of parameter `q` at value `v` (the inverse of `from_gene`).
fn to_gene(q: &Param, v: f64) -> f64 {
    if q.log {
        (v / q.lo).ln() / (q.hi / q.lo).ln()
    } else {
        (v - q.lo) / (q.hi - q.lo)
    }
}

/// The residuals of `data` for model parameters `p`.
fn residuals(spec: Spec<'_>, p: &[f64], data: &[Sample]) -> Vec<f64> {
    let f = eval_pairs(spec.model, p, data.iter().map(|s| (s.l, s.v)));
    data.iter()
        .zip(f)
        .map(|(s, f)| {
            let c = s.l.z;
            (1.0 + f * c).ln() - (1.0 + s.y * c).ln()
        })
        .collect()
}

/// Standard uncertainties of `params` (a fit of `spec` to `data`, or to
/// `represents` samples of which `data` is a stratified subsample, with
/// `pinned` parameters at a bound and the bootstrap's `bootstrap_sd`, empty if
/// none), propagated from the points' scatter and from the budget of `ctx`
/// (the fitted model's [`Context`] on `data`). One entry per
/// model parameter; fixed and pinned ones have none.
#[allow(clippy::too_many_arguments)]
pub fn propagate(
    spec: Spec<'_>,
    data: &[Sample],
    represents: usize,
    params: &[f64],
    pinned: &[&str],
    bootstrap_sd: &[f64],
    ctx: &Context,
    seed: u64,
) -> Vec<ParamUncertainty> {
    let budget = &ctx.budget;
    let ps = spec.model.params();
    let zero = || ParamUncertainty {
        u: 0.0,
        scatter: 0.0,
        sources: Source::ALL.iter().map(|s| (*s, 0.0)).collect(),
        unidentified: false,
    };
    let free: Vec<usize> = spec
        .free()
        .into_iter()
        .filter(|i| !pinned.contains(&ps[*i].name))
        .collect();
    let (n, k) = (data.len(), free.len());
    if k == 0 || n <= k {
        return ps.iter().map(|_| zero()).collect();
    }
    let with_genes = |g: &[f64]| {
        let mut p = params.to_vec();
        for (j, i) in free.iter().enumerate() {
            p[*i] = from_gene(&ps[*i], g[j]);
        }
        for (i, t) in spec.ties.iter().enumerate() {
            if let Tie::Same(j) = t {
                p[i] = p[*j];
            }
        }
        p
    };
    let g0: Vec<f64> = free.iter().map(|i| to_gene(&ps[*i], params[*i])).collect();
    let active: Vec<Source> = Source::ALL.iter().copied().filter(|s| s.sigma(budget) > 0.0).collect();
    // One pass over the data in chunks, so memory stays bounded at any size:
    // each chunk's Jacobian rows (central differences in the genes; a step of
    // 1e-6 of the range is well inside any unpinned parameter's distance from
    // its bounds) and each source's first-order change of the residuals per
    // unit ξ (central differences at ±1σ) reduce to JᵀJ, Jᵀd and Σr².
    const H: f64 = 1e-6;
    const CHUNK: usize = 2048;
    let weighted = data.iter().any(|s| s.weight != 1.0);
    let refs = ctx.references;
    let slots: Vec<usize> = active
        .iter()
        .map(|s| if s.per_reference() { refs } else { 1 })
        .collect();
    let chunk_sums = |c: usize| {
        let range = c * CHUNK..((c + 1) * CHUNK).min(n);
        let part = &data[range.clone()];
        let mut acc = Sums::new(k, &slots);
        let r0 = residuals(spec, params, part);
        acc.rr = r0.iter().zip(part).map(|(r, s)| s.weight * r * r).sum();
        let jac: Vec<Vec<f64>> = (0..k)
            .map(|j| {
                let (mut up, mut down) = (g0.clone(), g0.clone());
                up[j] += H;
                down[j] -= H;
                let (a, b) = (
                    residuals(spec, &with_genes(&up), part),
                    residuals(spec, &with_genes(&down), part),
                );
                a.iter().zip(&b).map(|(a, b)| (a - b) / (2.0 * H)).collect()
            })
            .collect();
        // The rows weighted by the samples' weights: JᵀW J, JᵀW² J and JᵀW d.
        let scaled: Vec<Vec<f64>> = if weighted {
            jac.iter()
                .map(|col| col.iter().zip(part).map(|(x, s)| x * s.weight).collect())
                .collect()
        } else {
            Vec::new()
        };
        let wjac = if weighted { &scaled } else { &jac };
        for a in 0..k {
            for b in 0..k {
                acc.jtj[a * k + b] = wjac[a].iter().zip(&jac[b]).map(|(x, y)| x * y).sum();
                if weighted {
                    acc.jtwwj[a * k + b] = wjac[a].iter().zip(&wjac[b]).map(|(x, y)| x * y).sum();
                }
            }
        }
        for (si, src) in active.iter().enumerate() {
            let sigma = src.sigma(budget);
            let at = |xi: f64| -> Vec<f64> {
                let moved: Vec<Sample> = part
                    .iter()
                    .zip(range.clone())
                    .map(|(s, i)| src.perturb(s, i, xi, ctx))
                    .collect();
                residuals(spec, params, &moved)
            };
            let (up, down) = (at(sigma), at(-sigma));
            for (row, i) in range.clone().enumerate() {
                let d = (up[row] - down[row]) / (2.0 * sigma);
                // A per-reference source sums per reference; the others over all.
                let slot = if src.per_reference() { ctx.reference[i] } else { 0 };
                for (j, col) in wjac.iter().enumerate() {
                    acc.jtd[si][slot * k + j] += col[row] * d;
                }
            }
        }
        acc
    };
    // Chunks side by side, a batch at a time (bounded memory), summed in chunk
    // order so the result does not depend on the threads.
    let mut total = Sums::new(k, &slots);
    let chunks = n.div_ceil(CHUNK);
    for batch in (0..chunks).step_by(64) {
        let sums: Vec<Sums> = (batch..(batch + 64).min(chunks))
            .into_par_iter()
            .map(chunk_sums)
            .collect();
        for s in &sums {
            total.add(s);
        }
    }
    let jtj = DMatrix::from_row_slice(k, k, &total.jtj);
    let eigen = jtj.symmetric_eigen();
    let top = eigen.eigenvalues.max();
    // (JᵀJ)⁺ over the directions the data see; a singular value of J below 1e-6
    // of the largest (an eigenvalue below 1e-12 of the largest) is a blind direction.
    let mut inverse = DMatrix::<f64>::zeros(k, k);
    let mut blind = vec![0.0; k];
    for m in 0..k {
        let (l, v) = (eigen.eigenvalues[m], eigen.eigenvectors.column(m));
        if l > 1e-12 * top && l > 0.0 {
            inverse += (v * v.transpose()) / l;
        } else {
            for j in 0..k {
                blind[j] += v[j] * v[j];
            }
        }
    }
    // Genes to parameters.
    let slopes: Vec<f64> = free.iter().map(|i| gene_slope(&ps[*i], params[*i])).collect();
    let scatter: Vec<f64> = if bootstrap_sd.len() == ps.len() {
        free.iter().map(|i| bootstrap_sd[*i]).collect()
    } else {
        // JᵀJ of all the samples is about represents/n times the subsample's.
        let mut s2 = if weighted {
            // The weighted mean square residual, with the n − k degrees of freedom.
            total.rr / total_weight(data) * n as f64 / (n - k) as f64
        } else {
            total.rr / (n - k) as f64
        };
        if represents > n {
            s2 *= n as f64 / represents as f64;
        }
        // Weighted least squares: s²·(JᵀWJ)⁺ JᵀW²J (JᵀWJ)⁺, which is s²·(JᵀJ)⁺ when every weight is 1.
        let variance = if weighted {
            let meat = DMatrix::from_row_slice(k, k, &total.jtwwj);
            &inverse * meat * &inverse
        } else {
            inverse.clone()
        };
        (0..k)
            .map(|j| (s2 * variance[(j, j)]).max(0.0).sqrt() * slopes[j].abs())
            .collect()
    };
    // Each source's parameter shift per unit ξ (per reference for the lamp): −(JᵀJ)⁺ Jᵀd.
    let response = |si: usize, slot: usize| -> Vec<f64> {
        let jtd = DMatrix::from_column_slice(k, 1, &total.jtd[si][slot * k..(slot + 1) * k]);
        let g = &inverse * jtd;
        (0..k).map(|j| -g[j] * slopes[j]).collect()
    };
    let responses: Vec<Vec<Vec<f64>>> = active
        .iter()
        .enumerate()
        .map(|(si, src)| {
            (0..if src.per_reference() { refs } else { 1 })
                .map(|slot| response(si, slot))
                .collect()
        })
        .collect();
    // One generator per draw, seeded in order, so the result does not depend on threads.
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let seeds: Vec<u64> = (0..budget.draws).map(|_| rand::Rng::random(&mut rng)).collect();
    // Per draw, per source: the parameter shift.
    let shifts: Vec<Vec<Vec<f64>>> = seeds
        .par_iter()
        .map(|seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(*seed);
            active
                .iter()
                .zip(&responses)
                .map(|(src, per_slot)| {
                    let sigma = src.sigma(budget);
                    let mut shift = vec![0.0; k];
                    for r in per_slot {
                        let z: f64 = StandardNormal.sample(&mut rng);
                        for j in 0..k {
                            shift[j] += sigma * z * r[j];
                        }
                    }
                    shift
                })
                .collect()
        })
        .collect();
    let draws = shifts.len().max(1) as f64;
    let mut out: Vec<ParamUncertainty> = ps.iter().map(|_| zero()).collect();
    for (j, i) in free.iter().enumerate() {
        let mut sources: Vec<(Source, f64)> = Source::ALL.iter().map(|s| (*s, 0.0)).collect();
        for (a, src) in active.iter().enumerate() {
            let ms = shifts.iter().map(|d| d[a][j].powi(2)).sum::<f64>() / draws;
            if let Some(e) = sources.iter_mut().find(|e| e.0 == *src) {
                e.1 = ms.sqrt();
            }
        }
        // The sources act together in each draw: their joint spread is the systematic part.
        let joint = shifts
            .iter()
            .map(|d| d.iter().map(|s| s[j]).sum::<f64>().powi(2))
            .sum::<f64>()
            / draws;
        let u = (scatter[j].powi(2) + joint).sqrt();
        out[*i] = ParamUncertainty {
            u,
            scatter: scatter[j],
            sources,
            unidentified: blind[j] > 0.1 || u / slopes[j].abs() > 0.25,
        };
    }
    for (i, t) in spec.ties.iter().enumerate() {
        if let Tie::Same(j) = t {
            out[i] = out[*j].clone();
        }
    }
    out
}

/// The systematic standard uncertainty of each measured value (f_r, sr⁻¹), per
/// source in [`Source::ALL`]'s order: the change a one-σ value of the source
/// makes to it, to first order. A geometry source (an axis zero, a per-reference
/// lamp value aside) changes a value through the BRDF's slope, which only a
/// model can give: `m` at `p`, normally the best fit, with `ctx` its [`Context`] on `data`.
pub fn value_uncertainty(
    m: &dyn crate::brdf::models::Model,
    p: &[f64],
    data: &[Sample],
    ctx: &Context,
) -> Vec<(Source, Vec<f64>)> {
    let budget = &ctx.budget;
    let at = eval_pairs(m, p, data.iter().map(|s| (s.l, s.v)));
    Source::ALL
        .iter()
        .map(|src| {
            let sigma = src.sigma(budget);
            if sigma == 0.0 {
                return (*src, vec![0.0; data.len()]);
            }
            let moved = data.iter().enumerate().map(|(i, s)| src.perturb(s, i, sigma, ctx));
            let u = if src.turns_directions() {
                let f = eval_pairs(m, p, moved.map(|s| (s.l, s.v)));
                f.iter().zip(&at).map(|(a, b)| (a - b).abs()).collect()
            } else {
                moved.zip(data).map(|(a, b)| (a.y - b.y).abs()).collect()
            };
            (*src, u)
        })
        .collect()
}

/// The relative RMS over `data` of each source's [`value_uncertainty`]: how much
/// each moves the measured values, as a fraction of them.
pub fn value_uncertainty_rms(per_source: &[(Source, Vec<f64>)], data: &[Sample]) -> Vec<(Source, f64)> {
    per_source
        .iter()
        .map(|(s, u)| {
            let (sum, n) = u
                .iter()
                .zip(data)
                .filter(|(_, d)| d.y > 0.0)
                .fold((0.0, 0usize), |(a, n), (u, d)| (a + (u / d.y).powi(2), n + 1));
            (*s, (sum / n.max(1) as f64).sqrt())
        })
        .collect()
}

/// What one chunk of the data contributes to the linearisation.
struct Sums {
    /// JᵀWJ, row-major, k × k (W the samples' weights).
    jtj: Vec<f64>,
    /// JᵀW²J, row-major, k × k; zeros when every weight is 1.
    jtwwj: Vec<f64>,
    /// Per active source, Jᵀd per slot (one slot, or one per reference), k each.
    jtd: Vec<Vec<f64>>,
    /// Σ w r².
    rr: f64,
}

impl Sums {
    /// Zeros for `k` genes and sources with `slots` slots each.
    fn new(k: usize, slots: &[usize]) -> Sums {
        Sums {
            jtj: vec![0.0; k * k],
            jtwwj: vec![0.0; k * k],
            jtd: slots.iter().map(|s| vec![0.0; k * s.max(&1)]).collect(),
            rr: 0.0,
        }
    }

    fn add(&mut self, o: &Sums) {
        self.jtj.iter_mut().zip(&o.jtj).for_each(|(a, b)| *a += b);
        self.jtwwj.iter_mut().zip(&o.jtwwj).for_each(|(a, b)| *a += b);
        for (a, b) in self.jtd.iter_mut().zip(&o.jtd) {
            a.iter_mut().zip(b).for_each(|(a, b)| *a += b);
        }
        self.rr += o.rr;
    }
}
