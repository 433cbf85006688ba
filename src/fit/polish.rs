//! Local polish on normalised genes (within [0, 1]): Levenberg–Marquardt on the
//! residuals of the least-squares objective.
//!
//! The Levenberg–Marquardt is written here rather than taken from the
//! `levenberg-marquardt` crate because the genes are bounded: a gene at a bound
//! whose gradient points outwards is held there for the step (a projected
//! method), which an unconstrained solver cannot do without a change of
//! variables that flattens the cost at the very bounds where fits end.

use nalgebra::{DMatrix, DVector};

/// The relative gain below which a final polish stops.
pub const FINE: f64 = 1e-10;
/// The relative gain below which a restart's polish stops: restarts are only
/// compared, and the best is polished again to [`FINE`].
pub const COARSE: f64 = 1e-6;

/// Minimises Σ r² of the residuals `residuals` writes, from `start`, by
/// projected Levenberg–Marquardt with a forward-difference Jacobian, using at
/// most `max_evals` residual evaluations. Stops when a step lowers the cost by
/// less than the relative `tolerance`, or the damping grows past any useful
/// step. Returns the best point, its cost and the evaluations used.
pub fn levenberg_marquardt(
    residuals: &(impl Fn(&[f64], &mut Vec<f64>) + Sync),
    start: &[f64],
    max_evals: usize,
    tolerance: f64,
) -> (Vec<f64>, f64, usize) {
    let n = start.len();
    let cost_of = |r: &[f64]| {
        let c: f64 = r.iter().map(|v| v * v).sum();
        if c.is_finite() { c } else { f64::INFINITY }
    };
    let mut x: Vec<f64> = start.iter().map(|v| v.clamp(0.0, 1.0)).collect();
    let mut r = Vec::new();
    residuals(&x, &mut r);
    let mut c = cost_of(&r);
    let mut evals = 1;
    if n == 0 || !c.is_finite() {
        return (x, c, evals);
    }
    let mut lambda = 1e-3;
    let mut rj = Vec::new();
    'outer: while evals + n < max_evals {
        // Forward differences, stepping inwards at an upper bound.
        let mut jac = DMatrix::<f64>::zeros(r.len(), n);
        for j in 0..n {
            let h = if x[j] + 1e-7 <= 1.0 { 1e-7 } else { -1e-7 };
            let mut xj = x.clone();
            xj[j] += h;
            residuals(&xj, &mut rj);
            for (i, (a, b)) in rj.iter().zip(&r).enumerate() {
                jac[(i, j)] = (a - b) / h;
            }
        }
        evals += n;
        let rv = DVector::from_column_slice(&r);
        let a = jac.tr_mul(&jac);
        let g = jac.tr_mul(&rv);
        // Genes at a bound that the gradient pushes outwards stay there this step.
        let held: Vec<bool> = (0..n)
            .map(|j| (x[j] <= 0.0 && g[j] > 0.0) || (x[j] >= 1.0 && g[j] < 0.0))
            .collect();
        loop {
            if evals >= max_evals || lambda > 1e12 {
                break 'outer;
            }
            let mut m = a.clone();
            for j in 0..n {
                if held[j] {
                    m.row_mut(j).fill(0.0);
                    m.column_mut(j).fill(0.0);
                    m[(j, j)] = 1.0;
                } else {
                    m[(j, j)] += lambda * a[(j, j)].max(1e-12);
                }
            }
            let rhs = DVector::from_fn(n, |j, _| if held[j] { 0.0 } else { -g[j] });
            let Some(step) = m.cholesky().map(|ch| ch.solve(&rhs)) else {
                lambda *= 10.0;
                continue;
            };
            let trial: Vec<f64> = (0..n).map(|j| (x[j] + step[j]).clamp(0.0, 1.0)).collect();
            let mut rt = Vec::new();
            residuals(&trial, &mut rt);
            evals += 1;
            let ct = cost_of(&rt);
            if ct < c {
                let gain = (c - ct) / c.max(f64::MIN_POSITIVE);
                let moved = trial.iter().zip(&x).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                (x, r, c) = (trial, rt, ct);
                lambda = (lambda / 10.0).max(1e-12);
                if gain < tolerance || moved < 1e-12 {
                    break 'outer;
                }
                break;
            }
            lambda *= 10.0;
        }
    }
    (x, c, evals)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levenberg_marquardt_solves_rosenbrock_and_stops_at_a_bound() {
        // Rosenbrock as residuals: 10(x1 − x0²), (0.4 − x0) → minimum at (0.4, 0.16).
        let res = |x: &[f64], out: &mut Vec<f64>| {
            out.clear();
            out.extend([10.0 * (x[1] - x[0] * x[0]), 0.4 - x[0]]);
        };
        let (x, c, e) = levenberg_marquardt(&res, &[0.9, 0.1], 500, FINE);
        assert!(
            c < 1e-20 && (x[0] - 0.4).abs() < 1e-9 && (x[1] - 0.16).abs() < 1e-9,
            "{x:?} {c} {e}"
        );
        assert!(e < 200, "{e} evaluations");
        // The unconstrained minimum (1.5, 0.5) lies beyond x0's bound: it ends at x0 = 1.
        let res = |x: &[f64], out: &mut Vec<f64>| {
            out.clear();
            out.extend([x[0] - 1.5, x[1] - 0.5]);
        };
        let (x, c, _) = levenberg_marquardt(&res, &[0.2, 0.9], 200, FINE);
        assert!(
            (x[0] - 1.0).abs() < 1e-12 && (x[1] - 0.5).abs() < 1e-9 && (c - 0.25).abs() < 1e-9,
            "{x:?} {c}"
        );
    }
}
