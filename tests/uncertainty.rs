//! The uncertainty budget: over simulated instruments whose systematic errors
//! are drawn from the budget, the reported intervals cover the truth.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use gonio::dataset::events::dataset_from_events;
use gonio::driver::Driver;
use gonio::fit::budget::Budget;
use gonio::fit::run::{Mode, fit_all_with};
use gonio::fit::{Dataset, FitConfig};
use gonio::sim::SimConfig;
use gonio::sim::config::SampleConfig;
use gonio::sweep::event::Collect;
use gonio::sweep::plan::{AngleSet, SweepConfig};
use gonio::sweep::runner::{Progress, Runner};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// The plan of these tests: four incidences, views every 5°, three orientations.
fn plan() -> SweepConfig {
    let mut cfg = SweepConfig::default();
    cfg.geometry.incidence_deg = AngleSet::List(vec![15.0, 30.0, 45.0, 60.0]);
    cfg.geometry.view_deg = AngleSet::Range {
        start: -80.0,
        stop: 80.0,
        step: 5.0,
    };
    cfg
}

/// A simulated instrument whose systematic errors are one draw from `b`: its
/// white standard, non-linearity, stray light and axis zeros.
fn instrument(seed: u64, b: &Budget) -> SimConfig {
    let mut rng = ChaCha8Rng::seed_from_u64(1000 + seed);
    let mut z = || Normal::new(0.0, 1.0).unwrap().sample(&mut rng);
    let mut sim = SimConfig {
        seed,
        sample: SampleConfig::silk_ward(),
        ..SimConfig::default()
    };
    sim.detector.white_error = b.white_calibration * z();
    // Both are positive in a real instrument: half-normal draws of the budget's scale.
    sim.detector.nonlinearity = (b.nonlinearity * z()).abs();
    sim.detector.stray = (b.stray * z()).abs();
    sim.motion.zero_error_deg = [b.zero_deg[0] * z(), b.zero_deg[1] * z(), 0.0, b.zero_deg[2] * z()];
    sim
}

fn measure(sim: SimConfig, cfg: &SweepConfig) -> Dataset {
    let plan = cfg.plan().unwrap();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .unwrap();
    let mut sink = Collect::default();
    rt.block_on(async {
        let (host, _task) = gonio::sim::spawn_in_memory(sim);
        let mut d = Driver::new(host);
        Runner::new(&mut d, cfg, &plan, &mut sink, Arc::new(AtomicBool::new(false)))
            .run(&Progress::default())
            .await
            .unwrap()
    });
    dataset_from_events(&sink.0, 80.0)
}

/// `silk-ward`'s true parameters in Y: the `[sample]` values, ρd the D65/10°
/// Y-weighted mean of its spectrum (the lobe is uncoloured).
fn truth() -> Vec<f64> {
    use gonio::color::{Colorimetry, Weights};
    let s = SampleConfig::silk_ward();
    let channels: Vec<f64> = (0..41)
        .map(|i| crate::common::interpolate(&s.rho_d, 380.0 + 10.0 * f64::from(i)))
        .collect();
    let rho_d = Weights::new(Colorimetry::default()).xyz(&channels).y / 100.0;
    vec![rho_d, s.k, s.c_r, s.w_r, s.rho_s, s.alpha_x, s.alpha_y, s.phi0_deg]
}

#[test]
fn over_twenty_simulated_instruments_the_95_percent_intervals_cover_the_truth() {
    let b = Budget::default();
    let cfg = plan();
    let truth = truth();
    let fit_cfg = FitConfig { ..FitConfig::default() };
    let mut errors: Vec<Vec<(f64, f64)>> = vec![Vec::new(); truth.len()];
    for seed in 0..20 {
        let data = measure(instrument(seed, &b), &cfg);
        let fits = fit_all_with(&data, "silk-ward", Mode::Joint, seed, &fit_cfg).unwrap();
        let f = &fits[0].fit;
        for (i, t) in truth.iter().enumerate() {
            errors[i].push((f.params[i] - t, f.uncertainty[i].u));
        }
        eprintln!(
            "seed {seed}: {:?}",
            f.params
                .iter()
                .zip(&f.uncertainty)
                .map(|(p, u)| format!("{p:.4}±{:.4}({})", u.u, u.dominant()))
                .collect::<Vec<_>>()
        );
    }
    let names = ["rho_d", "k", "c_r", "w_r", "rho_s", "alpha_x", "alpha_y", "phi0_deg"];
    let mut report = String::new();
    let mut ok = true;
    for (name, e) in names.iter().zip(&errors) {
        let covered = e.iter().filter(|(d, u)| d.abs() <= 1.96 * u).count();
        let rms = (e.iter().map(|(d, _)| d * d).sum::<f64>() / e.len() as f64).sqrt();
        let mean_u = e.iter().map(|(_, u)| u).sum::<f64>() / e.len() as f64;
        report += &format!(
            "{name}: covered {covered}/20, mean u {mean_u:.3e}, rms error {rms:.3e}, ratio {:.2}\n",
            mean_u / rms
        );
        ok &= covered >= 18 && mean_u <= 3.0 * rms;
    }
    eprintln!("{report}");
    assert!(ok, "{report}");
}

fn gonio() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_gonio"))
}

