//! A real-coded genetic algorithm with the thesis's operators, on genes normalised to [0, 1].
//!
//! Every random number is drawn here, on one thread, from the generator the
//! caller passes in; only the costs are computed in parallel. The same seed
//! therefore gives the same result at any thread count.

use std::ops::RangeInclusive;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::domain::Interval;

/// How parents are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Selection {
    /// Fitness-proportionate, fitness 1/(1 + cost).
    Roulette,
    /// Stochastic universal sampling: N evenly spaced pointers from one random start.
    Sus,
    /// Linear ranking with selection pressure `s` in [1, 2].
    Rank {
        /// Pressure.
        s: f64,
    },
    /// The best of `k` drawn at random.
    Tournament {
        /// Tournament size.
        k: usize,
    },
}

/// How two parents make children.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Crossover {
    /// Swap the tails after one cut.
    SinglePoint,
    /// Swap the middle between two cuts.
    TwoPoint,
    /// Each gene from either parent.
    Uniform,
    /// c = β p1 + (1 − β) p2, β ~ U(0, 1) per child.
    Blend,
    /// 0.5 p1 + 0.5 p2, 1.5 p1 − 0.5 p2, −0.5 p1 + 1.5 p2; the best two are kept.
    Extrapolate,
    /// c = β (p_better − p_worse) + p_better.
    Heuristic,
}

/// Names accepted for the operators, for error messages.
pub const SELECTIONS: &[&str] = &["roulette", "sus", "rank", "tournament"];
/// Names accepted for crossover.
pub const CROSSOVERS: &[&str] = &[
    "single-point",
    "two-point",
    "uniform",
    "blend",
    "extrapolate",
    "heuristic",
];

/// Population sizes the GA takes (the command line refuses others): below 4
/// there is no room for the elite and a pair of parents.
pub const POPULATION: RangeInclusive<usize> = 4..=100_000;
/// Generation limits.
pub const GENERATIONS: RangeInclusive<usize> = 1..=1_000_000;
/// Tournament sizes.
pub const TOURNAMENT: RangeInclusive<usize> = 1..=100;
/// Selection pressures of linear ranking.
pub const RANK_PRESSURE: Interval = Interval::closed(1.0, 2.0);

/// GA settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GaConfig {
    /// Population size.
    pub population: usize,
    /// Generation limit.
    pub generations: usize,
    /// Stop after this many generations without improvement.
    pub stall: usize,
    /// Stop once the best cost is at or below this.
    pub target: f64,
    /// Parent selection.
    pub selection: Selection,
    /// Crossover.
    pub crossover: Crossover,
    /// Probability that a pair is crossed at all.
    pub p_crossover: f64,
    /// Per-gene probability of a uniform reset.
    pub p_mutation: f64,
    /// Individuals copied unchanged into the next generation.
    pub elitism: usize,
    /// Stop after this many seconds of wall time (none by default). A run that stops
    /// on time depends on the machine's speed, so it is not reproducible from its seed.
    pub time_limit_s: Option<f64>,
}

impl Default for GaConfig {
    fn default() -> Self {
        GaConfig {
            // Chosen by measurement: docs/ga-defaults.md (examples/ga_defaults.rs --budget).
            population: 30,
            generations: 25,
            stall: 40,
            target: 0.0,
            // Chosen by measurement: docs/ga-defaults.md (examples/ga_defaults.rs).
            selection: Selection::Tournament { k: 3 },
            crossover: Crossover::Uniform,
            p_crossover: 0.9,
            p_mutation: 0.05,
            elitism: 2,
            time_limit_s: None,
        }
    }
}

/// Why the GA stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stop {
    /// Ran all its generations.
    Generations,
    /// No improvement for the stall limit.
    Stall,
    /// Reached the target cost.
    Target,
    /// Ran out of its time limit.
    Time,
}

impl Stop {
    /// Its name in `summary.toml`, as serde writes it.
    pub fn word(self) -> &'static str {
        match self {
            Stop::Generations => "generations",
            Stop::Stall => "stall",
            Stop::Target => "target",
            Stop::Time => "time",
        }
    }
}

/// What an observer learns of each generation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Generation {
    /// Number, from 0.
    pub n: usize,
    /// Best cost.
    pub best: f64,
    /// Mean cost.
    pub mean: f64,
    /// Mean per-gene standard deviation of the population (normalised units).
    pub diversity: f64,
}

/// The outcome of one GA run.
#[derive(Debug, Clone, PartialEq)]
pub struct GaResult {
    /// Best genes (normalised).
    pub best: Vec<f64>,
    /// Their cost.
    pub cost: f64,
    /// Generations run.
    pub generations: usize,
    /// Why it stopped.
    pub stop: Stop,
    /// Cost evaluations made.
    pub evaluations: usize,
}

