//! Each row's share of a plan's grid: the weights that make a fit of an
//! adaptive session's rows estimate the fit of the whole grid.
//!
//! An adaptive sweep measures the grid unevenly: densely where its rounds put
//! points, sparsely elsewhere. A model that fits the sample within the noise
//! is found wherever the rows lie, but one that does not (every model on
//! woven cloth) ends where the rows put their weight, so an uneven sample
//! drags its fit away from the full grid's. Weighting each row by the number
//! of grid points it is the nearest row to (its Voronoi cell on the grid)
//! makes the weighted objective a quadrature of the full grid's objective.
//! Pure: a plan and samples in, weights out.

use crate::fit::{MAX_THETA_TOLERANCE_DEG, Sample};
use crate::sweep::plan::Plan;
use crate::units::{Vec3, sample_directions};

/// The samples' shares of a grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Shares {
    /// Each sample's weight, in order.
    pub weights: Vec<f64>,
    /// The grid's points within the θ limit, which the weights share.
    pub grid_points: usize,
}

/// The weight of each of `samples` (in order): the number of the points of
/// `plan`'s grid to which it is the nearest sample, scaled so the weights'
/// mean is 1. Distances are between the samples' sample-frame directions
/// (|ΔL|² + |ΔV|², which on an in-plane grid is the incidence and view steps
/// in radians), within one orientation. A grid point equally near several
/// samples is shared among them; grid points beyond `max_theta_deg` (left out
/// of the fit as the samples are) and at an orientation without samples count
/// for none. All ones when no grid point has a sample.
pub fn grid_shares(plan: &Plan, samples: &[Sample], max_theta_deg: f64) -> Shares {
    let mut count = vec![0.0; samples.len()];
    let mut grid_points = 0;
    let limit = (max_theta_deg + MAX_THETA_TOLERANCE_DEG).to_radians().cos();
    let same = |a: f64, b: f64| {
        let d = (a - b).rem_euclid(360.0);
        !(1e-6..=360.0 - 1e-6).contains(&d)
    };
    let mut nearest: Vec<usize> = Vec::new();
    for step in &plan.steps {
        let [inc, rcv, tilt, rot] = step.point.pose();
        let (l, v) = sample_directions(inc, rcv, tilt, rot);
        if l.z < limit || v.z < limit {
            continue;
        }
        grid_points += 1;
        let mut best = f64::INFINITY;
        nearest.clear();
        for (i, s) in samples.iter().enumerate() {
            if !same(s.orientation, step.point.orientation) {
                continue;
            }
            let d = gap(s.l, l) + gap(s.v, v);
            // Ties within rounding of the read-back poses are shared.
            if d < best - 1e-12 {
                best = d;
                nearest.clear();
                nearest.push(i);
            } else if d <= best + 1e-12 {
                nearest.push(i);
            }
        }
        for &i in &nearest {
            count[i] += 1.0 / nearest.len() as f64;
        }
    }
    let total: f64 = count.iter().sum();
    let weights = if total > 0.0 {
        let scale = samples.len() as f64 / total;
        count.iter().map(|c| c * scale).collect()
    } else {
        vec![1.0; samples.len()]
    };
    Shares { weights, grid_points }
}

/// |a − b|².
fn gap(a: Vec3, b: Vec3) -> f64 {
    let d = a.plus(b.scale(-1.0));
    d.dot(d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::plan::SweepConfig;

    fn at(orientation: f64, inc: f64, rcv: f64) -> Sample {
        let (l, v) = sample_directions(inc, rcv, 0.0, orientation);
        Sample {
            l,
            v,
            y: 0.1,
            orientation,
            xyz: None,
            weight: 1.0,
        }
    }

    #[test]
    fn every_row_of_the_full_grid_weighs_the_same_and_a_lone_row_takes_its_neighbours_shares() {
        let cfg = SweepConfig::default();
        let plan = cfg.plan().unwrap();
        let kept = |p: &crate::sweep::plan::Point| p.inc <= 80.0 && p.rcv.abs() <= 80.0;
        let full: Vec<Sample> = plan
            .steps
            .iter()
            .filter(|s| kept(&s.point))
            .map(|s| at(s.point.orientation, s.point.inc, s.point.rcv))
            .collect();
        let w = grid_shares(&plan, &full, 80.0).weights;
        assert!(w.iter().all(|w| (w - 1.0).abs() < 1e-12), "{:?}", &w[..5]);

        // Every other row of one run of views, the rest of the grid whole: the
        // rows left stand for themselves and, shared, for the holes beside them.
        let first = plan.steps[0].point;
        let run = |s: &Sample| s.orientation == first.orientation && (s.l.z - full[0].l.z).abs() < 1e-12;
        let sparse: Vec<Sample> = full
            .iter()
            .enumerate()
            .filter(|(i, s)| !run(s) || i % 2 == 0)
            .map(|(_, s)| *s)
            .collect();
        let w = grid_shares(&plan, &sparse, 80.0).weights;
        let mean = w.iter().sum::<f64>() / w.len() as f64;
        assert!((mean - 1.0).abs() < 1e-12);
        type Weights = Vec<(usize, f64)>;
        let (in_run, rest): (Weights, Weights) = w.iter().copied().enumerate().partition(|(i, _)| run(&sparse[*i]));
        let unit = rest[0].1;
        assert!(rest.iter().all(|(_, w)| (w - unit).abs() < 1e-12));
        // The run's rows hold its every point between them; inside it each
        // holds itself and a half of the hole on each side (but beside the gap
        // the source's occlusion leaves, where a hole is nearer one side).
        let run_len = full.iter().filter(|s| run(s)).count() as f64;
        let held: f64 = in_run.iter().map(|(_, w)| w / unit).sum();
        assert!((held - run_len).abs() < 1e-9, "{held} of {run_len}");
        let inner: Vec<f64> = in_run[2..in_run.len() - 2].iter().map(|(_, w)| w / unit).collect();
        let halves = inner.iter().filter(|r| (*r - 2.0).abs() < 1e-9).count();
        assert!(inner.len() > 10 && halves + 2 >= inner.len(), "{inner:?}");
    }

    #[test]
    fn grid_points_past_the_limit_or_at_an_orientation_without_rows_count_for_none() {
        let cfg = SweepConfig::default();
        let plan = cfg.plan().unwrap();
        // One row at one orientation: every grid point there within 80° is its.
        let one = grid_shares(&plan, &[at(plan.steps[0].point.orientation, 30.0, 10.0)], 80.0);
        assert_eq!(one.weights, vec![1.0]);
        // Two rows, one per orientation, take their orientations' grids' sizes.
        let (a, b) = (plan.orientations[0], plan.orientations[1]);
        let w = grid_shares(&plan, &[at(a, 30.0, 10.0), at(b, 30.0, 10.0)], 80.0).weights;
        let n = |o: f64| {
            plan.steps
                .iter()
                .filter(|s| s.point.orientation == o && s.point.inc <= 80.0 && s.point.rcv.abs() <= 80.0)
                .count() as f64
        };
        let want = 2.0 * n(a) / (n(a) + n(b));
        assert!((w[0] - want).abs() < 1e-12, "{w:?} against {want}");
        // The grid past 80° counts for no one: every orientation's points within it.
        let all: f64 = plan.orientations.iter().map(|o| n(*o)).sum();
        assert_eq!(one.grid_points as f64, all);
        let within_60 = grid_shares(&plan, &[at(a, 30.0, 10.0)], 60.0).grid_points;
        assert!(within_60 > 0 && within_60 < one.grid_points);
        assert!(grid_shares(&plan, &[], 80.0).weights.is_empty());
    }
}
