//! Local polish on normalised genes (within [0, 1]): Levenberg–Marquardt on the
//! residuals of the least-squares objective, with NL2SOL's secant estimate of
//! the residuals' second-order term where the model leaves them large, an
//! active set at the bounds, and periodic genes (φ0) that wrap.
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
    /// Jᵀ at `x` times the residuals at `y` (scaled as [`LeastSquares::normal`]'s
    /// Jᵀr), where it is cheap; None leaves the polish plain Gauss–Newton (no
    /// secant estimate of the residuals' second-order term).
    fn jt_residuals(&self, _x: &[f64], _y: &[f64]) -> Option<Vec<f64>> {
        None
    }
    /// Whether unknown `j` is periodic with period 1 (an angle whose range is
    /// one turn of its symmetry, as φ0's 180°): it wraps instead of meeting a bound.
    fn periodic(&self, _j: usize) -> bool {
        false
    }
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

    fn jt_residuals(&self, x: &[f64], y: &[f64]) -> Option<Vec<f64>> {
        let (mut r, mut rj, mut ry) = (Vec::new(), Vec::new(), Vec::new());
        (self.1)(x, &mut r);
        (self.1)(y, &mut ry);
        let h = 1e-7;
        Some(
            (0..self.0)
                .map(|j| {
                    let mut xj = x.to_vec();
                    xj[j] += h;
                    (self.1)(&xj, &mut rj);
                    rj.iter().zip(&r).zip(&ry).map(|((a, b), c)| (a - b) / h * c).sum()
                })
                .collect(),
        )
    }
}