/// NaN and infinite costs rank worst.
pub fn order(a: f64, b: f64) -> std::cmp::Ordering {
    let key = |x: f64| if x.is_finite() { x } else { f64::INFINITY };
    key(a).total_cmp(&key(b))
}

fn costs(pop: &[Vec<f64>], cost: &(impl Fn(&[f64]) -> f64 + Sync)) -> Vec<f64> {
    pop.par_iter().map(|g| cost(g)).collect()
}

/// Indices of `n` parents chosen from a population with these costs.
pub fn select(sel: Selection, costs: &[f64], n: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let len = costs.len();
    match sel {
        Selection::Tournament { k } => (0..n)
            .map(|_| {
                (0..k.max(1))
                    .map(|_| rng.random_range(0..len))
                    .min_by(|a, b| order(costs[*a], costs[*b]))
                    .unwrap_or(0)
            })
            .collect(),
        Selection::Roulette | Selection::Sus | Selection::Rank { .. } => {
            let weights: Vec<f64> = match sel {
                Selection::Rank { s } => {
                    let mut idx: Vec<usize> = (0..len).collect();
                    idx.sort_by(|a, b| order(costs[*b], costs[*a])); // worst first
                    let mut w = vec![0.0; len];
                    for (r, i) in idx.into_iter().enumerate() {
                        // Linear ranking: worst gets 2 − s, best gets s.
                        w[i] = 2.0 - s + 2.0 * (s - 1.0) * r as f64 / (len.max(2) - 1) as f64;
                    }
                    w
                }
                _ => costs
                    .iter()
                    .map(|c| if c.is_finite() { 1.0 / (1.0 + c.max(0.0)) } else { 0.0 })
                    .collect(),
            };
            let total: f64 = weights.iter().sum();
            let cum: Vec<f64> = weights
                .iter()
                .scan(0.0, |acc, w| {
                    *acc += w / total;
                    Some(*acc)
                })
                .collect();
            let pick = |u: f64| cum.partition_point(|c| *c < u).min(len - 1);
            if sel == Selection::Sus {
                let start: f64 = rng.random::<f64>() / n as f64;
                (0..n).map(|i| pick(start + i as f64 / n as f64)).collect()
            } else {
                (0..n).map(|_| pick(rng.random::<f64>())).collect()
            }
        }
    }
}

fn clip(g: &mut [f64]) {
    for x in g {
        *x = x.clamp(0.0, 1.0);
    }
}

/// Two children of parents `a` (the better) and `b`; `cost` is used only by extrapolation.
pub fn cross(
    x: Crossover,
    a: &[f64],
    b: &[f64],
    rng: &mut ChaCha8Rng,
    cost: &(impl Fn(&[f64]) -> f64 + Sync),
) -> (Vec<f64>, Vec<f64>, usize) {
    let n = a.len();
    let (mut c, mut d) = (a.to_vec(), b.to_vec());
    let mut evals = 0;
    match x {
        Crossover::SinglePoint if n > 1 => {
            let cut = rng.random_range(1..n);
            c[cut..].copy_from_slice(&b[cut..]);
            d[cut..].copy_from_slice(&a[cut..]);
        }
        Crossover::TwoPoint if n > 2 => {
            let i = rng.random_range(1..n);
            let j = rng.random_range(1..n);
            let (i, j) = (i.min(j), i.max(j));
            c[i..j].copy_from_slice(&b[i..j]);
            d[i..j].copy_from_slice(&a[i..j]);
        }
        Crossover::Uniform => {
            for k in 0..n {
                if rng.random::<bool>() {
                    c[k] = b[k];
                    d[k] = a[k];
                }
            }
        }
        Crossover::Blend => {
            let (u, w): (f64, f64) = (rng.random(), rng.random());
            for k in 0..n {
                c[k] = u * a[k] + (1.0 - u) * b[k];
                d[k] = w * a[k] + (1.0 - w) * b[k];
            }
        }
        Crossover::Heuristic => {
            let (u, w): (f64, f64) = (rng.random(), rng.random());
            for k in 0..n {
                c[k] = u * (a[k] - b[k]) + a[k];
                d[k] = w * (a[k] - b[k]) + a[k];
            }
        }
        Crossover::Extrapolate => {
            let mut three: Vec<Vec<f64>> = vec![
                (0..n).map(|k| 0.5 * a[k] + 0.5 * b[k]).collect(),
                (0..n).map(|k| 1.5 * a[k] - 0.5 * b[k]).collect(),
                (0..n).map(|k| -0.5 * a[k] + 1.5 * b[k]).collect(),
            ];
            for t in &mut three {
                clip(t);
            }
            let cs = costs(&three, cost);
            evals = 3;
            let mut idx = [0usize, 1, 2];
            idx.sort_by(|i, j| order(cs[*i], cs[*j]));
            c = three[idx[0]].clone();
            d = three[idx[1]].clone();
        }
        _ => {}
    }
    clip(&mut c);
    clip(&mut d);
    (c, d, evals)
}

