//! Nelder–Mead local polish on normalised genes (clipped to [0, 1]).

/// Minimises `cost` from `start` with at most `max_evals` evaluations; returns
/// the best point, its cost and the evaluations used.
pub fn nelder_mead(cost: &(impl Fn(&[f64]) -> f64 + Sync), start: &[f64], max_evals: usize) -> (Vec<f64>, f64, usize) {
    let n = start.len();
    let clip = |x: Vec<f64>| x.into_iter().map(|v| v.clamp(0.0, 1.0)).collect::<Vec<f64>>();
    let f = |x: &[f64]| {
        let c = cost(x);
        if c.is_finite() { c } else { f64::INFINITY }
    };
    let mut simplex: Vec<(Vec<f64>, f64)> = Vec::with_capacity(n + 1);
    simplex.push((start.to_vec(), f(start)));
    for i in 0..n {
        let mut x = start.to_vec();
        x[i] = if x[i] + 0.05 <= 1.0 { x[i] + 0.05 } else { x[i] - 0.05 };
        let c = f(&x);
        simplex.push((x, c));
    }
    let mut evals = n + 1;
    while evals < max_evals {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (best, worst) = (simplex[0].1, simplex[n].1);
        if (worst - best).abs() <= 1e-16 * best.abs().max(1e-300) {
            break;
        }
        let centroid: Vec<f64> = (0..n)
            .map(|k| simplex[..n].iter().map(|p| p.0[k]).sum::<f64>() / n as f64)
            .collect();
        let towards = |t: f64| {
            clip(
                (0..n)
                    .map(|k| centroid[k] + t * (simplex[n].0[k] - centroid[k]))
                    .collect(),
            )
        };
        let r = towards(-1.0);
        let fr = f(&r);
        evals += 1;
        if fr < simplex[0].1 {
            let e = towards(-2.0);
            let fe = f(&e);
            evals += 1;
            simplex[n] = if fe < fr { (e, fe) } else { (r, fr) };
        } else if fr < simplex[n - 1].1 {
            simplex[n] = (r, fr);
        } else {
            let c = towards(if fr < simplex[n].1 { -0.5 } else { 0.5 });
            let fc = f(&c);
            evals += 1;
            if fc < simplex[n].1.min(fr) {
                simplex[n] = (c, fc);
            } else {
                let b = simplex[0].0.clone();
                for p in simplex.iter_mut().skip(1) {
                    p.0 = clip((0..n).map(|k| b[k] + 0.5 * (p.0[k] - b[k])).collect());
                    p.1 = f(&p.0);
                }
                evals += n;
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    let (x, c) = simplex.swap_remove(0);
    (x, c, evals)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nelder_mead_finds_the_bottom_of_a_narrow_valley() {
        let cost = |x: &[f64]| (x[0] - 0.4).powi(2) + 100.0 * (x[1] - x[0] * x[0]).powi(2);
        let (x, c, _) = nelder_mead(&cost, &[0.9, 0.1], 3000);
        assert!(c < 1e-10 && (x[0] - 0.4).abs() < 1e-4, "{x:?} {c}");
    }
}
