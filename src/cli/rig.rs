//! `--instrument PROFILE`: sweeps on a rig an instrument profile composes,
//! over its real ports or, with `--sim`, on its simulated devices.

use std::collections::{BTreeMap, VecDeque};
use std::io::{BufRead, Write};
use std::path::Path;

use anyhow::{Context, Result};

use super::UsageError;
use super::sweep::{Source, Wire};
use crate::hw::{Detector, MotionController};
use crate::instrument::InstrumentError;
use crate::instrument::devices::{self, AnyController, AnyDetector};
use crate::instrument::profile::Profile;
use crate::instrument::rig::{Part, Prompter, Reopen, Request, Rig};
use crate::instrument::simulate::{self, BenchHand};
use crate::session::transcript::SharedRecorder;
use crate::sim::SimConfig;
use crate::sim::rig::DeviceFaults;
use crate::sweep::plan::Plan;
use crate::transport::replay::ReplayHandle;
use crate::transport::tap::{Tap, WireClock};
use crate::transport::{BoxedTransport, serial, tcp};

/// The composed instrument of a sweep on a rig.
pub type RigInstrument = Rig<AnyController, AnyDetector>;

/// A rig's ports, opened but not yet driven.
pub(super) struct RigWire {
    /// The profile.
    pub profile: Profile,
    /// Each controller's transport, by name.
    pub ports: BTreeMap<String, BoxedTransport>,
    /// When replaying: each port's recording.
    pub recordings: BTreeMap<String, ReplayHandle>,
    /// Who puts whites in and takes darks where the rig cannot.
    pub hand: Box<dyn Prompter>,
    /// How a vanished port comes back.
    pub reopen: ReopenWith,
}

/// How a rig's vanished ports come back.
pub(super) enum ReopenWith {
    /// They do not (simulated in memory, where ports cannot vanish, or a one-off command).
    Never,
    /// The serial port at the same path, once it is there again.
    Serial,
    /// A replay: each port's later stretches of the recording, in order.
    Replay(BTreeMap<String, VecDeque<(BoxedTransport, ReplayHandle)>>),
}

/// Reopens a live rig's serial ports, tapped into the session's transcript.
struct SerialReopen {
    profile: Profile,
    recorder: SharedRecorder,
    start: tokio::time::Instant,
    clock: WireClock,
    /// The device each port's path named when it was opened.
    opened: BTreeMap<String, Option<(u64, u64)>>,
}

/// The device a path names now (device number and inode), if it names one.
fn device_at(path: &str) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
}

impl SerialReopen {
    fn new(profile: Profile, recorder: SharedRecorder, start: tokio::time::Instant, clock: WireClock) -> SerialReopen {
        let opened = profile
            .controllers
            .iter()
            .map(|(name, c)| (name.clone(), c.port.as_deref().and_then(device_at)))
            .collect();
        SerialReopen {
            profile,
            recorder,
            start,
            clock,
            opened,
        }
    }
}

impl Reopen<AnyController, AnyDetector> for SerialReopen {
    fn reopen(&mut self, name: &str) -> Option<Result<Part<AnyController, AnyDetector>, InstrumentError>> {
        let c = self.profile.controllers.get(name)?;
        // A TCP bridge is not waited for: only a serial port vanishes and comes back at its path.
        let path = c.port.as_ref()?;
        if !Path::new(path).exists() {
            return None;
        }
        let io = serial::open(path, c.baud()).ok()?;
        self.opened.insert(name.to_string(), device_at(path));
        let tap = Tap::on_shared_clock(io, self.recorder.port(name), self.start, self.clock.clone());
        Some(devices::open_one(&self.profile, name, Box::new(tap)))
    }

    fn note(&mut self, text: &str) {
        self.recorder.mark(text);
    }

    fn gone(&mut self, name: &str) -> bool {
        let Some(path) = self.profile.controllers.get(name).and_then(|c| c.port.as_deref()) else {
            return false;
        };
        device_at(path) != self.opened.get(name).copied().flatten()
    }
}

/// Hands a replayed rig each port's next stretch of the recording.
struct ReplayReopen {
    profile: Profile,
    recorder: SharedRecorder,
    clock: WireClock,
    stretches: BTreeMap<String, VecDeque<(BoxedTransport, ReplayHandle)>>,
    /// Each port's stretch being played.
    playing: BTreeMap<String, ReplayHandle>,
}