/// Runs the GA on `dim` normalised genes.
pub fn run(
    cfg: &GaConfig,
    dim: usize,
    cost: &(impl Fn(&[f64]) -> f64 + Sync),
    rng: &mut ChaCha8Rng,
    observer: &mut dyn FnMut(&Generation),
) -> GaResult {
    let started = std::time::Instant::now();
    let np = cfg.population.max(4);
    let mut pop: Vec<Vec<f64>> = (0..np)
        .map(|_| (0..dim).map(|_| rng.random::<f64>()).collect())
        .collect();
    let mut cs = costs(&pop, cost);
    let mut evaluations = np;
    let mut best_cost = f64::INFINITY;
    let mut since_better = 0;
    let mut stop = Stop::Generations;
    let mut n = 0;
    while n < cfg.generations {
        let mut idx: Vec<usize> = (0..np).collect();
        idx.sort_by(|a, b| order(cs[*a], cs[*b]));
        let gen_best = cs[idx[0]];
        let finite: Vec<f64> = cs.iter().copied().filter(|c| c.is_finite()).collect();
        let mean = finite.iter().sum::<f64>() / finite.len().max(1) as f64;
        let diversity = (0..dim)
            .map(|k| {
                let m = pop.iter().map(|g| g[k]).sum::<f64>() / np as f64;
                (pop.iter().map(|g| (g[k] - m).powi(2)).sum::<f64>() / np as f64).sqrt()
            })
            .sum::<f64>()
            / dim.max(1) as f64;
        observer(&Generation {
            n,
            best: gen_best,
            mean,
            diversity,
        });
        if order(gen_best, best_cost).is_lt() {
            best_cost = gen_best;
            since_better = 0;
        } else {
            since_better += 1;
        }
        if best_cost <= cfg.target {
            stop = Stop::Target;
            break;
        }
        if since_better >= cfg.stall {
            stop = Stop::Stall;
            break;
        }
        if cfg.time_limit_s.is_some_and(|t| started.elapsed().as_secs_f64() >= t) {
            stop = Stop::Time;
            break;
        }
        let mut next: Vec<Vec<f64>> = idx.iter().take(cfg.elitism.min(np)).map(|i| pop[*i].clone()).collect();
        let parents = select(cfg.selection, &cs, np, rng);
        let mut k = 0;
        while next.len() < np {
            let (i, j) = (parents[k % np], parents[(k + 1) % np]);
            k += 2;
            let (a, b) = if order(cs[i], cs[j]).is_le() { (i, j) } else { (j, i) };
            let (mut c, mut d, e) = if rng.random::<f64>() < cfg.p_crossover {
                cross(cfg.crossover, &pop[a], &pop[b], rng, cost)
            } else {
                (pop[a].clone(), pop[b].clone(), 0)
            };
            evaluations += e;
            for g in [&mut c, &mut d] {
                for x in g.iter_mut() {
                    if rng.random::<f64>() < cfg.p_mutation {
                        *x = rng.random();
                    }
                }
            }
            next.push(c);
            if next.len() < np {
                next.push(d);
            }
        }
        pop = next;
        cs = costs(&pop, cost);
        evaluations += np;
        n += 1;
    }
    let bi = (0..np).min_by(|a, b| order(cs[*a], cs[*b])).unwrap_or(0);
    GaResult {
        best: pop[bi].clone(),
        cost: cs[bi],
        generations: n,
        stop,
        evaluations,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn rng() -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(12)
    }

    #[test]
    fn sus_gives_each_individual_floor_or_ceil_of_its_expected_copies() {
        let costs = [0.0, 1.0, 3.0, 0.5, 9.0];
        let w: Vec<f64> = costs.iter().map(|c| 1.0 / (1.0 + c)).collect();
        let total: f64 = w.iter().sum();
        let n = 50;
        let mut r = rng();
        for _ in 0..200 {
            let picks = select(Selection::Sus, &costs, n, &mut r);
            for (i, wi) in w.iter().enumerate() {
                let expected = n as f64 * wi / total;
                let got = picks.iter().filter(|p| **p == i).count() as f64;
                assert!(
                    got == expected.floor() || got == expected.ceil(),
                    "{i}: {got} vs {expected}"
                );
            }
        }
    }

    #[test]
    fn larger_tournaments_press_harder() {
        let costs: Vec<f64> = (0..20).map(f64::from).collect();
        let mut r = rng();
        let mean = |k: usize, r: &mut ChaCha8Rng| {
            let p = select(Selection::Tournament { k }, &costs, 20_000, r);
            p.iter().map(|i| costs[*i]).sum::<f64>() / p.len() as f64
        };
        let (m1, m2, m5) = (mean(1, &mut r), mean(2, &mut r), mean(5, &mut r));
        // k = 1 is uniform (mean 9.5); k = 2 has mean Σ i (2(19−i)+1)/400 = 6.175.
        assert!(
            (m1 - 9.5).abs() < 0.2 && (m2 - 6.175).abs() < 0.2 && m5 < m2,
            "{m1} {m2} {m5}"
        );
    }

    #[test]
    fn single_point_cuts_are_uniform_and_children_stay_in_bounds() {
        let n = 6;
        let (a, b) = (vec![0.0; n], vec![1.0; n]);
        let mut counts = vec![0usize; n];
        let mut r = rng();
        let none = |_: &[f64]| 0.0;
        for _ in 0..60_000 {
            let (c, _, _) = cross(Crossover::SinglePoint, &a, &b, &mut r, &none);
            let cut = c.iter().position(|x| *x == 1.0).unwrap_or(n);
            counts[cut] += 1;
        }
        assert_eq!(counts[0], 0);
        for c in &counts[1..] {
            assert!((*c as f64 - 12_000.0).abs() < 500.0, "{counts:?}");
        }
        for x in [
            Crossover::Blend,
            Crossover::Heuristic,
            Crossover::Extrapolate,
            Crossover::TwoPoint,
            Crossover::Uniform,
        ] {
            for _ in 0..1000 {
                let p: Vec<f64> = (0..n).map(|_| r.random()).collect();
                let q: Vec<f64> = (0..n).map(|_| r.random()).collect();
                let cost = |g: &[f64]| g.iter().sum::<f64>();
                let (c, d, _) = cross(x, &p, &q, &mut r, &cost);
                assert!(c.iter().chain(&d).all(|v| (0.0..=1.0).contains(v)), "{x:?}");
            }
        }
    }

    #[test]
    fn linear_ranking_gives_the_best_s_times_the_average() {
        let costs: Vec<f64> = (0..10).map(f64::from).collect();
        let mut r = rng();
        let picks = select(Selection::Rank { s: 2.0 }, &costs, 100_000, &mut r);
        let best = picks.iter().filter(|p| **p == 0).count() as f64 / 100_000.0;
        let worst = picks.iter().filter(|p| **p == 9).count() as f64 / 100_000.0;
        assert!((best - 0.2).abs() < 0.01 && worst < 0.002, "{best} {worst}");
    }

    #[test]
    fn the_ga_minimises_a_bowl_and_says_why_it_stopped() {
        let cost = |g: &[f64]| g.iter().map(|x| (x - 0.3).powi(2)).sum::<f64>();
        let mut r = rng();
        let cfg = GaConfig {
            target: 1e-4,
            generations: 400,
            stall: 400,
            ..GaConfig::default()
        };
        let res = run(&cfg, 3, &cost, &mut r, &mut |_| {});
        assert_eq!(res.stop, Stop::Target);
        assert!(res.cost <= 1e-4 && res.generations < 400);
    }

    #[test]
    fn a_time_limit_stops_the_ga_and_says_so() {
        let cost = |g: &[f64]| g.iter().map(|x| (x - 0.3).powi(2)).sum::<f64>();
        let cfg = GaConfig {
            generations: 1_000_000,
            stall: 1_000_000,
            time_limit_s: Some(1e-9),
            ..GaConfig::default()
        };
        let res = run(&cfg, 3, &cost, &mut rng(), &mut |_| {});
        assert_eq!(res.stop, Stop::Time);
        assert!(res.generations < 1_000_000);
    }

    #[test]
    fn stall_stops_a_ga_that_cannot_improve() {
        let cfg = GaConfig {
            stall: 5,
            ..GaConfig::default()
        };
        let res = run(&cfg, 2, &|_: &[f64]| 1.0, &mut rng(), &mut |_| {});
        assert_eq!((res.stop, res.generations), (Stop::Stall, 5));
    }
}
