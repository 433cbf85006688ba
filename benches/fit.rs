//! Criterion benchmarks of the fitting core on the default simulated session.
//!
//! `cargo bench --bench fit` records the default plan on the simulator
//! (`gonio sweep --seed 2`, 1 146 points, all within θ ≤ 80°), then
//! measures:
//! - `cost/<model>`: the objective over every sample for a GA population of 60
//!   (every fitted model and the cloth models of `docs/cloth.md`)
//!   parameter vectors, evaluated in parallel as the GA does; the throughput is
//!   geometry evaluations per second;
//! - `fit/silk-ward-joint`: one joint `silk-ward` fit with the default settings,
//!   after checking that its cost is within 1 % of what a 10× longer run finds;
//! - `fit/all-models-both-modes`: every model per orientation and jointly, with
//!   the albedos, as `gonio fit` does.

use std::path::PathBuf;
use std::process::{Command, Stdio};

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use gonio::brdf::models::{CLOTH_MODELS, MODELS, model};
use gonio::dataset::read_dataset;
use gonio::fit::run::{Mode, fit_all_with};
use gonio::fit::{Dataset, FitConfig, Prepared, Spec, Tie, fit};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

/// The default-plan session, recorded once per bench run.
fn session() -> Dataset {
    let dir = std::env::temp_dir().join(format!("gonio-fit-bench-{}", std::process::id()));
    let st = Command::new(env!("CARGO_BIN_EXE_gonio"))
        .args(["sweep", "--seed", "2", "--out"])
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
    assert!(st.is_ok_and(|s| s.success()), "the simulated sweep failed");
    let data = read_dataset(&PathBuf::from(&dir).join("measurements.csv"), 80.0).expect("the session reads back");
    let _ = std::fs::remove_dir_all(&dir);
    data
}

fn cost(c: &mut Criterion, data: &Dataset) {
    let prepared = Prepared::new(&data.samples);
    let mut g = c.benchmark_group("cost");
    g.throughput(Throughput::Elements((60 * prepared.len()) as u64));
    // The cloth models too: `--models all` fits them, and microcylinder is the costliest by far.
    for m in MODELS.iter().chain(CLOTH_MODELS.iter()).copied() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let population: Vec<Vec<f64>> = (0..60)
            .map(|_| {
                m.params()
                    .iter()
                    .map(|q| q.lo + (q.hi - q.lo) * rng.random::<f64>())
                    .collect()
            })
            .collect();
        g.bench_function(m.name(), |b| {
            b.iter(|| {
                population
                    .par_iter()
                    .map(|p| prepared.log_metric(m, p))
                    .collect::<Vec<f64>>()
            })
        });
    }
    g.finish();
}

fn fits(c: &mut Criterion, data: &Dataset) {
    let m = model("silk-ward").expect("silk-ward exists");
    let ties = vec![Tie::Free; m.params().len()];
    let spec = Spec { model: m, ties: &ties };
    let cfg = FitConfig::default();
    let quick = fit(spec, &data.samples, &cfg, 1, &mut |_| {});
    let long_cfg = FitConfig {
        restarts: cfg.restarts * 10,
        polish_evals: cfg.polish_evals * 10,
        ..cfg.clone()
    };
    let long = fit(spec, &data.samples, &long_cfg, 1, &mut |_| {});
    let ratio = quick.metrics.log / long.metrics.log;
    println!(
        "silk-ward joint: default cost {:.6e} ({} evaluations), 10x run {:.6e} ({} evaluations), ratio {ratio:.5}",
        quick.metrics.log, quick.evaluations, long.metrics.log, long.evaluations
    );
    assert!(ratio <= 1.01, "the default fit is {ratio} times the 10x run's cost");

    let mut g = c.benchmark_group("fit");
    g.sample_size(10);
    g.bench_function("silk-ward-joint", |b| {
        b.iter(|| fit(spec, &data.samples, &cfg, 1, &mut |_| {}))
    });
    g.bench_function("all-models-both-modes", |b| {
        b.iter(|| fit_all_with(data, "all", Mode::Both, 1, &cfg).expect("the fits run"))
    });
    g.finish();
}

fn benches(c: &mut Criterion) {
    let data = session();
    cost(c, &data);
    fits(c, &data);
}

criterion_group!(all, benches);
criterion_main!(all);