impl Reopen<AnyController, AnyDetector> for ReplayReopen {
    fn reopen(&mut self, name: &str) -> Option<Result<Part<AnyController, AnyDetector>, InstrumentError>> {
        let (io, handle) = self.stretches.get_mut(name)?.pop_front()?;
        self.playing.insert(name.to_string(), handle.clone());
        let tap = Tap::replaying_on_shared_clock(io, self.recorder.port(name), handle, self.clock.clone());
        Some(devices::open_one(&self.profile, name, Box::new(tap)))
    }

    fn note(&mut self, text: &str) {
        self.recorder.mark(text);
    }

    /// Gone where the recorded port was: its stretch played out and a later one follows.
    fn gone(&mut self, name: &str) -> bool {
        let more = self.stretches.get(name).is_some_and(|s| !s.is_empty());
        more && self.playing.get(name).is_some_and(|h| h.remaining() == 0)
    }
}

impl RigWire {
    /// Fits the plan to the rig (`Profile::fit_plan`), saying what it left out;
    /// a plan beyond the axes' travel is refused before anything moves.
    pub fn fit_plan(&self, plan: &mut Plan) -> Result<()> {
        let fit = self.profile.fit_plan(plan).map_err(UsageError)?;
        if fit.far_side_left_out > 0 {
            eprintln!("{}", far_side_words(fit.far_side_left_out));
        }
        Ok(())
    }

    /// Opens the drivers on the ports as they are, recording nothing (a one-off command).
    pub fn connect_untapped(self) -> Result<RigInstrument> {
        let (controllers, detector) = devices::open(&self.profile, self.ports)?;
        Ok(Rig::new(&self.profile, controllers, detector, self.hand)?)
    }

    /// Taps every port into the shared transcript on one clock and opens the drivers.
    pub fn connect(self, recorder: SharedRecorder) -> Result<(RigInstrument, WireClock)> {
        let clock = WireClock::default();
        let start = tokio::time::Instant::now();
        let first_stretches = self.recordings.clone();
        let mut recordings = self.recordings;
        let ports = self
            .ports
            .into_iter()
            .map(|(name, io)| {
                let rec = recorder.port(&name);
                let tap: BoxedTransport = match recordings.remove(&name) {
                    Some(h) => Box::new(Tap::replaying_on_shared_clock(io, rec, h, clock.clone())),
                    None => Box::new(Tap::on_shared_clock(io, rec, start, clock.clone())),
                };
                (name, tap)
            })
            .collect();
        let (controllers, detector) = devices::open(&self.profile, ports)?;
        let mut rig = Rig::new(&self.profile, controllers, detector, self.hand)?.with_clock(clock.clone());
        match self.reopen {
            ReopenWith::Never => {}
            ReopenWith::Serial => {
                rig = rig.with_reopen(Box::new(SerialReopen::new(
                    self.profile,
                    recorder,
                    start,
                    clock.clone(),
                )));
            }
            ReopenWith::Replay(stretches) => {
                rig = rig.with_reopen(Box::new(ReplayReopen {
                    profile: self.profile,
                    recorder,
                    clock: clock.clone(),
                    stretches,
                    playing: first_stretches,
                }));
            }
        }
        Ok((rig, clock))
    }
}

/// What a rig without a tilt axis, whose arms cannot pass, does with the far side of the source.
pub(super) fn far_side_words(n: usize) -> String {
    format!(
        "{n} points on the far side of the source left out: the detector arm can neither pass the source arm (arms_can_pass) nor go round it (no axes.tilt)"
    )
}

/// Every device's identity, one line: `stages: …; turntable: …; radiometer: …`.
pub(super) async fn identify(rig: &mut RigInstrument) -> Result<String> {
    let mut parts = Vec::new();
    for (name, c) in rig.controllers_mut() {
        parts.push(format!("{name}: {}", c.identify().await?.join(", ")));
    }
    parts.push(rig.detector_mut().identify().await?);
    Ok(parts.join("; "))
}

/// Reads an instrument profile (errors name file, line and key).
pub(super) fn load_profile(path: &Path) -> Result<Profile> {
    Ok(crate::config::load::<Profile>(path)?)
}

/// Asks the person at the rig, on the terminal, and waits for Enter.
struct Terminal;

impl Prompter for Terminal {
    fn ask(&mut self, request: Request) -> Result<(), String> {
        eprint!("gonio: {}, then press Enter ", request.words());
        let _ = std::io::stderr().flush();
        let mut line = String::new();
        match std::io::stdin().lock().read_line(&mut line) {
            Ok(0) => Err(format!("nobody at the terminal to {}", request.words())),
            Ok(_) => Ok(()),
            Err(e) => Err(format!("cannot read the terminal: {e}")),
        }
    }
}

