//! The sweep runner: home, warm up, references, then every planned point.
//!
//! Layer 4. Drives any [`Instrument`] and emits
//! [`SweepEvent`]s into a sink; it knows nothing of files or terminals. A
//! reset instrument is re-homed and the point measured again; a lost link, a
//! limit switch or a lamp failure stops the sweep cleanly after the last
//! finished point, as does a stop request (Ctrl-C), after parking.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use tokio::time::Instant;

use super::adaptive::{Chooser, Decision, Observation, StopReason};
use super::event::{Flag, RawScan, ScanKind, Sink, SinkError, SweepEvent};
use super::plan::{ExposureMode, HOME, Plan, Point, SweepConfig, WarmupPolicy};
use super::reduce::{self, WhiteRef};
use super::references::{AGE_MARGIN_S, Clock, ReferenceSchedule, fresh, runs, white_key, whites_due};
use crate::brdf::PtfeWhite;
use crate::color::Weights;
use crate::instrument::{Instrument, InstrumentError, Reading};
use crate::protocol::command::{HolderSlot, Pose};
use crate::transport::tap::WireClock;
use crate::units::phase_angle;

/// Why a sweep ended early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The instrument failed or could not be reached.
    #[error("instrument: {0}")]
    Device(#[from] InstrumentError),
    /// The session could not be written.
    #[error("session: {0}")]
    Sink(#[from] SinkError),
    /// The user asked to stop.
    #[error("stopped on request after the current point; resume to finish")]
    Stopped,
    /// The plan's `[adaptive]` settings cannot be carried out.
    #[error("sweep plan: {0}")]
    Plan(#[from] crate::domain::OutOfDomain),
}

pub use super::plan::Progress;

/// A request to stop the sweep, asked from outside (Ctrl-C) and seen by the
/// runner between points and during the lamp's warm-up; clones share it.
#[derive(Clone)]
pub struct StopSignal(Arc<dyn Fn() -> bool + Send + Sync>);

impl StopSignal {
    /// A stop asked for when `requested` says so (a replay asks where the recording did).
    pub fn when(requested: impl Fn() -> bool + Send + Sync + 'static) -> StopSignal {
        StopSignal(Arc::new(requested))
    }

    /// A stop that is never asked for.
    pub fn never() -> StopSignal {
        StopSignal::when(|| false)
    }

    /// Whether a stop has been asked for.
    pub fn requested(&self) -> bool {
        (self.0)()
    }
}

/// A stop asked for by setting the flag.
impl From<Arc<AtomicBool>> for StopSignal {
    fn from(flag: Arc<AtomicBool>) -> StopSignal {
        StopSignal::when(move || flag.load(Ordering::SeqCst))
    }
}

/// Resets survived before a step is given up.
const RESET_RETRIES: u32 = 3;

/// Runs one sweep.
pub struct Runner<'a, I, S> {
    d: &'a mut I,
    cfg: &'a SweepConfig,
    clock_model: Clock<'a>,
    plan: &'a Plan,
    sink: &'a mut S,
    stop: StopSignal,
    weights: Weights,
    cal: PtfeWhite,
    start: Instant,
    clock: Option<WireClock>,
    at: [f64; 4],
    /// Where a move started during the last fetch is going (`fetch_during_move`).
    moving: Option<[f64; 4]>,
    exposure: (u32, u8),
    darks: HashMap<u32, RawScan>,
    whites: HashMap<i64, WhiteRef>,
    drift_flag: bool,
    seq: u64,
    next_ref: u64,
    measured: usize,
}

impl<'a, I: Instrument, S: Sink> Runner<'a, I, S> {
    /// A runner for `plan`, emitting into `sink`; `stop` asks it to stop after the current point.
    pub fn new(
        d: &'a mut I,
        cfg: &'a SweepConfig,
        plan: &'a Plan,
        sink: &'a mut S,
        stop: impl Into<StopSignal>,
    ) -> Self {
        // The model's moves are the runner's: round the source, or straight where the arms pass.
        let clock_model = Clock::new(cfg).going_straight(!d.goes_round_the_source());
        Runner {
            d,
            cfg,
            clock_model,
            plan,
            sink,
            stop: stop.into(),
            weights: Weights::new(cfg.colorimetry),
            cal: cfg.white,
            start: Instant::now(),
            clock: None,
            at: HOME,
            moving: None,
            exposure: (0, u8::MAX),
            darks: HashMap::new(),
            whites: HashMap::new(),
            drift_flag: false,
            seq: 1,
            next_ref: 1,
            measured: 0,
        }
    }

    /// Times the sweep by `clock`, the time of the latest byte on the wire,
    /// instead of its own clock: a row is then dated by the reply it reduces,
    /// as the transcript records it, and a replay of a session measured in
    /// real time dates it the same.
    pub fn with_clock(mut self, clock: WireClock) -> Self {
        self.clock = Some(clock);
        self
    }

    fn clear(&self) -> f64 {
        self.clock_model.clear()
    }

    /// The waypoints round the source from `a` to `b`: none where the straight
    /// path is clear, or where the instrument's arms pass each other.
    fn route(&self, a: &[f64; 4], b: &[f64; 4]) -> Vec<[f64; 4]> {
        self.clock_model.route(a, b)
    }

    fn t(&self) -> f64 {
        match &self.clock {
            Some(c) => c.now(),
            None => self.start.elapsed().as_secs_f64(),
        }
    }

    fn emit(&mut self, e: SweepEvent) -> Result<(), RunError> {
        Ok(self.sink.emit(&e)?)
    }

    /// Moves to `target`, round the source if the straight path would pass it
    /// (first finishing a move started during a fetch, which may be there already).
    async fn go(&mut self, target: [f64; 4]) -> Result<(), InstrumentError> {
        if let Some(m) = self.moving.take() {
            self.d.finish_move().await?;
            self.at = m;
            if m == target {
                return Ok(());
            }
        }
        for w in self.route(&self.at, &target) {
            self.d.move_to(Pose::from_array(w)).await?;
            self.at = w;
        }
        self.d.move_to(Pose::from_array(target)).await?;
        self.at = target;
        Ok(())
    }

    async fn home(&mut self) -> Result<(), InstrumentError> {
        // Homing supersedes a move under way.
        self.moving = None;
        let mut tries = 0;
        loop {
            match self.d.home().await {
                Err(e) if e.is_reset() && tries < RESET_RETRIES => tries += 1,
                other => {
                    self.at = HOME;
                    return other;
                }
            }
        }
    }

    async fn set_exposure(&mut self, int_ms: u32, range: u8) -> Result<(), InstrumentError> {
        if self.exposure != (int_ms, range) {
            self.d.set_exposure(int_ms, self.cfg.exposure.avg, range).await?;
            self.exposure = (int_ms, range);
        }
        Ok(())
    }

    fn raw(&self, id: u64, kind: ScanKind, pose: Pose, s: &Reading) -> RawScan {
        RawScan {
            id,
            kind,
            t_s: self.t(),
            pose,
            int_ms: s.int_ms,
            avg: s.avg,
            range: s.range,
            temp_c: s.temp_c,
            counts: s.values.clone(),
            unit: s.unit,
        }
    }

    fn nominal(&self, int_ms: u32) -> Duration {
        Duration::from_millis(u64::from(self.cfg.exposure.avg) * (u64::from(int_ms) + 10))
    }

    /// A fresh dark at `int_ms` (taken now if missing or too old).
    async fn dark(&mut self, int_ms: u32, range: u8) -> Result<RawScan, RunError> {
        if let Some(d) = self.darks.get(&int_ms)
            && self.t() - d.t_s <= self.cfg.references.dark_max_age_s
        {
            return Ok(d.clone());
        }
        self.set_exposure(int_ms, range).await?;
        let pose = Pose::from_array(self.at);
        let raw = match self.d.dark(self.nominal(int_ms)).await? {
            Some(s) => {
                let raw = self.raw(self.next_ref, ScanKind::Dark, pose, &s);
                self.next_ref += 1;
                self.emit(SweepEvent::Reference(raw.clone()))?;
                raw
            }
            // A detector that subtracts its own dark: a zero dark, id 0, never recorded.
            None => RawScan {
                id: 0,
                kind: ScanKind::Dark,
                t_s: self.t(),
                pose,
                int_ms,
                avg: self.cfg.exposure.avg,
                range,
                temp_c: f64::NAN,
                counts: vec![0.0; crate::hw::GRID_POINTS],
                unit: crate::sweep::event::SpectrumUnit::Radiance,
            },
        };
        self.darks.insert(int_ms, raw.clone());
        Ok(raw)
    }

    /// Scans with the configured exposure, shortening it (then lowering the
    /// gain) while the scan saturates, in auto mode. Returns the scan, its dark
    /// and whether it is still saturated. With `next`, each scan starts the
    /// move there once its exposure is over, and a scan that clipped after all
    /// comes back for another.
    async fn auto_scan(&mut self, next: Option<[f64; 4]>) -> Result<(Reading, RawScan, bool), RunError> {
        let e = &self.cfg.exposure;
        let (mut int_ms, mut range, min_int, auto) = (e.int_ms, e.range, e.min_int_ms, e.mode == ExposureMode::Auto);
        loop {
            let dark = self.dark(int_ms, range).await?;
            self.set_exposure(int_ms, range).await?;
            let here = self.at;
            let s = match next {
                Some(n) => {
                    let (s, moving) = self
                        .d
                        .scan_then_start_move(self.nominal(int_ms), Pose::from_array(n))
                        .await?;
                    if moving {
                        self.moving = Some(n);
                        if s.saturated > 0 && auto && (int_ms > min_int || range < 2) {
                            self.go(here).await?;
                        }
                    }
                    s
                }
                None => self.d.scan(self.nominal(int_ms)).await?,
            };
            if s.saturated == 0 || !auto {
                let sat = s.saturated > 0;
                return Ok((s, dark, sat));
            }
            if int_ms > min_int {
                int_ms = (int_ms / 2).max(min_int);
            } else if range < 2 {
                range += 1;
                int_ms = e.int_ms;
            } else {
                return Ok((s, dark, true));
            }
        }
    }

    /// Takes the white for `inc` where it is measured, putting the standard in the beam and back.
    async fn take_white(&mut self, inc: f64, orientation: f64) -> Result<WhiteRef, RunError> {
        self.go(self.clock_model.white_pose(inc, orientation)).await?;
        self.d.holder(HolderSlot::White).await?;
        let r = self.auto_scan(None).await;
        self.d.holder(HolderSlot::Sample).await?;
        let (s, dark, _) = r?;
        self.keep_white(inc, s, dark).await
    }

    /// The whites `run` needs, taken together before it in one pass along
    /// the incidences, the standard put in the beam once ([`ReferenceSchedule::Passes`]).
    async fn white_pass(&mut self, run: &[Point]) -> Result<(), RunError> {
        let now = self.t();
        let whites = &self.whites;
        let due = whites_due(&self.clock_model, self.at, run, now, |k| {
            whites.get(&k).map(|w| w.white.t_s)
        });
        let Some(&first) = due.first() else {
            return Ok(());
        };
        let orientation = run[0].orientation;
        self.go(self.clock_model.white_pose(first, orientation)).await?;
        self.d.holder(HolderSlot::White).await?;
        let r = self.white_stops(&due, orientation).await;
        self.d.holder(HolderSlot::Sample).await?;
        r
    }

    /// With the standard in the beam, the white of each of `incs` in turn.
    async fn white_stops(&mut self, incs: &[f64], orientation: f64) -> Result<(), RunError> {
        for &inc in incs {
            let pose = self.clock_model.white_pose(inc, orientation);
            if self.at != pose {
                self.go(pose).await?;
            }
            let (s, dark, _) = self.auto_scan(None).await?;
            self.keep_white(inc, s, dark).await?;
        }
        Ok(())
    }

    /// Records white scan `s` (with its `dark`), just taken at `inc`, and
    /// keeps it as that incidence's white, noting lamp drift since the last.
    async fn keep_white(&mut self, inc: f64, s: Reading, dark: RawScan) -> Result<WhiteRef, RunError> {
        let pose = self.d.positions().await?;
        let raw = self.raw(self.next_ref, ScanKind::White, pose, &s);
        let key = white_key(inc);
        if let Some(old) = self.whites.get(&key) {
            // Signal summed over the spectrum, per unit of gain and time: one channel alone is too noisy.
            let signal = |w: &RawScan, d: &RawScan| {
                let s: f64 = w.counts.iter().zip(&d.counts).map(|(a, b)| a - b).sum();
                s / (10f64.powi(-i32::from(w.range)) * f64::from(w.int_ms))
            };
            let ratio = signal(&raw, &dark) / signal(&old.white, &old.dark);
            if (ratio - 1.0).abs() > 0.001 {
                self.drift_flag = true;
                let note = format!(
                    "white at θi {inc}° changed by {:+.2} %: lamp drift corrected",
                    100.0 * (ratio - 1.0)
                );
                self.emit(SweepEvent::Note(note))?;
            }
        }
        let white = WhiteRef {
            id: self.next_ref,
            white: raw.clone(),
            dark,
        };
        self.whites.insert(key, white.clone());
        self.next_ref += 1;
        self.emit(SweepEvent::Reference(raw))?;
        Ok(white)
    }

    /// Whether the move to `n` may start while `p`'s spectrum is fetched: the
    /// plan allows it, the path needs no detour, and `n` will find its white fresh.
    fn overlaps(&self, p: &Point, n: &Point) -> bool {
        let fresh = self.whites.get(&white_key(n.inc)).is_some_and(|w| {
            fresh(
                w.white.t_s,
                self.t() + AGE_MARGIN_S,
                self.cfg.references.white_recheck_s,
            )
        });
        self.cfg.pipeline.fetch_during_move && fresh && self.route(&p.pose(), &n.pose()).is_empty()
    }

    /// Measures `p`; `next` is the point to be measured after it, if known.
    async fn measure(&mut self, p: Point, next: Option<Point>) -> Result<Observation, RunError> {
        let key = white_key(p.inc);
        let recheck = self.cfg.references.white_recheck_s;
        let now = self.t();
        let cached = self
            .whites
            .get(&key)
            .filter(|w| fresh(w.white.t_s, now, recheck))
            .cloned();
        let white = match cached {
            Some(w) => w,
            None => self.take_white(p.inc, p.orientation).await?,
        };
        self.go(p.pose()).await?;
        let pose = self.d.positions().await?;
        let next = next.filter(|n| self.overlaps(&p, n)).map(|n| n.pose());
        let (s, dark, saturated) = self.auto_scan(next).await?;
        let raw = self.raw(self.seq, ScanKind::Sample, pose, &s);
        let mut flags = reduce::scan_flags(
            &raw,
            saturated,
            phase_angle(pose.inc, pose.rcv, pose.tilt),
            self.clear(),
        );
        if s.warmup {
            flags.push(Flag::Warmup);
        }
        if s.dark_stale {
            flags.push(Flag::DarkStale);
        }
        if self.drift_flag {
            flags.push(Flag::DriftCorr);
        }
        let m = reduce::measurement(
            self.seq,
            p.orientation,
            &raw,
            &dark,
            &white,
            &self.cal,
            &self.weights,
            flags,
        );
        let a = m.angles;
        let seen = Observation {
            point: p,
            angles: [a.theta_i, a.phi_i, a.theta_o, a.phi_o],
            fr: m.brdf_y,
            u_rel: m.u_beta_rel,
        };
        self.emit(SweepEvent::Point { raw, m: Box::new(m) })?;
        self.seq += 1;
        self.measured += 1;
        Ok(seen)
    }

    async fn park(&mut self) {
        if let Err(e) = self.go(HOME).await {
            tracing::warn!("could not park the instrument: {e}");
        }
    }

    /// Runs the sweep from `progress`; returns the number of points measured.
    pub async fn run(&mut self, progress: &Progress) -> Result<usize, RunError> {
        self.seq = progress.next_seq.max(1);
        self.next_ref = progress.next_ref.max(1);
        let r = if self.cfg.adaptive.enabled {
            let chooser = Chooser::new(self.cfg, self.plan)?.going_straight(!self.d.goes_round_the_source());
            let total = chooser.point_budget();
            self.emit(SweepEvent::Started {
                total,
                remaining: total.saturating_sub(progress.done.len()),
            })?;
            self.run_adaptive(progress, &chooser).await
        } else {
            let todo: Vec<Point> = self
                .plan
                .steps
                .iter()
                .map(|s| s.point)
                .filter(|p| !progress.done.contains(&p.key()))
                .collect();
            self.emit(SweepEvent::Started {
                total: self.plan.steps.len(),
                remaining: todo.len(),
            })?;
            self.run_points(&todo).await
        };
        match &r {
            Ok(_) => {
                self.park().await;
                self.emit(SweepEvent::Finished {
                    measured: self.measured,
                })?;
            }
            Err(RunError::Stopped) => {
                self.park().await;
                self.emit(SweepEvent::Stopped {
                    reason: "stopped on request".into(),
                })?;
            }
            Err(RunError::Device(e)) => {
                if !e.is_link_lost() {
                    self.park().await;
                }
                self.emit(SweepEvent::Stopped { reason: e.to_string() })?;
            }
            Err(RunError::Sink(_) | RunError::Plan(_)) => {}
        }
        r.map(|()| self.measured)
    }

    async fn run_points(&mut self, todo: &[Point]) -> Result<(), RunError> {
        self.prepare().await?;
        self.measure_points(todo).await?;
        Ok(())
    }

    /// Measures `todo` in order, each run of one orientation after its white pass where the plan takes passes.
    async fn measure_points(&mut self, todo: &[Point]) -> Result<Vec<Observation>, RunError> {
        let passes = self.cfg.references.schedule == ReferenceSchedule::Passes;
        let mut seen = Vec::with_capacity(todo.len());
        let mut k = 0;
        for run in runs(todo) {
            for (j, p) in run.iter().enumerate() {
                let first = (j == 0).then_some(run);
                // The move to the next run waits for its pass, which may go to a white first.
                let next = todo.get(k + 1).copied().filter(|_| !(passes && j + 1 == run.len()));
                seen.push(self.measure_point(*p, next, first).await?);
                k += 1;
            }
        }
        Ok(seen)
    }

    /// An adaptive sweep: the coarse pass, then each round chosen from the
    /// rows of the rounds before it. A resumed run goes through the rounds
    /// again from the rows on disk, measuring only the points they lack, so
    /// it chooses what the interrupted run chose.
    async fn run_adaptive(&mut self, progress: &Progress, chooser: &Chooser<'_>) -> Result<(), RunError> {
        self.prepare().await?;
        let mut observed: Vec<Observation> = progress.observed.clone();
        let mut rounds: Vec<Vec<Point>> = Vec::new();
        let mut round = chooser.coarse();
        loop {
            if let Decision::Measure(picks) = &round.decision
                && picks.is_empty()
            {
                round.decision = Decision::Stop(StopReason::Grid);
            }
            self.emit(SweepEvent::Round(Box::new(round.clone())))?;
            let Decision::Measure(picks) = &round.decision else {
                return Ok(());
            };
            rounds.push(picks.iter().map(|p| p.point).collect());
            let todo: Vec<Point> = picks
                .iter()
                .map(|p| p.point)
                .filter(|p| !progress.done.contains(&p.key()))
                .collect();
            observed.extend(self.measure_points(&todo).await?);
            round = chooser.next(round.index + 1, &rounds, &observed);
        }
    }

    /// Measures `p` (then `next`), re-homing after a reset; sees a stop
    /// request first. The first point of a `run` takes the run's white pass before it.
    async fn measure_point(
        &mut self,
        p: Point,
        next: Option<Point>,
        run: Option<&[Point]>,
    ) -> Result<Observation, RunError> {
        if self.stop.requested() {
            self.emit(SweepEvent::StopRequested)?;
            return Err(RunError::Stopped);
        }
        if let Some(run) = run
            && self.cfg.references.schedule == ReferenceSchedule::Passes
        {
            // A pass is many steps: its reset budget starts again with each reference it keeps.
            let mut resets = 0;
            loop {
                let kept = self.next_ref;
                match self.white_pass(run).await {
                    Err(RunError::Device(e)) if e.is_reset() && (resets < RESET_RETRIES || self.next_ref > kept) => {
                        resets = if self.next_ref > kept { 1 } else { resets + 1 };
                        self.re_home(&e).await?;
                    }
                    other => {
                        other?;
                        break;
                    }
                }
            }
        }
        let mut resets = 0;
        loop {
            match self.measure(p, next).await {
                Err(RunError::Device(e)) if e.is_reset() && resets < RESET_RETRIES => {
                    resets += 1;
                    self.re_home(&e).await?;
                }
                other => return other,
            }
        }
    }

    /// After reset `e`: says so, and homes again.
    async fn re_home(&mut self, e: &InstrumentError) -> Result<(), RunError> {
        self.emit(SweepEvent::Note(format!("{}: re-homing", e.reset_context())))?;
        Ok(self.home().await?)
    }

    /// Homes, lights the lamp and waits for it as the plan says.
    async fn prepare(&mut self) -> Result<(), RunError> {
        self.home().await?;
        self.d.lamp_on().await?;
        match self.cfg.references.warmup {
            WarmupPolicy::Wait => {
                let (stop, sink) = (&self.stop, &mut *self.sink);
                // A sink that fails (a full disk) ends the wait as a stop would.
                let sink_error = std::cell::RefCell::new(None);
                let warm = self
                    .d
                    .wait_lamp_ready_or(
                        Duration::from_secs_f64(self.cfg.references.warmup_max_s),
                        |left_s| {
                            if let Err(e) = sink.emit(&SweepEvent::Warmup { left_s }) {
                                *sink_error.borrow_mut() = Some(e);
                            }
                        },
                        || sink_error.borrow().is_some() || stop.requested(),
                    )
                    .await?;
                if let Some(e) = sink_error.into_inner() {
                    return Err(e.into());
                }
                if !warm {
                    self.emit(SweepEvent::StopRequested)?;
                    return Err(RunError::Stopped);
                }
            }
            WarmupPolicy::Warn => {
                self.emit(SweepEvent::Note(
                    "not waiting for the lamp: points are flagged WARMUP".into(),
                ))?;
            }
        }
        Ok(())
    }
}
