//! Local polish on normalised genes (within [0, 1]): Levenberg–Marquardt on the
//! residuals of the least-squares objective.
//!
//! The Levenberg–Marquardt is written here rather than taken from the
//! `levenberg-marquardt` crate because the genes are bounded: a gene at a bound
//! whose gradient points outwards is held there for the step (a projected
//! method), which an unconstrained solver cannot do without a change of
//! variables that flattens the cost at the very bounds where fits end.

use nalgebra::{DMatrix, DVector};

use super::Normal;

/// The relative gain below which a final polish stops.
pub const FINE: f64 = 1e-10;
/// The relative gain below which a restart's polish stops: restarts are only
/// compared, and the best is polished again to [`FINE`].
pub const COARSE: f64 = 1e-6;

/// A least-squares problem in bounded unknowns (genes in [0, 1]): Σ r² and the
/// normal equations of its residuals r, without ever holding the Jacobian, so
/// the data behind r may be of any size.
pub trait LeastSquares: Sync {
    /// Number of unknowns.
    fn dim(&self) -> usize;
    /// Σ r² at `x`.
    fn cost(&self, x: &[f64]) -> f64;
    /// Σ r², JᵀJ and Jᵀr at `x`, column j of J by the forward difference of step `steps[j]`.
    fn normal(&self, x: &[f64], steps: &[f64]) -> Normal;
}

/// Residuals a closure writes, as a [`LeastSquares`] problem (small problems, tests).
pub struct Residuals<F>(pub usize, pub F);

impl<F: Fn(&[f64], &mut Vec<f64>) + Sync> LeastSquares for Residuals<F> {
    fn dim(&self) -> usize {
        self.0
    }

    fn cost(&self, x: &[f64]) -> f64 {
        let mut r = Vec::new();
        (self.1)(x, &mut r);
        r.iter().map(|v| v * v).sum()
    }

    fn normal(&self, x: &[f64], steps: &[f64]) -> Normal {
        let k = steps.len();
        let (mut r, mut rj) = (Vec::new(), Vec::new());
        (self.1)(x, &mut r);
        let mut cols = Vec::with_capacity(k);
        for (j, h) in steps.iter().enumerate() {
            let mut xj = x.to_vec();
            xj[j] += h;
            (self.1)(&xj, &mut rj);
            cols.push(rj.iter().zip(&r).map(|(a, b)| (a - b) / h).collect::<Vec<f64>>());
        }
        let mut n = Normal::zeros(k);
        n.evaluations = k + 1;
        n.cost = r.iter().map(|v| v * v).sum();
        for a in 0..k {
            n.jtr[a] = cols[a].iter().zip(&r).map(|(c, r)| c * r).sum();
            for b in 0..k {
                n.jtj[a * k + b] = cols[a].iter().zip(&cols[b]).map(|(x, y)| x * y).sum();
            }
        }
        n
    }
}

/// Minimises Σ r² of `problem` from `start`, by projected Levenberg–Marquardt
/// with a forward-difference Jacobian, using at most `max_evals` residual
/// evaluations (a Jacobian costs one per unknown and one at the point). Stops
/// when a step lowers the cost by less than the relative `tolerance`, or the
/// damping grows past any useful step. Returns the best point, its cost and the
/// evaluations used.
pub fn levenberg_marquardt(
    problem: &impl LeastSquares,
    start: &[f64],
    max_evals: usize,
    tolerance: f64,
) -> (Vec<f64>, f64, usize) {
    levenberg_marquardt_traced(problem, start, max_evals, tolerance, &mut Vec::new())
}

/// [`levenberg_marquardt`], pushing onto `trace` the cost at the start and after each accepted step.
pub fn levenberg_marquardt_traced(
    problem: &impl LeastSquares,
    start: &[f64],
    max_evals: usize,
    tolerance: f64,
    trace: &mut Vec<f64>,
) -> (Vec<f64>, f64, usize) {
    let n = problem.dim();
    let finite = |c: f64| if c.is_finite() { c } else { f64::INFINITY };
    let mut x: Vec<f64> = start.iter().map(|v| v.clamp(0.0, 1.0)).collect();
    if n == 0 {
        return (x.clone(), finite(problem.cost(&x)), 1);
    }
    let mut lambda = 1e-3;
    let mut evals = 0;
    let mut c = f64::INFINITY;
    'outer: while evals + n + 1 < max_evals.max(n + 2) {
        // Forward differences, stepping inwards at an upper bound.
        let steps: Vec<f64> = x.iter().map(|v| if v + 1e-7 <= 1.0 { 1e-7 } else { -1e-7 }).collect();
        let normal = problem.normal(&x, &steps);
        evals += normal.evaluations.max(1);
        c = finite(normal.cost);
        if !c.is_finite() {
            break;
        }
        if trace.is_empty() {
            trace.push(c);
        }
        let a = DMatrix::from_row_slice(n, n, &normal.jtj);
        let g = DVector::from_column_slice(&normal.jtr);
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
            let ct = finite(problem.cost(&trial));
            evals += 1;
            if ct < c {
                let gain = (c - ct) / c.max(f64::MIN_POSITIVE);
                let moved = trial.iter().zip(&x).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                (x, c) = (trial, ct);
                trace.push(c);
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
    fn the_trace_falls_from_the_start_to_the_final_cost() {
        let p = Residuals(2, |x: &[f64], r: &mut Vec<f64>| {
            r.clear();
            r.extend([10.0 * (x[1] - x[0] * x[0]), 0.4 - x[0]]);
        });
        let mut trace = Vec::new();
        let (_, c, _) = levenberg_marquardt_traced(&p, &[0.9, 0.9], 1000, 1e-12, &mut trace);
        assert!(trace.len() > 2, "{trace:?}");
        assert!(trace.windows(2).all(|w| w[1] < w[0]), "{trace:?}");
        assert_eq!(*trace.last().unwrap(), c);
    }

    #[test]
    fn levenberg_marquardt_solves_rosenbrock_and_stops_at_a_bound() {
        // Rosenbrock as residuals: 10(x1 − x0²), (0.4 − x0) → minimum at (0.4, 0.16).
        let res = |x: &[f64], out: &mut Vec<f64>| {
            out.clear();
            out.extend([10.0 * (x[1] - x[0] * x[0]), 0.4 - x[0]]);
        };
        let (x, c, e) = levenberg_marquardt(&Residuals(2, res), &[0.9, 0.1], 500, FINE);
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
        let (x, c, _) = levenberg_marquardt(&Residuals(2, res), &[0.2, 0.9], 200, FINE);
        assert!(
            (x[0] - 1.0).abs() < 1e-12 && (x[1] - 0.5).abs() < 1e-9 && (c - 0.25).abs() < 1e-9,
            "{x:?} {c}"
        );
    }
}