/// A replay's hand: what a person did at the rig left nothing on the wire to reproduce.
pub(super) struct Replayed;

impl Prompter for Replayed {
    fn ask(&mut self, _request: Request) -> Result<(), String> {
        Ok(())
    }
}

/// [`open`]'s wire alone.
pub(super) async fn open_wire(
    profile: Profile,
    simulated: bool,
    sim: SimConfig,
    faults: DeviceFaults,
) -> Result<RigWire> {
    match open(profile, simulated, sim, faults).await?.wire {
        Wire::Rig(w) => Ok(*w),
        Wire::Gsp { .. } => Err(UsageError("a gsp-ascii profile is not a rig".into()).into()),
    }
}

/// Opens `profile`'s rig: its simulated devices (`simulated`, physics from
/// `sim`, faults on every port), or its ports.
pub(super) async fn open(profile: Profile, simulated: bool, sim: SimConfig, faults: DeviceFaults) -> Result<Source> {
    if simulated {
        eprintln!("using the simulated {} (seed {})", profile.instrument.name, sim.seed);
        let link = format!("built-in simulator of {}, seed {}", profile.instrument.name, sim.seed);
        return Ok(Source {
            seed: Some(sim.seed),
            sim: toml::Table::try_from(&sim).ok(),
            link,
            wire: Wire::Rig(Box::new(simulated_wire(profile, &sim, &faults))),
        });
    }
    let mut ports = BTreeMap::new();
    let mut links = Vec::new();
    for (name, c) in &profile.controllers {
        let io: BoxedTransport = match (&c.port, &c.tcp) {
            (Some(path), _) => {
                links.push(format!("{name} serial {path} at {} baud", c.baud()));
                Box::new(serial::open(path, c.baud()).with_context(|| format!("controller {name}"))?)
            }
            (None, Some(addr)) => {
                links.push(format!("{name} tcp {addr}"));
                Box::new(tcp::connect(addr).await.with_context(|| format!("controller {name}"))?)
            }
            (None, None) => return Err(UsageError(format!("controller {name} has no port or tcp address")).into()),
        };
        ports.insert(name.clone(), io);
    }
    Ok(Source {
        seed: None,
        sim: None,
        link: format!("rig {}: {}", profile.instrument.name, links.join(", ")),
        wire: Wire::Rig(Box::new(RigWire {
            profile,
            ports,
            recordings: BTreeMap::new(),
            hand: Box::new(Terminal),
            reopen: ReopenWith::Serial,
        })),
    })
}

/// `profile`'s simulated devices (physics from `sim`, `faults` on every port), in memory.
fn simulated_wire(profile: Profile, sim: &SimConfig, faults: &DeviceFaults) -> RigWire {
    let (bench, devices) = simulate::simulators(&profile, sim, faults);
    let ports = simulate::spawn_in_memory(devices)
        .into_iter()
        .map(|(name, io)| (name, Box::new(io) as BoxedTransport))
        .collect();
    RigWire {
        profile,
        ports,
        recordings: BTreeMap::new(),
        hand: Box::new(BenchHand(bench)),
        reopen: ReopenWith::Never,
    }
}

/// What a dry run of a plan on a rig's simulated devices took.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct DryRun {
    /// Instrument seconds from connecting to the park after the last point.
    pub total_s: f64,
    /// Of which waiting for the lamp to warm up.
    pub warmup_s: f64,
    /// Whites and darks taken.
    pub references: (usize, usize),
}

/// Counts a dry run's events and notes when the warm-up ended.
struct Tally {
    start: tokio::time::Instant,
    run: DryRun,
}

impl crate::sweep::event::Sink for Tally {
    fn emit(&mut self, e: &crate::sweep::event::SweepEvent) -> Result<(), crate::sweep::event::SinkError> {
        use crate::sweep::event::{ScanKind, SweepEvent};
        match e {
            SweepEvent::Warmup { .. } => self.run.warmup_s = self.start.elapsed().as_secs_f64(),
            SweepEvent::Reference(r) if r.kind == ScanKind::White => self.run.references.0 += 1,
            SweepEvent::Reference(_) => self.run.references.1 += 1,
            _ => {}
        }
        Ok(())
    }
}

