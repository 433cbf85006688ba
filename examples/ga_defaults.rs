//! The experiment behind the fitter's default operators (`docs/ga-defaults.md`).
//!
//! Fits `silk-ward` jointly to noise-free synthetic data over the default
//! plan's geometry (θ ≤ 80°, three orientations) with every selection ×
//! crossover pair, one GA + polish run per seed, and reports how often each
//! recovers every parameter to 1e-3 relative, the median objective and the
//! evaluations used. Then the chosen default, with its restarts, on 10 seeds.
//!
//! Run: `cargo run --release --example ga_defaults` (about 12 minutes on 2 cores;
//! `-- --defaults-only` runs just the 10-seed check of the defaults).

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
            }
        })
        .collect()
}

fn recovered(p: &[f64]) -> bool {
    p.iter().zip(TRUTH).all(|(g, w)| ((g - w) / w).abs() < 1e-3)
}

fn main() {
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
        "{} samples; one GA (60 × 120) + Nelder–Mead (1500) run per seed, seeds 1–5",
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
                let ga = GaConfig {
                    selection: s,
                    crossover: c,
                    ..GaConfig::default()
                };
                let cfg = FitConfig {
                    ga: ga.clone(),
                    restarts: 1,
                    polish_evals: 1500,
                    bootstrap: 0,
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
                        bootstrap: 0,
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
