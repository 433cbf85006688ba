//! Sweeps on the in-process simulator: physics recovered, faults invisible, stop and resume.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use gonio::brdf::cloth::{Fabric, preset_albedo_spectra};
use gonio::brdf::{Brdf, SilkWard, WardAniso};
use gonio::driver::Driver;
use gonio::sim::SimConfig;
use gonio::sim::config::{FaultConfig, SampleConfig};
use gonio::sweep::event::{Collect, Measurement, RawScan, Sink, SinkError, SweepEvent};
use gonio::sweep::plan::{AngleSet, SweepConfig};
use gonio::sweep::runner::{Progress, RunError, Runner};
use gonio::units::sample_directions;

use crate::common::interpolate;

fn small_plan() -> SweepConfig {
    let mut c = SweepConfig::default();
    c.geometry.incidence_deg = AngleSet::List(vec![15.0, 45.0]);
    c.geometry.view_deg = AngleSet::List(vec![-60.0, -30.0, 0.0, 30.0, 45.0, 60.0]);
    c.geometry.orientation_deg = AngleSet::List(vec![0.0, 90.0]);
    c
}

async fn sweep_with<S: Sink>(
    sim: SimConfig,
    cfg: &SweepConfig,
    sink: &mut S,
    stop: Arc<AtomicBool>,
    from: &Progress,
) -> Result<usize, RunError> {
    let (host, _task) = gonio::sim::spawn_in_memory(sim);
    let mut d = Driver::new(host);
    let plan = cfg.plan().unwrap();
    Runner::new(&mut d, cfg, &plan, sink, stop).run(from).await
}

async fn sweep(sim: SimConfig, cfg: &SweepConfig) -> Vec<SweepEvent> {
    let mut sink = Collect::default();
    sweep_with(
        sim,
        cfg,
        &mut sink,
        Arc::new(AtomicBool::new(false)),
        &Progress::default(),
    )
    .await
    .unwrap();
    sink.0
}

fn points(events: &[SweepEvent]) -> Vec<(&RawScan, &Measurement)> {
    events
        .iter()
        .filter_map(|e| match e {
            SweepEvent::Point { raw, m } => Some((raw, m.as_ref())),
            _ => None,
        })
        .collect()
}

#[tokio::test(start_paused = true)]
async fn a_lambertian_sample_of_known_albedo_is_measured_at_that_albedo() {
    let mut sim = SimConfig {
        sample: SampleConfig::silk_ward(),
        ..SimConfig::default()
    };
    sim.sample.k = 1.0;
    sim.sample.c_r = 0.0;
    sim.sample.rho_s = 0.0;
    sim.sample.rho_d = vec![[380.0, 0.975], [780.0, 0.99]]; // the white standard's own β_w, without its angular term
    let events = sweep(sim.clone(), &small_plan()).await;
    let pts = points(&events);
    assert_eq!(pts.len(), 24);
    for (_, m) in pts {
        for (i, b) in m.beta.iter().enumerate().skip(4) {
            let want = interpolate(&sim.sample.rho_d, 380.0 + 10.0 * i as f64);
            // Counting noise, plus up to ~1 % from the detector's non-linearity and stray light.
            assert!(
                (b - want).abs() < want * (0.012 + 5.0 * m.u_beta_rel),
                "seq {} channel {i}: {b} vs {want}",
                m.seq
            );
        }
        assert!((m.xyz.y - 98.3).abs() < 1.5, "{}", m.xyz.y);
    }
}

/// The detector's electronic offset, counts: with no dark current, all a scan holds beyond the signal.
fn sim_offset() -> f64 {
    SimConfig::default().detector.offset
}

/// The simulator with every source of noise and blur off: only the rounding of counts remains.
fn noise_free(sample: SampleConfig) -> SimConfig {
    let mut sim = SimConfig {
        sample,
        ..SimConfig::default()
    };
    sim.detector.read_noise = 0.0;
    sim.detector.electrons_per_count = 1e15;
    sim.detector.dark_rate = 0.0;
    sim.detector.nonlinearity = 0.0;
    sim.detector.stray = 0.0;
    sim.lamp.flicker = 0.0;
    sim.lamp.drift_per_hour = 0.0;
    sim.lamp.warmup_depth = 0.0;
    sim.motion.readback_sigma_deg = 0.0;
    sim.detector.aperture_deg = 0.0;
    sim.lamp.divergence_deg = 0.0;
    sim
}