/// Measures `plan` (already fitted to the rig) on `profile`'s simulated
/// devices at their factory settings, with the simulator's default sample
/// and no faults, on the virtual clock of a paused runtime: the same driver,
/// rig and runner as a sweep, so the time holds every exchange, exposure,
/// reference, overlap and detour the sweep would make, and nothing is written.
/// An adaptive plan is measured as its full grid.
pub(super) async fn dry_run(profile: &Profile, cfg: &crate::sweep::plan::SweepConfig, plan: &Plan) -> Result<DryRun> {
    use crate::sweep::runner::{Runner, StopSignal};
    let full_grid = crate::sweep::plan::SweepConfig {
        adaptive: Default::default(),
        ..cfg.clone()
    };
    let cfg = &full_grid;
    let start = tokio::time::Instant::now();
    let wire = simulated_wire(profile.clone(), &SimConfig::default(), &DeviceFaults::default());
    let mut rig = wire.connect_untapped()?.with_overlap(cfg.pipeline.rigs);
    identify(&mut rig).await?;
    let mut tally = Tally {
        start,
        run: DryRun {
            total_s: 0.0,
            warmup_s: 0.0,
            references: (0, 0),
        },
    };
    Runner::new(&mut rig, cfg, plan, &mut tally, StopSignal::never())
        .run(&crate::sweep::plan::Progress::default())
        .await
        .map_err(|e| anyhow::anyhow!("the dry run on the simulated rig stopped: {e}"))?;
    tally.run.total_s = start.elapsed().as_secs_f64();
    Ok(tally.run)
}

/// Instrument seconds of `plan`'s points, measured in order with their
/// references, by the plan's `[timing]` (a GSP instrument's), its scans `k`
/// times as long, its moves straight past the source where `straight` (the
/// rig's arms pass each other, [`Profile::passes_source_straight`]).
pub(super) fn timing_model_s(cfg: &crate::sweep::plan::SweepConfig, plan: &Plan, k: f64, straight: bool) -> f64 {
    use crate::sweep::references::{Clock, Timeline};
    let mut t = Timeline::on(Clock::new(cfg).with_scans_scaled(k).going_straight(straight));
    t.measure(&plan.steps.iter().map(|s| s.point).collect::<Vec<_>>());
    t.park();
    t.t
}

/// How many times longer than the plan's `[timing]` says a scan takes on a
/// rig: the factor that makes the model's time of `plan` (fitted to the rig)
/// that of its dry `run`, the moves kept (the model's time is nearly linear
/// in it), within `[adaptive] time_scale`'s domain. The adaptive sweep's
/// `time_scale` there.
pub(super) fn time_scale(run: &DryRun, cfg: &crate::sweep::plan::SweepConfig, plan: &Plan, straight: bool) -> f64 {
    let (moves, scans) = (
        timing_model_s(cfg, plan, 0.0, straight),
        timing_model_s(cfg, plan, 1.0, straight),
    );
    ((run.total_s - run.warmup_s - moves) / (scans - moves)).clamp(0.01, 1000.0)
}

/// The line `gonio sim --instrument` prints after the profile it serves.
pub const SERVING: &str = "# serving: every controller above on its pseudo-terminal";

/// Serves each simulated controller of `profile` on its own pseudo-terminal
/// (physics from `sim`, faults from its rates), prints the profile with their
/// paths as its ports, and serves until killed.
pub(super) async fn serve_on_ptys(mut profile: Profile, sim: SimConfig) -> Result<()> {
    let faults = super::sweep::rig_faults(&sim.faults);
    let (_bench, devices) = simulate::simulators(&profile, &sim, &faults);
    if devices.len() != profile.controllers.len() {
        return Err(UsageError("a gsp-ascii controller is served by `gonio sim --pty` alone".into()).into());
    }
    let origin = tokio::time::Instant::now();
    let mut tasks = Vec::new();
    for (name, mut dev) in devices {
        let pty = crate::sim::pty::open().context("cannot open a pseudo-terminal")?;
        if let Some(c) = profile.controllers.get_mut(&name) {
            c.port = Some(pty.path.display().to_string());
            c.tcp = None;
        }
        eprintln!("{name}: serving on {}", pty.path.display());
        tasks.push(tokio::spawn(async move {
            // The whole pty moves here: its slave end stays open while the master serves.
            let pty = pty;
            let r = crate::sim::rig::serve_device(&mut *dev, origin, pty.master).await;
            (name, r)
        }));
    }
    let text = toml::to_string(&profile).context("cannot print the profile")?;
    outln!("{text}{SERVING}");
    std::io::stdout().flush()?;
    for t in tasks {
        if let Ok((name, Err(e))) = t.await {
            eprintln!("{name}: {e}");
        }
    }
    Ok(())
}
