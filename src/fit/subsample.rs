//! The stratified subsample a fit's global search works on.
//!
//! The GA only has to find the optimum's basin; its cost is evaluated tens of
//! thousands of times, so it works on a subsample whose size follows the
//! number of parameters, not the data. The polish of the best restart and the
//! reported metrics use every sample. Strata are the white-reference groups of
//! a measurement (one incidence at one orientation); each keeps its share,
//! spread evenly over its samples in their measured order, so every curve the
//! data hold is still seen. No randomness: the same data give the same subsample.

use std::borrow::Cow;

use super::Sample;

/// Samples per searched parameter in the GA's subsample.
pub const PER_PARAMETER: usize = 40;
/// The smallest subsample worth taking: below it the data are used whole.
pub const MIN_SAMPLES: usize = 300;

/// The white-reference group a sample belongs to: its incidence and its
/// orientation, to 0.1°. The subsample's strata and the uncertainty budget's
/// per-reference lamp term both group by it.
pub fn stratum(s: &Sample) -> (i64, i64) {
    let theta_i = s.l.z.clamp(-1.0, 1.0).acos().to_degrees();
    ((theta_i * 10.0).round() as i64, (s.orientation * 10.0).round() as i64)
}

/// How many samples the GA of a `dim`-gene problem works on.
pub fn target(dim: usize) -> usize {
    (PER_PARAMETER * dim).max(MIN_SAMPLES)
}

/// The most samples the uncertainty propagation works on: beyond it, a
/// stratified subsample stands for the data. A systematic source shifts the
/// parameters by −(JᵀJ)⁻¹Jᵀd, a ratio of two sums that the subsample estimates
/// to a fraction of a percent; the scatter part is scaled to the full count.
pub const PROPAGATED: usize = 20_000;

/// About `target` of `data`'s samples, stratified by incidence and orientation
/// (all of them when there are no more than `target`).
pub fn stratified(data: &[Sample], target: usize) -> Vec<Sample> {
    at_most(data, target).into_owned()
}

/// [`stratified`], borrowing `data` when it is no larger than `target`.
pub fn at_most(data: &[Sample], target: usize) -> Cow<'_, [Sample]> {
    if data.len() <= target {
        return Cow::Borrowed(data);
    }
    Strata::of(data).take(target)
}

/// The strata of a data set: each white-reference group's sample indices, groups
/// in the order of their first sample. Computed once, it serves subsamples of any size.
pub struct Strata<'a> {
    data: &'a [Sample],
    groups: Vec<Vec<usize>>,
}

impl<'a> Strata<'a> {
    /// The strata of `data`.
    pub fn of(data: &'a [Sample]) -> Strata<'a> {
        let mut index: rustc_hash::FxHashMap<(i64, i64), usize> = Default::default();
        let mut groups: Vec<Vec<usize>> = Vec::new();
        for (i, s) in data.iter().enumerate() {
            let next = groups.len();
            let k = *index.entry(stratum(s)).or_insert(next);
            if k == next {
                groups.push(Vec::new());
            }
            groups[k].push(i);
        }
        Strata { data, groups }
    }

    /// About `target` samples, each stratum keeping its share spread evenly over its
    /// samples (at least one), in the data's order; the data themselves when no larger.
    pub fn take(&self, target: usize) -> Cow<'a, [Sample]> {
        if self.data.len() <= target {
            return Cow::Borrowed(self.data);
        }
        let fraction = target as f64 / self.data.len() as f64;
        let mut keep: Vec<usize> = self
            .groups
            .iter()
            .flat_map(|idx| {
                let m = ((idx.len() as f64 * fraction).round() as usize).clamp(1, idx.len());
                (0..m).map(move |j| idx[((j as f64 + 0.5) * idx.len() as f64 / m as f64) as usize])
            })
            .collect();
        keep.sort_unstable();
        Cow::Owned(keep.into_iter().map(|i| self.data[i]).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::sample_directions;

    fn grid() -> Vec<Sample> {
        let mut out = Vec::new();
        for o in [0.0, 45.0, 90.0] {
            for inc in [15.0, 30.0, 45.0, 60.0] {
                for k in -40..=40 {
                    let (l, v) = sample_directions(inc, 2.0 * f64::from(k), 0.0, o);
                    out.push(Sample {
                        l,
                        v,
                        y: 0.1,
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
    fn every_stratum_keeps_its_share_spread_over_its_views() {
        let data = grid();
        let sub = stratified(&data, 240);
        assert_eq!(sub.len(), 12 * 20, "81 views per stratum, 240/972 of them is 20");
        for o in [0.0, 45.0, 90.0] {
            for inc in [15.0, 30.0, 45.0, 60.0] {
                let views: Vec<f64> = sub
                    .iter()
                    .filter(|s| s.orientation == o && (s.l.z.acos().to_degrees() - inc).abs() < 1e-6)
                    .map(|s| s.v.z.acos().to_degrees())
                    .collect();
                assert_eq!(views.len(), 20, "ψ {o} θi {inc}");
            }
        }
        assert_eq!(stratified(&data, 240), sub, "deterministic");
        assert_eq!(stratified(&data, 5000).len(), data.len());
    }
}