#[tokio::test(start_paused = true)]
async fn a_noise_free_run_recovers_the_simulated_brdf() {
    let sim = noise_free(SampleConfig::silk_ward());
    let events = sweep(sim.clone(), &small_plan()).await;
    let s = &sim.sample;
    for (_, m) in points(&events) {
        let p = m.pose;
        let (l, v) = sample_directions(p.inc, p.rcv, p.tilt, p.rot);
        for (i, b) in m.beta.iter().enumerate() {
            let nm = 380.0 + 10.0 * i as f64;
            let truth = SilkWard {
                rho_d: interpolate(&s.rho_d, nm),
                k: s.k,
                c_r: s.c_r,
                w_r: s.w_r,
                lobe: WardAniso {
                    rho_d: 0.0,
                    rho_s: s.rho_s,
                    alpha_x: s.alpha_x,
                    alpha_y: s.alpha_y,
                    phi0_deg: s.phi0_deg,
                },
            }
            .eval(l, v)
                * std::f64::consts::PI;
            // Only the rounding of counts to integers remains; the blue channels have the fewest counts.
            let tol = if i < 7 { 0.03 } else { 3e-3 };
            assert!(
                ((b - truth) / truth).abs() < tol,
                "seq {} at {nm} nm: β {b} vs true {truth}",
                m.seq
            );
        }
    }
}

/// The default sample, crêpe de chine, noise- and aperture-free: β at every channel is
/// π f_r of `docs/cloth.md` with the threads' spectral albedos, and f_r of Y is
/// `gonio eval --model sadeghi` of the preset (its monochrome albedos are the Y-weighted means).
#[tokio::test(start_paused = true)]
async fn a_noise_free_run_of_the_crepe_de_chine_reproduces_the_fabric_model() {
    let sim = noise_free(SampleConfig::default());
    let fabric = Fabric::preset("silk-crepe-de-chine").unwrap();
    let sampled = fabric.sampled();
    let spectra = preset_albedo_spectra("silk-crepe-de-chine").unwrap();
    let events = sweep(sim, &small_plan()).await;
    let pts = points(&events);
    assert_eq!(pts.len(), 24);
    for (raw, m) in pts {
        let p = m.pose;
        let (l, v) = sample_directions(p.inc, p.rcv, p.tilt, p.rot);
        let parts = sampled.parts(l, v);
        for (i, b) in m.beta.iter().enumerate() {
            let nm = 380.0 + 10.0 * i as f64;
            let truth = std::f64::consts::PI * parts.with_albedos([0, 1].map(|j| interpolate(&spectra[j], nm)));
            // Counts are whole numbers: the sample's half-count rounding over its signal
            // (the yellow silk's blue channels have few), and the white's.
            let signal = raw.counts[i] - sim_offset();
            let tol = 1e-3 + 1.0 / signal;
            assert!(
                ((b - truth) / truth).abs() < tol,
                "seq {} at {nm} nm: β {b} vs true {truth}",
                m.seq
            );
        }
        let want = fabric.eval(l, v);
        assert!(
            ((m.brdf_y - want) / want).abs() < 1e-3,
            "seq {}: f_r {} vs eval {want}",
            m.seq,
            m.brdf_y
        );
    }
}

