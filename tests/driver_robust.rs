//! The driver under hostile links: heavy line noise, motions that never end,
//! alert floods, an instrument already in use.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use gonio::driver::Driver;
use gonio::sim::SimConfig;
use gonio::sim::config::FaultConfig;
use gonio::sweep::event::{Collect, SweepEvent};
use gonio::sweep::plan::SweepConfig;
use gonio::sweep::runner::{Progress, RunError, Runner};

fn small_plan() -> SweepConfig {
    gonio::config::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sessions/small-plan.toml")).unwrap()
}

async fn sweep(sim: SimConfig, cfg: &SweepConfig) -> Result<Vec<SweepEvent>, RunError> {
    let (host, _task) = gonio::sim::spawn_in_memory(sim);
    let mut d = Driver::new(host);
    let plan = cfg.plan().unwrap();
    let mut sink = Collect::default();
    Runner::new(&mut d, cfg, &plan, &mut sink, Arc::new(AtomicBool::new(false)))
        .run(&Progress::default())
        .await?;
    Ok(sink.0)
}

/// Counts and measured values of every point, for comparing runs.
fn measured(events: &[SweepEvent]) -> Vec<String> {
    events
        .iter()
        .filter_map(|e| match e {
            SweepEvent::Point { raw, m } => Some(format!("{:?} {:?} {:?} {:?}", raw.counts, m.beta, m.flags, m.pose)),
            _ => None,
        })
        .collect()
}

#[tokio::test(start_paused = true)]
async fn five_percent_noise_on_every_line_measures_what_a_clean_run_measures() {
    let plan = small_plan();
    let seeds = 1..=40u64;
    let mut failures = Vec::new();
    for seed in seeds.clone() {
        let clean = sweep(
            SimConfig {
                seed,
                ..SimConfig::default()
            },
            &plan,
        )
        .await
        .unwrap();
        let noisy = SimConfig {
            seed,
            faults: FaultConfig::wire(0.05),
            ..SimConfig::default()
        };
        match sweep(noisy, &plan).await {
            Ok(events) if measured(&events) == measured(&clean) => {}
            Ok(_) => failures.push(format!("seed {seed}: measured values differ")),
            Err(e) => failures.push(format!("seed {seed}: {e}")),
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} runs failed:\n{}",
        failures.len(),
        seeds.count(),
        failures.join("\n")
    );
}
