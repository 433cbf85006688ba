//! Which colour channels a fit uses: Y alone, or X, Y and Z with one lobe
//! shape and an albedo per channel (colour lives in the albedos; the lobe's
//! shape is the same at every wavelength for a dielectric such as silk).

use serde::{Deserialize, Serialize};

use super::{Metrics, Normal, Prepared, Sample, Spec, Tie, Value, from_gene, gene_slope};
use crate::fit::polish::LeastSquares;

/// The channels a fit is made to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Channel {
    /// The luminance channel, brdf_Y.
    #[default]
    Y,
    /// X, Y and Z: shared shape, per-channel albedos.
    #[serde(rename = "XYZ")]
    Xyz,
}

/// Parameters that scale a model's terms linearly: each has its own value per channel
/// in an XYZ fit. Every other parameter describes the shape and is shared.
pub const ALBEDOS: &[&str] = &["rho_d", "rho_s", "ks", "rho"];

/// The per-channel result of an XYZ fit.
#[derive(Debug, Clone, PartialEq)]
pub struct XyzFit {
    /// Full parameters of the X, Y and Z channels (shape shared, albedos per channel).
    pub params: [Vec<f64>; 3],
    /// Metrics of each channel.
    pub metrics: [Metrics; 3],
}

/// What a fit searches: a model with its ties and the data of each channel, as a
/// cost of normalised genes. The first genes are the spec's free parameters (the Y
/// channel's values); an XYZ fit appends the free albedos of X, then of Z.
pub(crate) struct Problem<'a> {
    pub spec: Spec<'a>,
    free: usize,
    albedos: Vec<usize>,
    channels: Vec<Prepared<'a>>,
}

impl<'a> Problem<'a> {
    /// The problem of fitting `spec` to `data` in `channel`. An XYZ fit needs every
    /// sample's tristimulus values; samples without them count as zero there.
    pub fn new(spec: Spec<'a>, data: &'a [Sample], channel: Channel) -> Problem<'a> {
        let free = spec.ties.iter().filter(|t| **t == Tie::Free).count();
        let (albedos, channels) = match channel {
            Channel::Y => (Vec::new(), vec![Prepared::new(data)]),
            Channel::Xyz => (
                spec.model
                    .params()
                    .iter()
                    .enumerate()
                    .filter(|(i, p)| spec.ties[*i] == Tie::Free && ALBEDOS.contains(&p.name))
                    .map(|(i, _)| i)
                    .collect(),
                (0..3).map(|c| Prepared::with_value(data, Value::Xyz(c))).collect(),
            ),
        };
        Problem {
            spec,
            free,
            albedos,
            channels,
        }
    }

    /// True for an XYZ fit.
    pub fn is_xyz(&self) -> bool {
        self.channels.len() == 3
    }

    /// Genes of this problem that start from a Y fit's genes: X and Z take Y's albedos.
    pub fn extend(&self, y_genes: &[f64]) -> Vec<f64> {
        let mut g = y_genes[..self.free.min(y_genes.len())].to_vec();
        if self.is_xyz() {
            // An albedo's gene among the free genes is its rank among the free parameters.
            let pos = |i: usize| self.spec.ties[..i].iter().filter(|t| **t == Tie::Free).count();
            for _ in 0..2 {
                g.extend(self.albedos.iter().map(|i| y_genes[pos(*i)]));
            }
        }
        g
    }

    /// Number of genes.
    pub fn dim(&self) -> usize {
        self.free + (self.channels.len() - 1) * self.albedos.len()
    }

    /// Index of the Y channel among the channels.
    fn y(&self) -> usize {
        if self.channels.len() == 3 { 1 } else { 0 }
    }

    /// Full parameters of channel `c` (an index into the channels) from genes.
    fn channel_params(&self, genes: &[f64], c: usize) -> Vec<f64> {
        let mut p = self.spec.params(&genes[..self.free.min(genes.len())]);
        if c != self.y() {
            let ps = self.spec.model.params();
            let offset = self.free + if c == 0 { 0 } else { self.albedos.len() };
            for (k, i) in self.albedos.iter().enumerate() {
                p[*i] = from_gene(&ps[*i], genes[offset + k]);
            }
        }
        p
    }

    /// How channel `c`'s parameters `p` move with the genes: (parameter, gene,
    /// d parameter / d gene) for each parameter a gene sets, ties included.
    fn gene_map(&self, p: &[f64], c: usize) -> Vec<(usize, usize, f64)> {
        let ps = self.spec.model.params();
        let mut gene: Vec<Option<usize>> = vec![None; ps.len()];
        let mut next = 0;
        for (i, t) in self.spec.ties.iter().enumerate() {
            if *t == Tie::Free {
                gene[i] = Some(next);
                next += 1;
            }
        }
        if c != self.y() {
            let offset = self.free + if c == 0 { 0 } else { self.albedos.len() };
            for (k, i) in self.albedos.iter().enumerate() {
                gene[*i] = Some(offset + k);
            }
        }
        for (i, t) in self.spec.ties.iter().enumerate() {
            if let Tie::Same(j) = t {
                gene[i] = gene[*j];
            }
        }
        (0..ps.len())
            .filter_map(|i| gene[i].map(|j| (i, j, gene_slope(&ps[i], p[i]))))
            .collect()
    }

    /// The Y channel's full parameters.
    pub fn params(&self, genes: &[f64]) -> Vec<f64> {
        self.channel_params(genes, self.y())
    }

    /// The X, Y and Z parameters of an XYZ fit (None for a Y fit).
    pub fn xyz_params(&self, genes: &[f64]) -> Option<[Vec<f64>; 3]> {
        (self.channels.len() == 3).then(|| [0, 1, 2].map(|c| self.channel_params(genes, c)))
    }

    /// The objective: the sum over channels of each channel's log metric.
    pub fn cost(&self, genes: &[f64]) -> f64 {
        let m = self.spec.model;
        (0..self.channels.len())
            .map(|c| self.channels[c].log_metric(m, &self.channel_params(genes, c)))
            .sum()
    }
}