/// The three orientations of crêpe de chine measure differently (its warp and weft
/// differ), and its strongest feature — the backscatter of the warp's tilted
/// sections, on the source side at ψ = 0° — is where the model puts it.
#[tokio::test(start_paused = true)]
async fn crepe_de_chine_is_anisotropic_and_backscatters_where_the_model_says() {
    let mut cfg = small_plan();
    cfg.geometry.incidence_deg = AngleSet::List(vec![30.0]);
    cfg.geometry.view_deg = AngleSet::List((-16..=16).map(|k| 5.0 * f64::from(k)).collect());
    cfg.geometry.orientation_deg = AngleSet::List(vec![0.0, 45.0, 90.0]);
    let events = sweep(SimConfig::default(), &cfg).await;
    let pts = points(&events);
    let curve = |o: f64| -> Vec<(f64, f64)> {
        pts.iter()
            .filter(|(_, m)| m.orientation == o)
            .map(|(_, m)| (m.pose.rcv, m.brdf_y))
            .collect()
    };
    let fabric = Fabric::preset("silk-crepe-de-chine").unwrap();
    for o in [0.0, 45.0, 90.0] {
        let c = curve(o);
        assert!(c.len() > 25, "ψ {o}°: {} points", c.len());
        // Measured and modelled curves peak at the same view (5° grid), within the blur of the aperture.
        let peak = |xs: &[(f64, f64)]| xs.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0;
        let model: Vec<(f64, f64)> = c
            .iter()
            .map(|&(rcv, _)| {
                let (l, v) = sample_directions(30.0, rcv, 0.0, o);
                (rcv, fabric.eval(l, v))
            })
            .collect();
        assert_eq!(peak(&c), peak(&model), "ψ {o}°: measured {c:?}");
        for ((_, got), (_, want)) in c.iter().zip(&model) {
            assert!(((got - want) / want).abs() < 0.05, "ψ {o}°: {got} vs {want}");
        }
    }
    // Warp along the plane of incidence: the backscatter peak, on the source side.
    let c0 = curve(0.0);
    let peak0 = c0.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
    assert!(peak0.0 < -20.0, "{peak0:?}");
    // The orientations differ by far more than the noise.
    let (c0, c90) = (curve(0.0), curve(90.0));
    let differ = c0
        .iter()
        .zip(&c90)
        .filter(|(a, b)| ((a.1 - b.1) / b.1).abs() > 0.2)
        .count();
    assert!(differ > 5, "{c0:?} vs {c90:?}");
}

#[tokio::test(start_paused = true)]
async fn with_wire_faults_on_the_sweep_measures_exactly_what_it_measures_without() {
    let clean = sweep(
        SimConfig {
            seed: 11,
            ..SimConfig::default()
        },
        &small_plan(),
    )
    .await;
    let faulty_sim = SimConfig {
        seed: 11,
        faults: FaultConfig::wire(0.02),
        ..SimConfig::default()
    };
    let faulty = sweep(faulty_sim, &small_plan()).await;
    let (a, b) = (points(&clean), points(&faulty));
    assert_eq!(a.len(), b.len());
    for ((ra, ma), (rb, mb)) in a.iter().zip(&b) {
        assert_eq!(ra.counts, rb.counts, "seq {}", ma.seq);
        assert_eq!(
            (&ma.beta, &ma.flags, ma.pose),
            (&mb.beta, &mb.flags, mb.pose),
            "seq {}",
            ma.seq
        );
    }
}

#[tokio::test(start_paused = true)]
async fn a_resetting_instrument_is_re_homed_and_every_point_is_still_measured() {
    let sim = SimConfig {
        seed: 4,
        faults: FaultConfig {
            reset: 0.05,
            ..FaultConfig::default()
        },
        ..SimConfig::default()
    };
    let events = sweep(sim, &small_plan()).await;
    let notes = events
        .iter()
        .filter(|e| matches!(e, SweepEvent::Note(n) if n.contains("reset")))
        .count();
    assert!(notes >= 1, "resets happened and were noted");
    let mut keys: Vec<_> = points(&events)
        .iter()
        .map(|(_, m)| {
            (
                m.orientation as i64,
                m.pose.inc.round() as i64,
                m.pose.rcv.round() as i64,
            )
        })
        .collect();
    let n = keys.len();
    keys.sort();
    keys.dedup();
    assert_eq!((n, keys.len()), (24, 24), "every point once");
}

/// Asks the runner to stop once it has seen `after` points.
struct StopAfter {
    after: usize,
    seen: usize,
    stop: Arc<AtomicBool>,
    inner: Collect,
}

impl Sink for StopAfter {
    fn emit(&mut self, e: &SweepEvent) -> Result<(), SinkError> {
        if matches!(e, SweepEvent::Point { .. }) {
            self.seen += 1;
            if self.seen == self.after {
                self.stop.store(true, Ordering::SeqCst);
            }
        }
        self.inner.emit(e)
    }
}

