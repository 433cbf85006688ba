//! The experiment behind the fitter's default operators (`docs/ga-defaults.md`).
//!
//! Fits `silk-ward` jointly to noise-free synthetic data over the default
//! plan's geometry (θ ≤ 80°, three orientations) with every selection ×
//! crossover pair, one GA + polish run per seed, and reports how often each
//! recovers every parameter to 1e-3 relative, the median objective and the
//! evaluations used. Then the chosen default, with its restarts, on 10 seeds.
//!
//! Run: `cargo run --release --example ga_defaults` (a few minutes on 2 cores;
//! `-- --defaults-only` runs just the 10-seed check of the defaults).
//!
//! `-- --budget` is the second experiment: with the chosen operators, it varies
//! the population, generations, polish and mutation rate, and fits both the
//! synthetic data and the default simulated session (`gonio sweep --seed 2`,
//! noisy) on seeds 1–10 with the default restarts, counting recoveries and fits
//! within 1 % of the best cost a long run finds there (about 6 minutes;
//! `-- --budget --mutation-only` runs only the mutation rows).

use gonio::brdf::models::model;
use gonio::fit::ga::{Crossover, GaConfig, Selection};
use gonio::fit::{FitConfig, Sample, Spec, Tie, fit};
use gonio::sweep::plan::SweepConfig;
use gonio::units::sample_directions;

const TRUTH: [f64; 8] = [0.5, 0.8, 1.5, 0.3, 0.05, 0.15, 0.35, 10.0];

fn data() -> Vec<Sample> {
    let m = model("silk-ward").expect("silk-ward exists");
    let plan = SweepConfig::default().plan().expect("the default plan is valid");
    plan.steps
        .iter()
        .map(|s| s.point)
        .filter(|p| p.inc <= 80.0 && p.rcv.abs() <= 80.0)
        .map(|p| {
            let (l, v) = sample_directions(p.inc, p.rcv, 0.0, p.orientation);
            Sample {
                l,
                v,
                y: m.eval(&TRUTH, l, v),
                orientation: p.orientation,
                xyz: None,
                weight: 1.0,
            }
        })
        .collect()
}

fn recovered(p: &[f64]) -> bool {
    p.iter().zip(TRUTH).all(|(g, w)| ((g - w) / w).abs() < 1e-3)
}