/// `gonio fit --budget`: a budget whose white standard is known to 10 % makes
/// that source dominate lambert's ρd on the command line, in `summary.toml` and
/// in the report, and a malformed budget is refused naming file, line and key.
#[test]
fn a_budget_file_sets_the_sources_and_the_output_names_the_dominant_one() {
    let tmp = tempfile::tempdir().unwrap();
    let s = crate::report::clean(tmp.path());
    let budget = tmp.path().join("budget.toml");
    std::fs::write(&budget, "white_calibration = 0.1\ndraws = 400\n").unwrap();
    let out = gonio()
        .args(["fit", "--models", "lambert,ward-iso", "--mode", "joint", "--budget"])
        .arg(&budget)
        .arg(&s)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("rho_d:white-calibration"), "{text}");
    let summary: toml::Table = std::fs::read_to_string(s.join("fit/summary.toml"))
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(summary["budget"]["white_calibration"].as_float(), Some(0.1));
    let fits = summary["fits"].as_array().unwrap();
    let lambert = fits.iter().find(|f| f["model"].as_str() == Some("lambert")).unwrap();
    let rho = lambert["params"]["rho_d"].as_float().unwrap();
    let u = lambert["u"]["rho_d"].as_float().unwrap();
    let white = lambert["u_sources"]["rho_d"]["white-calibration"].as_float().unwrap();
    // A pure scale error moves ρd in proportion; 400 draws estimate its spread to ~4 %.
    assert!((white / (0.1 * rho) - 1.0).abs() < 0.12, "{white} vs {}", 0.1 * rho);
    assert!(u >= white, "{u} vs {white}");
    assert_eq!(lambert["u_dominant"]["rho_d"].as_str(), Some("white-calibration"));
    // The budget propagated to the measured values: the white's 10 % is each value's 10 %.
    let rel = lambert["u_values"]["white-calibration"].as_float().unwrap();
    assert!((rel - 0.1).abs() < 1e-9, "{rel}");
    assert!(
        text.contains("systematic u of the measured f_r") && text.contains("white-calibration 10.00 %"),
        "{text}"
    );
    let pred = std::fs::read_to_string(s.join("fit/predictions.csv")).unwrap();
    let mut lines = pred.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let (col_y, col_u) = (
        head.iter().position(|h| *h == "measured").unwrap(),
        head.iter().position(|h| *h == "u_sys_measured").unwrap(),
    );
    for line in lines {
        let cells: Vec<f64> = line.split(',').map(|c| c.parse().unwrap()).collect();
        let (y, u) = (cells[col_y], cells[col_u]);
        assert!(u >= 0.1 * y * (1.0 - 1e-9) && u < 0.2 * y, "{line}");
    }
    let report = gonio().arg("report").arg(&s).output().unwrap();
    assert!(report.status.success(), "{}", String::from_utf8_lossy(&report.stderr));
    let html = std::fs::read_to_string(s.join("report/index.html")).unwrap();
    assert!(
        html.contains(&format!("rho_d={rho:.4}±{u:.1e} (white-calibration)")),
        "{html}"
    );

    std::fs::write(&budget, "white_calibration = 0.005\n\nstray = -1\n").unwrap();
    let bad = gonio().args(["fit", "--budget"]).arg(&budget).arg(&s).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("budget.toml:3") && err.contains("stray"), "{err}");
}

/// The simulator's systematic knobs do what the budget assumes: a white tile
/// 2 % brighter than its certificate lowers every β by 1/1.02, and an incidence
/// arm standing 0.5° short measures what a true 29.5° measures.
#[test]
fn the_simulated_white_error_and_axis_zero_change_the_data_as_the_budget_models_them() {
    let mut cfg = SweepConfig::default();
    cfg.geometry.incidence_deg = AngleSet::List(vec![30.0]);
    cfg.geometry.view_deg = AngleSet::List(vec![-40.0, 0.0, 20.0, 30.0, 45.0]);
    cfg.geometry.orientation_deg = AngleSet::List(vec![0.0]);
    let base = SimConfig {
        seed: 5,
        sample: SampleConfig::silk_ward(),
        ..SimConfig::default()
    };
    let ys =
        |sim: SimConfig, cfg: &SweepConfig| -> Vec<f64> { measure(sim, cfg).samples.iter().map(|s| s.y).collect() };
    let nominal = ys(base.clone(), &cfg);
    let mut bright = base.clone();
    bright.detector.white_error = 0.02;
    for (a, b) in ys(bright, &cfg).iter().zip(&nominal) {
        assert!((a * 1.02 / b - 1.0).abs() < 2e-3, "{a} vs {b}");
    }
    let mut short = base.clone();
    short.motion.zero_error_deg = [0.5, 0.0, 0.0, 0.0];
    let mut at = cfg.clone();
    at.geometry.incidence_deg = AngleSet::List(vec![29.5]);
    let (moved, truth) = (ys(short, &cfg), ys(base, &at));
    assert_eq!(moved.len(), truth.len());
    let off: Vec<f64> = moved.iter().zip(&truth).map(|(a, b)| a / b - 1.0).collect();
    assert!(off.iter().all(|d| d.abs() < 3e-3), "{off:?}");
    // And the nominal 30° differs from it by more: the knob is not a no-op.
    assert!(
        nominal.iter().zip(&truth).any(|(a, b)| (a / b - 1.0).abs() > 1e-2),
        "{nominal:?} vs {truth:?}"
    );
}