#[tokio::test(start_paused = true)]
async fn a_stop_request_ends_after_the_current_point_and_the_rest_resumes() {
    let stop = Arc::new(AtomicBool::new(false));
    let mut first = StopAfter {
        after: 7,
        seen: 0,
        stop: stop.clone(),
        inner: Collect::default(),
    };
    let r = sweep_with(
        SimConfig::default(),
        &small_plan(),
        &mut first,
        stop,
        &Progress::default(),
    )
    .await;
    assert!(matches!(r, Err(RunError::Stopped)));
    assert!(matches!(first.inner.0.last(), Some(SweepEvent::Stopped { .. })));
    let done = points(&first.inner.0);
    assert_eq!(done.len(), 7);
    let plan = small_plan().plan().unwrap();
    let progress = Progress {
        done: plan.steps.iter().take(7).map(|s| s.point.key()).collect(),
        next_seq: 8,
        next_ref: 100,
        ..Progress::default()
    };
    let mut rest = Collect::default();
    let n = sweep_with(
        SimConfig::default(),
        &small_plan(),
        &mut rest,
        Arc::new(AtomicBool::new(false)),
        &progress,
    )
    .await
    .unwrap();
    assert_eq!(n, plan.steps.len() - 7);
    let seqs: Vec<u64> = points(&rest.0).iter().map(|(_, m)| m.seq).collect();
    assert_eq!(seqs.first(), Some(&8));
    assert!(matches!(rest.0.last(), Some(SweepEvent::Finished { .. })));
}

/// The rounds an adaptive sweep emitted.
fn rounds(events: &[SweepEvent]) -> Vec<&gonio::sweep::adaptive::Round> {
    events
        .iter()
        .filter_map(|e| match e {
            SweepEvent::Round(r) => Some(r.as_ref()),
            _ => None,
        })
        .collect()
}

#[tokio::test(start_paused = true)]
async fn an_adaptive_sweep_measures_what_its_rounds_choose_and_stops_at_the_target() {
    use gonio::sweep::adaptive::{Decision, StopReason};
    let sim = SimConfig {
        sample: SampleConfig::silk_ward(),
        ..SimConfig::default()
    };
    let mut cfg = SweepConfig::default();
    cfg.adaptive.enabled = true;
    cfg.adaptive.models = vec!["silk-ward".into()];
    cfg.adaptive.restarts = 2;
    let events = sweep(sim, &cfg).await;
    let rs = rounds(&events);
    // The points measured are the rounds' picks, in order, each once.
    let mut chosen = Vec::new();
    for r in &rs {
        if let Decision::Measure(p) = &r.decision {
            chosen.extend(p.iter().map(|p| p.point));
        }
    }
    let measured: Vec<_> = points(&events)
        .iter()
        .map(|(_, m)| (m.orientation, m.pose.inc.round(), m.pose.rcv.round()))
        .collect();
    let picked: Vec<_> = chosen.iter().map(|p| (p.orientation, p.inc, p.rcv)).collect();
    assert_eq!(measured, picked);
    let last = rs.last().unwrap();
    assert_eq!(last.decision, Decision::Stop(StopReason::Target), "{:?}", last.assessed);
    let (_, worst) = last.assessed[0].worst().unwrap();
    assert!(worst <= 0.02 && last.fits, "{:?}", last.assessed);
    // Far fewer points than the grid's 1 146.
    assert!(measured.len() < 400, "{}", measured.len());
    assert!(matches!(events.last(), Some(SweepEvent::Finished { .. })));
}

#[tokio::test(start_paused = true)]
async fn fetching_during_the_next_move_saves_instrument_time_and_changes_no_value() {
    // A link at GSP's default rate, so a spectrum takes time to fetch, and a lamp
    // and detector that do not drift, so the same scans read the same at any time.
    let mut sim = SimConfig::default();
    sim.link.baud = 38_400;
    sim.lamp.drift_per_hour = 0.0;
    sim.lamp.warmup_depth = 0.0;
    sim.detector.temp_rise_c = 0.0;
    let run = |overlap: bool| {
        let mut cfg = small_plan();
        cfg.pipeline.fetch_during_move = overlap;
        let sim = sim.clone();
        async move {
            let start = tokio::time::Instant::now();
            let events = sweep(sim, &cfg).await;
            (events, start.elapsed().as_secs_f64())
        }
    };
    let (plain, plain_s) = run(false).await;
    let (overlapped, overlapped_s) = run(true).await;
    let (a, b) = (points(&plain), points(&overlapped));
    assert_eq!(a.len(), 24);
    assert_eq!(a.len(), b.len());
    for ((ra, ma), (rb, mb)) in a.iter().zip(&b) {
        assert_eq!(ra.counts, rb.counts, "point {}", ma.seq);
        assert_eq!(
            (ma.pose, &ma.beta, ma.brdf_y),
            (mb.pose, &mb.beta, mb.brdf_y),
            "point {}",
            ma.seq
        );
    }
    // Each overlapped point saves most of a spectrum's transfer (some 0.1 s at 38 400 baud).
    let saved = (plain_s - overlapped_s) / a.len() as f64;
    assert!(saved > 0.05, "{plain_s} s against {overlapped_s} s");
}