/// The default simulated session's samples (θ ≤ 80°).
fn session() -> Vec<Sample> {
    use clap::Parser;
    let dir = std::env::temp_dir().join(format!("gonio-ga-defaults-{}", std::process::id()));
    let out = dir.to_string_lossy().to_string();
    let cli = gonio::cli::Cli::parse_from(["gonio", "sweep", "--seed", "2", "--out", &out]);
    gonio::cli::run(cli).expect("the simulated sweep runs");
    let data = gonio::dataset::read_dataset(&dir.join("measurements.csv"), 80.0).expect("the session reads back");
    let _ = std::fs::remove_dir_all(&dir);
    data.samples
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Population, generations, polish and mutation against reliability and cost.
fn budget() {
    let synthetic = data();
    let session = session();
    let m = model("silk-ward").expect("silk-ward exists");
    let ties = vec![Tie::Free; 8];
    let spec = Spec { model: m, ties: &ties };
    let long = FitConfig {
        restarts: 40,
        polish_evals: 15_000,
        ..FitConfig::default()
    };
    let best = fit(spec, &session, &long, 1, &mut |_| {}).metrics.log;
    println!(
        "session: {} samples, best cost of a 40-restart run {best:.6e}",
        session.len()
    );
    println!(
        "| population | generations | polish | p_mutation | synthetic recovered | session within 1 % | median evaluations | median wall (session) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let row = |population: usize, generations: usize, polish: usize, p_mutation: f64| {
        let cfg = FitConfig {
            ga: GaConfig {
                population,
                generations,
                p_mutation,
                ..GaConfig::default()
            },
            polish_evals: polish,
            ..FitConfig::default()
        };
        let (mut rec, mut near, mut evals, mut wall) = (0, 0, Vec::new(), Vec::new());
        for seed in 1..=10u64 {
            rec += usize::from(recovered(&fit(spec, &synthetic, &cfg, seed, &mut |_| {}).params));
            let t = std::time::Instant::now();
            let f = fit(spec, &session, &cfg, seed, &mut |_| {});
            wall.push(t.elapsed().as_secs_f64());
            near += usize::from(f.metrics.log <= 1.01 * best);
            evals.push(f.evaluations as f64);
        }
        println!(
            "| {population} | {generations} | {polish} | {p_mutation} | {rec}/10 | {near}/10 | {:.0} | {:.3} s |",
            median(evals),
            median(wall)
        );
    };
    if std::env::args().all(|a| a != "--mutation-only") {
        for population in [20, 30, 40, 60] {
            for generations in [25, 50, 100] {
                for polish in [500, 1000, 1500] {
                    row(population, generations, polish, 0.05);
                }
            }
        }
    }
    for p_mutation in [0.02, 0.05, 0.1, 0.2] {
        row(30, 25, 1000, p_mutation);
    }
}

fn main() {
    if std::env::args().any(|a| a == "--budget") {
        return budget();
    }
    let data = data();
    let m = model("silk-ward").expect("silk-ward exists");
    let ties = vec![Tie::Free; 8];
    let spec = Spec { model: m, ties: &ties };
    let selections = [
        ("roulette", Selection::Roulette),
        ("sus", Selection::Sus),
        ("rank:1.7", Selection::Rank { s: 1.7 }),
        ("tournament:3", Selection::Tournament { k: 3 }),
    ];
    let crossovers = [
        ("single-point", Crossover::SinglePoint),
        ("two-point", Crossover::TwoPoint),
        ("uniform", Crossover::Uniform),
        ("blend", Crossover::Blend),
        ("extrapolate", Crossover::Extrapolate),
        ("heuristic", Crossover::Heuristic),
    ];
    let seeds = 1..=5u64;
    let defaults_only = std::env::args().any(|a| a == "--defaults-only");
    println!(
        "{} samples; one GA (60 × 120) + polish (1500) run per seed, seeds 1–5",
        data.len()
    );
    println!("| selection | crossover | recovered | median objective | median evaluations | GA alone recovered |");
    println!("|---|---|---|---|---|---|");
    for (sn, s) in selections.into_iter().filter(|_| !defaults_only) {
        for (cn, c) in crossovers {
            let mut ok = 0;
            let mut ga_ok = 0;
            let mut costs = Vec::new();
            let mut evals = Vec::new();
            for seed in seeds.clone() {
                // The budget of the first experiment, before the second chose a smaller one.
                let ga = GaConfig {
                    selection: s,
                    crossover: c,
                    population: 60,
                    generations: 120,
                    ..GaConfig::default()
                };
                let cfg = FitConfig {
                    ga: ga.clone(),
                    restarts: 1,
                    polish_evals: 1500,
                    ..FitConfig::default()
                };
                let f = fit(spec, &data, &cfg, seed, &mut |_| {});
                ok += usize::from(recovered(&f.params));
                costs.push(f.metrics.log);
                evals.push(f.evaluations);
                let bare = fit(
                    spec,
                    &data,
                    &FitConfig {
                        ga,
                        restarts: 1,
                        polish_evals: 0,
                        ..FitConfig::default()
                    },
                    seed,
                    &mut |_| {},
                );
                ga_ok += usize::from(recovered(&bare.params));
            }
            costs.sort_by(f64::total_cmp);
            evals.sort_unstable();
            println!("| {sn} | {cn} | {ok}/5 | {:.2e} | {} | {ga_ok}/5 |", costs[2], evals[2]);
        }
    }
    let cfg = FitConfig::default();
    let mut ok = 0;
    for seed in 1..=10u64 {
        let f = fit(spec, &data, &cfg, seed, &mut |_| {});
        ok += usize::from(recovered(&f.params));
    }
    println!();
    println!(
        "default ({:?}, {:?}, {} restarts): recovered on {ok}/10 seeds",
        cfg.ga.selection, cfg.ga.crossover, cfg.restarts
    );
}