/// Minimises Σ r² of `problem` from `start`, by projected Levenberg–Marquardt
/// on the normal equations the problem gives (from an analytic Jacobian, or
/// one by forward differences), with NL2SOL's secant estimate of the
/// residuals' second-order term where the problem gives
/// [`LeastSquares::jt_residuals`], using at most `max_evals` residual
/// evaluations (a Jacobian by differences costs one per unknown and one at the
/// point, an analytic one or a secant update one). Stops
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
    let periodic: Vec<bool> = (0..n).map(|j| problem.periodic(j)).collect();
    let wrap = |j: usize, v: f64| {
        if periodic[j] {
            v.rem_euclid(1.0)
        } else {
            v.clamp(0.0, 1.0)
        }
    };
    let mut lambda = 1e-3;
    let mut evals = 0;
    let mut c = f64::INFINITY;
    // The residuals' second-order term Σ r ∇²r, estimated by secant updates
    // (Dennis, Gay and Welsch's NL2SOL): where the model does not fit, the
    // residuals stay large and Gauss–Newton's JᵀJ misses the curvature they
    // add, which the damping would otherwise make up for with ever smaller steps.
    let mut second = DMatrix::<f64>::zeros(n, n);
    let mut secant = true;
    let mut last: Option<(Vec<f64>, DVector<f64>)> = None;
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
        if let (true, Some((x_old, g_old))) = (secant, last.take()) {
            match problem.jt_residuals(&x_old, &x) {
                None => secant = false,
                Some(old_jt) => {
                    evals += 1;
                    let d = DVector::from_fn(n, |j, _| {
                        let d = x[j] - x_old[j];
                        if periodic[j] { d - d.round() } else { d }
                    });
                    update_second(&mut second, &d, &(&g - &g_old), &(&g - DVector::from_vec(old_jt)));
                }
            }
        }
        // Genes at a bound that the gradient pushes outwards stay there this step.
        let held: Vec<bool> = (0..n)
            .map(|j| !periodic[j] && ((x[j] <= 0.0 && g[j] > 0.0) || (x[j] >= 1.0 && g[j] < 0.0)))
            .collect();
        loop {
            if evals >= max_evals {
                break 'outer;
            }
            if lambda > 1e12 {
                if second.iter().all(|v| *v == 0.0) {
                    break 'outer;
                }
                // The second-order term led nowhere: on with Gauss–Newton alone.
                (second, lambda) = (DMatrix::zeros(n, n), 1e-3);
            }
            let Some(step) = bounded_step(&(&a + &second), &a, &g, &x, &held, &periodic, lambda) else {
                if second.iter().any(|v| *v != 0.0) {
                    // Not positive definite with it: Gauss–Newton alone this step.
                    second.fill(0.0);
                } else {
                    lambda *= 10.0;
                }
                continue;
            };
            // A periodic gene has no bound to stop a step the normal equations
            // overstate: more than an eighth of a turn lands it on any other
            // axis, so such a step is damped instead.
            if (0..n).any(|j| periodic[j] && step[j].abs() > 0.125) {
                lambda *= 10.0;
                continue;
            }
            let trial: Vec<f64> = (0..n).map(|j| wrap(j, x[j] + step[j])).collect();
            let ct = finite(problem.cost(&trial));
            evals += 1;
            // Keep the second-order term only while it predicts the cost better
            // than Gauss–Newton alone (NL2SOL's choice between the two models).
            let sv = DVector::from_column_slice(&step);
            let (gs, sas) = (g.dot(&sv), (sv.transpose() * &a * &sv)[(0, 0)]);
            let with = 2.0 * gs + sas + (sv.transpose() * &second * &sv)[(0, 0)];
            let gauss_newton = second.iter().all(|v| *v == 0.0);
            if ((ct - c) - (2.0 * gs + sas)).abs() < ((ct - c) - with).abs() {
                second.fill(0.0);
            }
            if ct >= c && (-tolerance * c..=0.0).contains(&with) {
                // Refused, and the model the step was solved from promised a
                // fall, but less than the tolerance: more damping would
                // promise less still, so this is the minimum as far as the
                // tolerance can tell (Gauss–Newton's model is asked once more
                // if the secant's was used). Without this, a polish that has
                // converged spends a pass per tenfold of λ, up to 1e12,
                // learning it. A step the model itself says would raise the
                // cost (one the bounds or the secant term bent) is damped, as
                // any refused step.
                if gauss_newton {
                    break 'outer;
                }
                (second, lambda) = (DMatrix::zeros(n, n), 1e-3);
                continue;
            }
            if ct < c {
                let gain = (c - ct) / c.max(f64::MIN_POSITIVE);
                let moved = trial.iter().zip(&x).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                last = Some((std::mem::replace(&mut x, trial), g.clone()));
                c = ct;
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

/// The damped step from `x` that stays within [0, 1]: the solution of
/// (H + λ diag A) s = −g, where H is the Hessian's estimate and A = JᵀJ sets the
/// damping's scale. Genes in `held` do not move, and a gene the step would take
/// past a bound is put on that bound and the others solved again given its move
/// (an active set), so the step keeps the direction the equations give for the
/// genes still free, rather than being cut short gene by gene; a `periodic`
/// gene has no bound. `None` if a system is not positive definite.
fn bounded_step(
    h: &DMatrix<f64>,
    a: &DMatrix<f64>,
    g: &DVector<f64>,
    x: &[f64],
    held: &[bool],
    periodic: &[bool],
    lambda: f64,
) -> Option<Vec<f64>> {
    let n = x.len();
    // Fixed genes and the move each is given (0 for held ones).
    let mut fixed: Vec<Option<f64>> = held.iter().map(|h| h.then_some(0.0)).collect();
    loop {
        let mut m = h.clone();
        let mut rhs = -g.clone();
        for (j, d) in fixed.iter().enumerate() {
            if let Some(d) = d {
                // The fixed gene's part of each free gene's equation moves to the right-hand side.
                for i in 0..n {
                    if fixed[i].is_none() {
                        rhs[i] -= h[(i, j)] * d;
                    }
                }
            }
        }
        for j in 0..n {
            if let Some(d) = fixed[j] {
                m.row_mut(j).fill(0.0);
                m.column_mut(j).fill(0.0);
                m[(j, j)] = 1.0;
                rhs[j] = d;
            } else {
                m[(j, j)] += lambda * a[(j, j)].max(1e-12);
            }
        }
        let step = m.cholesky()?.solve(&rhs);
        let mut clipped = false;
        for j in 0..n {
            if fixed[j].is_none() && !periodic[j] && !(0.0..=1.0).contains(&(x[j] + step[j])) {
                fixed[j] = Some((x[j] + step[j]).clamp(0.0, 1.0) - x[j]);
                clipped = true;
            }
        }
        if !clipped {
            return Some(step.iter().copied().collect());
        }
    }
}

/// NL2SOL's secant update of the second-order term `s` after a step `d`, with
/// `y` the change of the gradient Jᵀr and `y2` the part of it from the change
/// of J (J_newᵀ r_new − J_oldᵀ r_new): sized down first where it overstates
/// the curvature seen along `d`, then the symmetric rank-two update that makes
/// it map `d` to `y2`. Skipped where the step shows no positive curvature.
fn update_second(s: &mut DMatrix<f64>, d: &DVector<f64>, y: &DVector<f64>, y2: &DVector<f64>) {
    let yd = y.dot(d);
    // A step this short is within the differences' noise.
    if yd <= 1e-300 || d.norm() < 1e-6 {
        return;
    }
    let sd = &*s * d;
    let dsd = d.dot(&sd);
    if dsd.abs() > 0.0 {
        let tau = (d.dot(y2).abs() / dsd.abs()).min(1.0);
        *s *= tau;
    }
    let w = y2 - &*s * d;
    *s += (&w * y.transpose() + y * w.transpose()) / yd - (y * y.transpose()) * (w.dot(d) / (yd * yd));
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

    /// One periodic unknown: r = 1 − cos 2π(x − 0.02), least at 0.02 ≡ 1.02.
    struct Turn;
    impl LeastSquares for Turn {
        fn dim(&self) -> usize {
            1
        }
        fn cost(&self, x: &[f64]) -> f64 {
            (1.0 - (2.0 * std::f64::consts::PI * (x[0] - 0.02)).cos()).powi(2)
        }
        fn normal(&self, x: &[f64], _steps: &[f64]) -> Normal {
            let t = 2.0 * std::f64::consts::PI * (x[0] - 0.02);
            let (r, j) = (1.0 - t.cos(), 2.0 * std::f64::consts::PI * t.sin());
            Normal {
                cost: r * r,
                jtj: vec![j * j],
                jtr: vec![j * r],
                evaluations: 1,
            }
        }
        fn periodic(&self, _j: usize) -> bool {
            true
        }
    }

    #[test]
    fn a_converged_polish_stops_without_damping_its_way_to_the_limit() {
        // One unknown, linear residuals that stay large at the optimum (a model that
        // cannot fit), and a start on the optimum, as a final polish starts from a
        // restart's: every step is refused, and each promises less than the
        // tolerance. Before, each refusal multiplied λ by ten up to 1e12: 18
        // evaluations here, each a pass over the data.
        let res = |x: &[f64], r: &mut Vec<f64>| {
            r.clear();
            r.extend((0..50).map(|k| x[0] - 0.3 + if k % 2 == 0 { 0.2 } else { -0.2 }));
        };
        let (x, c, e) = levenberg_marquardt(&Residuals(1, res), &[0.3], 1000, FINE);
        assert!((x[0] - 0.3).abs() < 1e-9 && (c - 50.0 * 0.04).abs() < 1e-9, "{x:?} {c}");
        assert!(e <= 4, "{e} evaluations");
    }

    #[test]
    fn a_periodic_unknown_wraps_past_its_bound_to_the_optimum() {
        let (x, c, _) = levenberg_marquardt(&Turn, &[0.9], 200, FINE);
        assert!((x[0] - 0.02).abs() < 1e-4 && c < 1e-12, "{x:?} {c}");
    }

    #[test]
    fn the_secant_term_converges_where_the_residuals_stay_large() {
        // Large residuals at the optimum, curved in the unknowns: r_k = (x0 + x1 t_k)² − y_k
        // with y far from any such curve. Gauss–Newton alone crawls here.
        let ts: Vec<f64> = (0..20).map(|k| f64::from(k) / 19.0).collect();
        let res = move |x: &[f64], r: &mut Vec<f64>| {
            r.clear();
            r.extend(ts.iter().map(|t| {
                let y = if (t * 19.0).round() as i64 % 2 == 0 { 0.9 } else { 0.1 };
                (0.2 + x[0] + 0.5 * x[1] * t).powi(2) - y
            }));
        };
        let (x, c, e) = levenberg_marquardt(&Residuals(2, res.clone()), &[0.9, 0.9], 2000, FINE);
        // The least-squares optimum, by a fine grid search around the result.
        let cost = |x: &[f64]| {
            let mut r = Vec::new();
            res(x, &mut r);
            r.iter().map(|v| v * v).sum::<f64>()
        };
        let mut best = f64::INFINITY;
        for i in -50..=50 {
            for j in -50..=50 {
                let at = |v: f64, k: i32| (v + f64::from(k) * 1e-4).clamp(0.0, 1.0);
                best = best.min(cost(&[at(x[0], i), at(x[1], j)]));
            }
        }
        assert!(c <= best * (1.0 + 1e-9), "{c} against {best} at {x:?}");
        assert!(e < 200, "{e} evaluations");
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