/// Seconds from the end of the warm-up to the last point: the first
/// reference, a dark at the first white's pose, less its move and scan.
fn measuring_s(cfg: &SweepConfig, events: &[SweepEvent]) -> f64 {
    use gonio::sweep::references::Clock;
    let clock = Clock::new(cfg);
    let dark = events
        .iter()
        .find_map(|e| match e {
            SweepEvent::Reference(r) => Some(r),
            _ => None,
        })
        .unwrap();
    assert_eq!(dark.kind, gonio::sweep::event::ScanKind::Dark);
    let pose = [dark.pose.inc, dark.pose.rcv, dark.pose.tilt, dark.pose.rot];
    let t0 = dark.t_s - clock.travel_s(&gonio::sweep::plan::HOME, &pose) - clock.scan_s();
    points(events).last().unwrap().0.t_s - t0
}

#[tokio::test(start_paused = true)]
async fn whites_in_passes_save_instrument_time_and_the_plan_estimates_it() {
    use gonio::sweep::event::ScanKind;
    use gonio::sweep::references::ReferenceSchedule;
    let run = |schedule: ReferenceSchedule| async move {
        let mut cfg = SweepConfig::default();
        cfg.references.schedule = schedule;
        let events = sweep(SimConfig::default(), &cfg).await;
        (cfg, events)
    };
    let mut seconds = Vec::new();
    for schedule in [ReferenceSchedule::Passes, ReferenceSchedule::OnDemand] {
        let (cfg, events) = run(schedule).await;
        let refs: Vec<&RawScan> = events
            .iter()
            .filter_map(|e| match e {
                SweepEvent::Reference(r) => Some(r),
                _ => None,
            })
            .collect();
        let pts = points(&events);
        assert_eq!(pts.len(), 1146);
        let measured_s = measuring_s(&cfg, &events);
        let estimate_s = cfg.plan().unwrap().total_s;
        assert!(
            (measured_s / estimate_s - 1.0).abs() < 0.01,
            "{schedule:?}: measured {measured_s} s, estimated {estimate_s} s"
        );
        // Which point each white came before.
        let whites: Vec<(f64, usize)> = refs
            .iter()
            .filter(|r| r.kind == ScanKind::White)
            .map(|w| (w.t_s, pts.iter().filter(|(r, _)| r.t_s < w.t_s).count()))
            .collect();
        match schedule {
            ReferenceSchedule::Passes => {
                // Every white is taken just before an orientation's first point, never inside a run.
                for &(_, before) in &whites {
                    assert!(before % 382 == 0, "a white after point {before}");
                }
                // All five at ψ 0°; at ψ 90° those that would pass 15 min before their last point.
                assert_eq!(whites.iter().filter(|w| w.1 == 0).count(), 5);
                assert!(whites.iter().any(|w| w.1 == 764));
            }
            ReferenceSchedule::OnDemand => {
                // One per incidence, each where its incidence begins at ψ 0°.
                assert_eq!(whites.len(), 5);
                assert!(whites.iter().all(|w| w.1 < 382));
            }
        }
        seconds.push(measured_s);
    }
    assert!(
        seconds[0] + 20.0 < seconds[1],
        "passes {} s, on demand {} s",
        seconds[0],
        seconds[1]
    );
}

#[tokio::test(start_paused = true)]
async fn an_adaptive_sweep_keeps_its_time_budget_by_the_instrument_clock() {
    use gonio::sweep::adaptive::{Decision, StopReason};
    let mut cfg = SweepConfig::default();
    cfg.adaptive.enabled = true;
    cfg.adaptive.models = vec!["silk-ward".into()];
    cfg.adaptive.restarts = 2;
    cfg.adaptive.max_time_s = 260.0;
    // The fabric, which silk-ward does not fit: rounds fill by residual across incidences and orientations.
    let events = sweep(SimConfig::default(), &cfg).await;
    let rs = rounds(&events);
    assert!(rs.len() >= 3, "{} rounds", rs.len());
    assert_eq!(rs.last().unwrap().decision, Decision::Stop(StopReason::Time));
    let s = measuring_s(&cfg, &events);
    // Cut where the estimate would pass the budget: within a point of it, and not over by more than 0.5 %.
    assert!(
        s <= 1.005 * cfg.adaptive.max_time_s && s > cfg.adaptive.max_time_s - 10.0,
        "{s} s"
    );
}