impl LeastSquares for Problem<'_> {
    fn dim(&self) -> usize {
        Problem::dim(self)
    }

    fn cost(&self, genes: &[f64]) -> f64 {
        Problem::cost(self, genes)
    }

    fn normal(&self, genes: &[f64], steps: &[f64]) -> Normal {
        // The model's gradient where it has one: one evaluation, not one per gene.
        let analytic: Option<Vec<Normal>> = (0..self.channels.len())
            .map(|c| {
                let p = self.channel_params(genes, c);
                let map = self.gene_map(&p, c);
                self.channels[c].normal_analytic(self.spec.model, &p, &map, genes.len())
            })
            .collect();
        if let Some(parts) = analytic {
            let mut total = Normal::zeros(genes.len());
            for n in &parts {
                total.add(n);
            }
            total.evaluations = 1;
            return total;
        }
        self.normal_by_differences(genes, steps)
    }

    fn jt_residuals(&self, x: &[f64], y: &[f64]) -> Option<Vec<f64>> {
        let mut total = vec![0.0; x.len()];
        for c in 0..self.channels.len() {
            let (p, q) = (self.channel_params(x, c), self.channel_params(y, c));
            let map = self.gene_map(&p, c);
            let part = self.channels[c].jt_residuals(self.spec.model, &p, &q, &map, x.len())?;
            total.iter_mut().zip(&part).for_each(|(t, v)| *t += v);
        }
        Some(total)
    }

    fn periodic(&self, j: usize) -> bool {
        // The free parameters come first, in the model's order.
        j < self.free
            && self
                .spec
                .model
                .params()
                .iter()
                .zip(self.spec.ties)
                .filter(|(_, t)| **t == Tie::Free)
                .nth(j)
                .is_some_and(|(q, _)| super::periodic(q))
    }
}

impl Problem<'_> {
    /// [`LeastSquares::normal`] by forward differences of steps `steps`, whatever the model.
    pub fn normal_by_differences(&self, genes: &[f64], steps: &[f64]) -> Normal {
        let mut total = Normal::zeros(genes.len());
        for c in 0..self.channels.len() {
            let columns: Vec<(Vec<f64>, f64)> = steps
                .iter()
                .enumerate()
                .map(|(j, h)| {
                    let mut g = genes.to_vec();
                    g[j] += h;
                    (self.channel_params(&g, c), *h)
                })
                .collect();
            total.add(&self.channels[c].normal(self.spec.model, &self.channel_params(genes, c), &columns));
        }
        total.evaluations = genes.len() + 1;
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::brdf::models::model;
    use crate::units::Vec3;

    #[test]
    fn the_analytic_normal_equations_equal_the_differences_with_ties_and_channels() {
        let m = model("silk-ward").unwrap();
        let p = [0.4, 0.9, 1.0, 0.2, 0.08, 0.2, 0.3, 5.0];
        let data: Vec<Sample> = (0..300)
            .map(|i| {
                let f = f64::from(i);
                let (l, v) = (
                    Vec3::from_polar_deg(5.0 + (f * 7.3) % 70.0, (f * 37.0) % 360.0),
                    Vec3::from_polar_deg(5.0 + (f * 3.1) % 75.0, (f * 101.0) % 360.0),
                );
                let y = m.eval(&p, l, v) * (1.0 + 0.05 * (f * 0.7).sin());
                Sample {
                    l,
                    v,
                    y,
                    orientation: 0.0,
                    xyz: Some([0.9 * y, y, 0.7 * y]),
                    weight: 1.0,
                }
            })
            .collect();
        for (ties, channel) in [
            (vec![Tie::Free; 8], Channel::Y),
            (crate::fit::isotropic_ties(m), Channel::Xyz),
        ] {
            let problem = Problem::new(Spec { model: m, ties: &ties }, &data, channel);
            let genes: Vec<f64> = (0..problem.dim())
                .map(|j| 0.2 + 0.6 * ((j as f64) * 0.37).fract())
                .collect();
            let steps = vec![1e-7; genes.len()];
            let (a, d) = (
                problem.normal(&genes, &steps),
                problem.normal_by_differences(&genes, &steps),
            );
            assert_eq!((a.evaluations, d.evaluations), (1, genes.len() + 1));
            assert!(
                (a.cost / d.cost - 1.0).abs() < 1e-12,
                "{channel:?}: {} vs {}",
                a.cost,
                d.cost
            );
            let close = |x: f64, y: f64, scale: f64| (x - y).abs() <= 1e-4 * scale;
            let top = d.jtj.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let gtop = d.jtr.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for (x, y) in a.jtj.iter().zip(&d.jtj) {
                assert!(close(*x, *y, top), "{channel:?} JᵀJ: {x} vs {y}");
            }
            for (x, y) in a.jtr.iter().zip(&d.jtr) {
                assert!(close(*x, *y, gtop), "{channel:?} Jᵀr: {x} vs {y}");
            }
        }
    }
}
