//! `gonio sweep` and `gonio demo`: a sweep into a session directory, with progress.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::SystemTime;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use super::interrupt::CtrlC;
use super::live_fit::LiveFit;
use super::{LinkArgs, UsageError, runtime, sim_config, sweep_config};
use crate::driver::Driver;
use crate::instrument::Instrument;
use crate::instrument::profile::DarkPolicy;
use crate::protocol::command::GONIO;
use crate::session::SessionError;
use crate::session::lock::{LOCK, SessionLock};
use crate::session::manifest::{self, Manifest, Status};
use crate::session::transcript::FileRecorder;
use crate::session::{LOG, MANIFEST, MEASUREMENTS, RAW, SessionWriter, TRANSCRIPT};
use crate::sim::SimConfig;
use crate::sweep::event::{Collect, Measurement, Sink, SinkError, SpectrumUnit, SweepEvent, Tee};
use crate::sweep::plan::{Plan, SweepConfig};
use crate::sweep::runner::{Progress, RunError, Runner, StopSignal};
use crate::transport::replay::ReplayHandle;
use crate::transport::tap::{Tap, WireClock};
use crate::transport::{BoxedTransport, serial, tcp};

/// Options of `gonio sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Sweep plan (TOML); defaults to the built-in plan (`config/sweep.toml`).
    #[arg(long, conflicts_with = "resume")]
    pub config: Option<PathBuf>,
    /// The instrument.
    #[command(flatten)]
    pub link: LinkArgs,
    /// An instrument profile (`config/instrument/*.toml`): the rig of
    /// controllers to drive; with `--sim`, its simulated devices.
    #[arg(long, value_name = "PROFILE", conflicts_with_all = ["port", "tcp"])]
    pub instrument: Option<PathBuf>,
    /// Session directory to create (default: a new one under the plan's output dir).
    #[arg(long, conflicts_with = "resume")]
    pub out: Option<PathBuf>,
    /// Seed of the built-in simulator.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Settings of the built-in simulator (TOML).
    #[arg(long)]
    pub sim_config: Option<PathBuf>,
    /// Choose the points as the sweep goes (the plan's `[adaptive]`): a coarse
    /// pass, then rounds where the fit learns most, until every parameter is
    /// known to the target or a budget is spent.
    #[arg(long, conflicts_with = "resume")]
    pub adaptive: bool,
    /// Continue the interrupted session in this directory.
    #[arg(long, value_name = "DIR")]
    pub resume: Option<PathBuf>,
    /// After the sweep, fit these models (comma-separated or `all`) jointly and write `fit/`.
    #[arg(long, value_name = "MODELS", num_args = 0..=1, default_missing_value = "all")]
    pub fit: Option<String>,
}

/// Options of `gonio demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Session directory to create (default: `sessions/demo-<time>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the simulator.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Settings of the simulator (TOML).
    #[arg(long)]
    pub sim_config: Option<PathBuf>,
    /// Models to fit after the sweep (comma-separated, `all`, or `none`).
    #[arg(long, default_value = "all")]
    pub models: String,
}

/// A sweep that ended before its plan did; the session can be resumed.
#[derive(Debug, thiserror::Error)]
#[error("{reason}; the session in {} resumes with: gonio sweep --resume {}", dir.display(), dir.display())]
pub struct Interrupted {
    /// Why.
    pub reason: String,
    /// The session.
    pub dir: PathBuf,
    /// The device's error, when it was one.
    pub device: bool,
}

/// Shows progress: a bar on a terminal, a line every 100 points otherwise.
/// Where lines go while a sweep runs: above the progress bar when there is one.
#[derive(Clone, Default)]
pub struct Printer(Arc<Mutex<Option<ProgressBar>>>);

impl Printer {
    /// Prints `line` on stdout without breaking the bar. Progress is best
    /// effort: a stdout that cannot be written costs the line, not the sweep
    /// (its results are in the session's files).
    pub fn line(&self, line: &str) {
        use std::io::Write as _;
        let print = || {
            let _ = writeln!(std::io::stdout(), "{line}");
        };
        match self.0.lock().ok().and_then(|b| b.clone()) {
            Some(bar) => bar.suspend(print),
            None => print(),
        }
    }

    fn set(&self, bar: Option<ProgressBar>) {
        if let Ok(mut b) = self.0.lock() {
            *b = bar;
        }
    }
}

struct Display {
    bar: Option<ProgressBar>,
    printer: Printer,
    done: usize,
    total: usize,
    /// Warm-up seconds left when last shown.
    warmup_shown: Option<f64>,
}

impl Display {
    fn new(printer: Printer) -> Display {
        Display {
            bar: None,
            printer,
            done: 0,
            total: 0,
            warmup_shown: None,
        }
    }
}

/// How often, in seconds of warm-up left, a line says the sweep is still waiting for the lamp.
const WARMUP_EVERY_S: f64 = 30.0;

impl Sink for Display {
    fn emit(&mut self, e: &SweepEvent) -> Result<(), SinkError> {
        match e {
            SweepEvent::Started { total, remaining } => {
                self.total = *total;
                self.done = total - remaining;
                eprintln!("sweep: {remaining} of {total} points to measure");
                if std::io::stderr().is_terminal() {
                    let bar = ProgressBar::new(*total as u64).with_position(self.done as u64);
                    if let Ok(style) = ProgressStyle::with_template("{bar:40} {pos}/{len} eta {eta} {msg}") {
                        bar.set_style(style);
                    }
                    self.bar = Some(bar);
                    self.printer.set(self.bar.clone());
                }
            }
            SweepEvent::Point { m, .. } => {
                self.done += 1;
                let flags: Vec<&str> = m.flags.iter().map(|f| f.word()).collect();
                let msg = format!(
                    "θi {:.0}° θv {:+.0}° ψ {:.0}°  Y {:.1} {}",
                    m.pose.inc,
                    m.pose.rcv,
                    m.orientation,
                    m.xyz.y,
                    flags.join(" ")
                );
                match &self.bar {
                    Some(b) => {
                        b.set_position(self.done as u64);
                        b.set_message(msg);
                    }
                    None if self.done.is_multiple_of(100) || self.done == self.total => {
                        eprintln!("point {}/{}  {msg}", self.done, self.total);
                    }
                    None => {}
                }
            }
            SweepEvent::Note(n) => match &self.bar {
                Some(b) => b.suspend(|| tracing::warn!("{n}")),
                None => tracing::warn!("{n}"),
            },
            SweepEvent::Stopped { reason } => {
                self.printer.set(None);
                if let Some(b) = self.bar.take() {
                    b.finish_and_clear();
                }
                tracing::warn!("sweep stopped: {reason}");
            }
            SweepEvent::Finished { measured } => {
                self.printer.set(None);
                if let Some(b) = self.bar.take() {
                    b.finish_and_clear();
                }
                tracing::info!("sweep finished: {measured} points measured in this run");
            }
            SweepEvent::Warmup { left_s } => {
                let msg = format!("lamp warming up: {left_s:.0} s left (Ctrl-C stops)");
                match &self.bar {
                    Some(b) => b.set_message(msg),
                    None if self.warmup_shown.is_none_or(|shown| shown - left_s >= WARMUP_EVERY_S) => {
                        eprintln!("{msg}");
                        self.warmup_shown = Some(*left_s);
                    }
                    None => {}
                }
            }
            SweepEvent::Round(r) => {
                let line = round_line(r);
                match &self.bar {
                    Some(b) => b.suspend(|| eprintln!("{line}")),
                    None => eprintln!("{line}"),
                }
                if let crate::sweep::adaptive::Decision::Measure(p) = &r.decision {
                    self.total = self.total.max(self.done + p.len());
                }
            }
            SweepEvent::Reference(_) | SweepEvent::StopRequested => {}
        }
        Ok(())
    }
}

/// One line saying what an adaptive round found and chose.
fn round_line(r: &crate::sweep::adaptive::Round) -> String {
    use crate::sweep::adaptive::Decision;
    let judged = r.assessed.first().map_or(String::new(), |a| {
        let worst = a
            .worst()
            .map_or(String::new(), |(n, u)| format!(", {n} ±{:.1} %", 100.0 * u));
        format!("{} χ²/ν {:.2}{worst}; ", a.model, a.chi2_red)
    });
    match &r.decision {
        Decision::Measure(picks) if r.index == 0 => format!("adaptive round 0: coarse pass of {} points", picks.len()),
        Decision::Measure(picks) => {
            let mut counts: Vec<(&str, usize)> = Vec::new();
            for p in picks {
                let name = p.reason.describe().0;
                match counts.iter_mut().find(|(n, _)| *n == name) {
                    Some(c) => c.1 += 1,
                    None => counts.push((name, 1)),
                }
            }
            let by: Vec<String> = counts.iter().map(|(n, c)| format!("{c} {n}")).collect();
            format!(
                "adaptive round {}: {judged}{} points ({})",
                r.index,
                picks.len(),
                by.join(", ")
            )
        }
        Decision::Stop(why) => format!("adaptive round {}: {judged}stopping: {why}", r.index),
    }
}

/// What a sweep measures through: the wire, how it is described, and the simulator's seed.
pub(super) struct Source {
    pub wire: Wire,
    pub link: String,
    pub seed: Option<u64>,
    /// The built-in simulator's settings (as TOML), recorded in the run, when it is the instrument.
    pub sim: Option<toml::Table>,
}

/// The link to the instrument.
pub(super) enum Wire {
    /// One GSP ASCII link.
    Gsp {
        /// The transport.
        transport: BoxedTransport,
        /// When it replays a recording: its handle, whose recorded times stamp the transcript.
        recording: Option<ReplayHandle>,
    },
    /// A rig's ports, composed by a profile.
    Rig(Box<super::rig::RigWire>),
}

impl Wire {
    fn gsp(transport: BoxedTransport) -> Wire {
        Wire::Gsp {
            transport,
            recording: None,
        }
    }
}

async fn open(link: &LinkArgs, sim: SimConfig) -> Result<Source> {
    if let Some(path) = &link.port {
        let transport = Box::new(serial::open(path, link.baud)?);
        let link = format!("serial {path} at {} baud", link.baud);
        return Ok(Source {
            wire: Wire::gsp(transport),
            link,
            seed: None,
            sim: None,
        });
    }
    if let Some(addr) = &link.tcp {
        let transport = Box::new(tcp::connect(addr).await?);
        return Ok(Source {
            wire: Wire::gsp(transport),
            link: format!("tcp {addr}"),
            seed: None,
            sim: None,
        });
    }
    if link.sim {
        eprintln!("measuring the built-in simulator (seed {})", sim.seed);
    } else {
        eprintln!(
            "no instrument named (--port or --tcp): measuring the built-in simulator (seed {})",
            sim.seed
        );
    }
    let (seed, sample) = (sim.seed, sim.sample.model.name());
    let table = toml::Table::try_from(&sim).ok();
    let (host, _task) = crate::sim::spawn_in_memory(sim);
    let link = format!("built-in simulator, seed {seed}, sample {sample}");
    Ok(Source {
        wire: Wire::gsp(Box::new(host)),
        link,
        seed: Some(seed),
        sim: table,
    })
}

pub(super) fn meta(
    cfg: &SweepConfig,
    instrument: &str,
    seed: Option<u64>,
    start: SystemTime,
    dark: Option<DarkPolicy>,
) -> Vec<(&'static str, String)> {
    let age = cfg.references.dark_max_age_s;
    let dark = match dark {
        None | Some(DarkPolicy::Shutter) => format!("per integration time, shutter closed, retaken after {age} s"),
        Some(DarkPolicy::None) => "none: the detector subtracts its own dark".into(),
        Some(DarkPolicy::LampOff) => format!("per integration time, lamp off, retaken after {age} s"),
        Some(DarkPolicy::Prompt) => format!("per integration time, beam blocked by hand, retaken after {age} s"),
    };
    vec![
        ("software", format!("gonio {}", env!("CARGO_PKG_VERSION"))),
        ("instrument", instrument.to_string()),
        ("sample", cfg.sample.label()),
        (
            "orientation_reference",
            "orientation_deg 0 = warp along the plane of incidence; angles in degrees".into(),
        ),
        ("wavelengths_nm", "380 to 780 step 10 (41 channels)".into()),
        (
            "quantity",
            "beta = radiance factor (1 = perfect diffuser), f_r = beta/pi; brdf_Y_sr = (Y/100)/pi in 1/sr".into(),
        ),
        (
            "white_standard",
            "pressed PTFE, beta_w 0.975 at 380 nm to 0.990 at 780 nm, angular term 0.02".into(),
        ),
        ("dark_policy", dark),
        ("colorimetry", format!("{}, CIE 15 summation at 10 nm", cfg.colorimetry)),
        ("start_time", crate::session::utc(start)),
        ("seed", seed.map_or("none".into(), |s| s.to_string())),
    ]
}

/// A new, empty directory `<base>/<prefix>-<UTC time to the second>`, with
/// `-2`, `-3`, … added when another sweep took that name first: the name is
/// claimed by creating the directory, which only one process can do.
fn default_dir(base: &Path, prefix: &str) -> Result<PathBuf> {
    let stamp: String = crate::session::now_utc()
        .chars()
        .filter(char::is_ascii_digit)
        .take(14)
        .collect();
    std::fs::create_dir_all(base)
        .map_err(|e| UsageError(format!("cannot create the output directory {}: {e}", base.display())))?;
    let mut n = 1;
    loop {
        let name = if n == 1 {
            format!("{prefix}-{stamp}")
        } else {
            format!("{prefix}-{stamp}-{n}")
        };
        let dir = base.join(name);
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => n += 1,
            Err(e) => bail!(UsageError(format!(
                "cannot create the session directory {}: {e}",
                dir.display()
            ))),
        }
    }
}

/// The kinds of link a session can be measured over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LinkKind {
    Simulator,
    Tcp,
    Serial,
}

impl LinkKind {
    /// The kind a manifest's link text names (`None`: a replay's, or unknown).
    fn of_text(text: &str) -> Option<LinkKind> {
        if text.starts_with("built-in simulator") {
            Some(LinkKind::Simulator)
        } else if text.starts_with("tcp ") {
            Some(LinkKind::Tcp)
        } else if text.starts_with("serial ") {
            Some(LinkKind::Serial)
        } else {
            None
        }
    }

    fn of_args(link: &LinkArgs) -> LinkKind {
        match (&link.port, &link.tcp) {
            (Some(_), _) => LinkKind::Serial,
            (_, Some(_)) => LinkKind::Tcp,
            _ => LinkKind::Simulator,
        }
    }

    /// How to ask for this kind on the command line.
    fn how(self) -> &'static str {
        match self {
            LinkKind::Simulator => "on the built-in simulator (no --port or --tcp)",
            LinkKind::Tcp => "with --tcp ADDR",
            LinkKind::Serial => "with --port PATH",
        }
    }
}

/// A resume goes over the kind of link the session was measured over, or is refused.
fn same_kind_of_link(dir: &Path, recorded: &str, given: &LinkArgs) -> Result<()> {
    let Some(want) = LinkKind::of_text(recorded) else {
        return Ok(());
    };
    let got = LinkKind::of_args(given);
    if got != want {
        bail!(UsageError(format!(
            "{} was measured over {recorded}: resume it on the same instrument, {}; this resume asked for one {}",
            dir.display(),
            want.how(),
            got.how()
        )));
    }
    Ok(())
}

/// Takes back what a run wrote before its instrument answered (or turned out
/// to be another one): a new session's files, and its directory if it was
/// empty before, so the name can be used again; a resumed session's
/// transcript back to its length before this run, so it still replays.
fn undo_run(
    e: anyhow::Error,
    writer: SessionWriter,
    claim: &Claim,
    resume: bool,
    transcript_len: u64,
) -> anyhow::Error {
    drop(writer);
    let dir = &claim.dir;
    if resume {
        let cut = std::fs::OpenOptions::new()
            .write(true)
            .open(dir.join(TRANSCRIPT))
            .and_then(|f| f.set_len(transcript_len));
        if let Err(c) = cut {
            tracing::warn!("could not take this run out of the transcript: {c}");
        }
        return e.context(format!("nothing was measured; {} is as it was", dir.display()));
    }
    for name in [MANIFEST, MEASUREMENTS, RAW, TRANSCRIPT, LOG] {
        let _ = std::fs::remove_file(dir.join(name));
    }
    claim.abandon();
    e.context(format!("no session was created in {}", dir.display()))
}

/// A session directory this process has claimed: created if it was missing,
/// and locked for as long as the claim lives.
pub(super) struct Claim {
    /// The directory.
    pub dir: PathBuf,
    lock: SessionLock,
    /// Whether the directory was missing or empty before the claim.
    was_empty: bool,
}

impl Claim {
    /// Gives up a directory nothing was written to: if it was missing or
    /// empty before, it is removed again (its lock file with it).
    fn abandon(&self) {
        if self.was_empty {
            let _ = std::fs::remove_file(self.dir.join(LOCK));
            let _ = std::fs::remove_dir(&self.dir);
        }
    }
}

/// Claims `dir`, refusing at once if another process holds it.
pub(super) fn claim(dir: &Path) -> Result<Claim> {
    let was_empty = std::fs::read_dir(dir).map_or(true, |mut d| d.next().is_none());
    std::fs::create_dir_all(dir)
        .map_err(|e| UsageError(format!("cannot create the session directory {}: {e}", dir.display())))?;
    Ok(Claim {
        dir: dir.to_path_buf(),
        lock: SessionLock::acquire(dir)?,
        was_empty,
    })
}

/// Runs a sweep through `source` into a (new or resumed) session dated from
/// `wall_start`, stopping when `stop` asks; returns the directory and the points measured now.
#[allow(clippy::too_many_arguments)]
pub(super) async fn sweep(
    cfg: SweepConfig,
    source: Source,
    claim: &Claim,
    resume: bool,
    extra: &mut dyn Sink,
    printer: Printer,
    wall_start: SystemTime,
    stop: StopSignal,
) -> Result<(PathBuf, usize)> {
    let mut plan = cfg.plan().map_err(|e| UsageError(format!("sweep plan: {e}")))?;
    if let Wire::Rig(r) = &source.wire
        && let Err(e) = r.fit_plan(&mut plan)
    {
        if !resume {
            claim.abandon();
        }
        return Err(e);
    }
    let Source {
        wire,
        link: link_text,
        seed,
        sim,
    } = source;
    let (unit, profile, dark) = match &wire {
        Wire::Gsp { .. } => (SpectrumUnit::Counts, None, None),
        Wire::Rig(r) => (
            r.profile.spectrum_unit(),
            toml::Table::try_from(&r.profile).ok(),
            Some(r.profile.detector.dark),
        ),
    };
    let dir = claim.dir.clone();
    let transcript_len = std::fs::metadata(dir.join(TRANSCRIPT)).map_or(0, |m| m.len());
    let (mut writer, progress) = if resume {
        SessionWriter::resume(&dir, &plan, &claim.lock)?
    } else {
        if dir.join(MANIFEST).exists() {
            bail!(UsageError(format!(
                "{} already holds a session: resume it with --resume",
                dir.display()
            )));
        }
        let m = Manifest {
            format: manifest::FORMAT.into(),
            version: manifest::VERSION.into(),
            software: format!("gonio {}", env!("CARGO_PKG_VERSION")),
            instrument: String::new(),
            link: link_text.clone(),
            seed,
            status: Status::Running,
            created: crate::session::now_utc(),
            points_planned: plan.steps.len(),
            points_measured: 0,
            runs: vec![],
            config: cfg.clone(),
        };
        (
            SessionWriter::create(&dir, m, &[], unit, &claim.lock)?,
            Progress::default(),
        )
    };
    super::log::to_file(&dir.join(crate::session::LOG))
        .with_context(|| format!("cannot write the log in {}", dir.display()))?;
    tracing::info!(session = %dir.display(), resume, link = %link_text, "sweep starting");
    writer.set_clock(wall_start);
    let title = match &wire {
        Wire::Gsp { .. } => "GSP ASCII v1 session transcript",
        Wire::Rig(_) => "gonio session transcript of a rig: each entry names its controller's port",
    };
    let recorder = FileRecorder::append(
        &dir.join(TRANSCRIPT),
        title,
        &format!("run started {} on {link_text}", crate::session::utc(wall_start)),
        wall_start,
    )?;
    let run = Run {
        cfg: &cfg,
        plan: &plan,
        claim,
        resume,
        transcript_len,
        link_text: &link_text,
        seed,
        sim,
        profile,
        dark,
        wall_start,
        stop,
        progress,
    };
    match wire {
        Wire::Gsp { transport, recording } => {
            let tap = match recording {
                Some(handle) => Tap::replaying(transport, recorder, handle),
                None => Tap::new(transport, recorder),
            };
            let clock = tap.clock();
            let mut d = Driver::new(tap);
            let instrument = match d.identify(GONIO).await {
                Ok(id) => format!("{} {} {}", id.model, id.version, id.serial),
                Err(e) => {
                    drop(d);
                    return Err(undo_run(e.into(), writer, claim, resume, transcript_len));
                }
            };
            run.measure(&mut d, clock, instrument, writer, extra, printer).await
        }
        Wire::Rig(wire) => {
            let (mut rig, clock) = match wire.connect(recorder.shared()) {
                Ok((rig, clock)) => (rig.with_overlap(cfg.pipeline.rigs), clock),
                Err(e) => return Err(undo_run(e, writer, claim, resume, transcript_len)),
            };
            let instrument = match super::rig::identify(&mut rig).await {
                Ok(id) => id,
                Err(e) => {
                    drop(rig);
                    return Err(undo_run(e, writer, claim, resume, transcript_len));
                }
            };
            run.measure(&mut rig, clock, instrument, writer, extra, printer).await
        }
    }
}

/// One run of a sweep, its instrument about to be identified.
struct Run<'a> {
    cfg: &'a SweepConfig,
    plan: &'a Plan,
    claim: &'a Claim,
    resume: bool,
    transcript_len: u64,
    link_text: &'a str,
    seed: Option<u64>,
    sim: Option<toml::Table>,
    profile: Option<toml::Table>,
    dark: Option<DarkPolicy>,
    wall_start: SystemTime,
    stop: StopSignal,
    progress: Progress,
}

impl Run<'_> {
    /// Checks the instrument is the session's, records the run and measures.
    async fn measure<I: Instrument>(
        self,
        d: &mut I,
        clock: WireClock,
        instrument: String,
        mut writer: SessionWriter,
        extra: &mut dyn Sink,
        printer: Printer,
    ) -> Result<(PathBuf, usize)> {
        let dir = self.claim.dir.clone();
        if self.resume && !writer.manifest().instrument.is_empty() && writer.manifest().instrument != instrument {
            let e = UsageError(format!(
                "this session was measured on {}, but the instrument now attached is {instrument}",
                writer.manifest().instrument
            ));
            return Err(undo_run(e.into(), writer, self.claim, self.resume, self.transcript_len));
        }
        writer.set_instrument(&instrument)?;
        writer.set_link(self.link_text, self.sim);
        writer.set_profile(self.profile);
        if !self.resume {
            // The header names the instrument, so it is written once the instrument has answered.
            crate::session::measurements::write_header(
                &dir,
                &meta(self.cfg, &instrument, self.seed, self.wall_start, self.dark),
            )?;
        }
        let mut display = Display::new(printer);
        let mut both = Tee(&mut writer, &mut display);
        // `extra` sees each event first, so a replay can end a run before a row the
        // recorded run never wrote (see `cli::replay`).
        let mut sinks = Tee(extra, &mut both);
        let result = Runner::new(d, self.cfg, self.plan, &mut sinks, self.stop)
            .with_clock(clock)
            .run(&self.progress)
            .await;
        match result {
            Ok(n) => Ok((dir, n)),
            Err(RunError::Stopped) => Err(Interrupted {
                reason: "stopped on request".into(),
                dir,
                device: false,
            }
            .into()),
            Err(RunError::Device(e)) => Err(Interrupted {
                reason: format!("the sweep stopped: {e}"),
                dir,
                device: true,
            }
            .into()),
            Err(RunError::Plan(e)) => Err(UsageError(format!("sweep plan: {e}")).into()),
            Err(RunError::Sink(e)) => {
                Err(anyhow::Error::new(e).context(format!("the sweep stopped; finished rows are in {}", dir.display())))
            }
        }
    }
}

/// The link a GSP profile names, unless the built-in simulator is asked for.
fn gsp_link(profile: &crate::instrument::profile::Profile, link: &mut LinkArgs) {
    if link.sim {
        return;
    }
    if let Some(c) = profile
        .controllers
        .values()
        .find(|c| c.protocol == crate::instrument::profile::Protocol::GspAscii)
    {
        link.port = c.port.clone();
        link.tcp = c.tcp.clone();
        link.baud = c.baud();
    }
}

/// A simulated rig's faults, per port, from the simulator settings' rates:
/// lost replies (`timeout`), garbled ones, reboots (`reset`) and stalls (`limit`).
pub(super) fn rig_faults(f: &crate::sim::config::FaultConfig) -> crate::sim::rig::DeviceFaults {
    crate::sim::rig::DeviceFaults {
        lose: f.timeout,
        garble: f.garble,
        reset: f.reset,
        stall: f.limit,
    }
}

/// `gonio sweep`.
pub fn run_sweep(args: SweepArgs) -> Result<()> {
    let printer = Printer::default();
    // With --fit, each orientation is fitted while the next is measured.
    let mut live = LiveFit::printing(args.fit.as_deref(), &printer)?;
    // A simulated session resumes on the simulator without the "no instrument named" banner.
    let mut link = args.link.clone();
    let mut profile = match &args.instrument {
        Some(path) => Some(super::rig::load_profile(path)?),
        None => None,
    };
    let (mut cfg, dir, resume, mut sim) = match &args.resume {
        Some(dir) => {
            let m = Manifest::load(&dir.join(MANIFEST))?;
            // A rig's session resumes on the rig its last run recorded, unless told another profile.
            if profile.is_none()
                && let Some(table) = m.runs.last().and_then(|r| r.profile.clone())
            {
                profile = Some(table.try_into().map_err(|e| SessionError::Corrupt {
                    path: dir.join(MANIFEST),
                    line: 1,
                    reason: format!("the last run's instrument profile: {e}"),
                })?);
            }
            if m.status == Status::Complete && m.config.adaptive.enabled {
                bail!(UsageError(format!(
                    "{} is complete (its adaptive sweep stopped by itself): nothing to resume",
                    dir.display()
                )));
            }
            if m.status == Status::Complete {
                let (_, rows) = crate::session::measurements::read_keys(&dir.join(MEASUREMENTS))?;
                if rows.len() >= m.points_planned {
                    bail!(UsageError(format!("{} is complete: nothing to resume", dir.display())));
                }
                eprintln!(
                    "{} was complete, but {} of its {} rows are on disk: measuring the missing ones",
                    dir.display(),
                    rows.len(),
                    m.points_planned
                );
            }
            let recorded = m
                .runs
                .last()
                .map(|r| r.link.as_str())
                .filter(|l| !l.is_empty())
                .unwrap_or(&m.link);
            same_kind_of_link(dir, recorded, &args.link)?;
            link.sim |= LinkKind::of_text(recorded) == Some(LinkKind::Simulator);
            // The simulator as the last run had it, unless told otherwise.
            let mut sim = match (&args.sim_config, m.runs.last().and_then(|r| r.sim.clone())) {
                (Some(path), _) => sim_config(Some(path), None)?,
                (None, Some(table)) => table.try_into().map_err(|e| SessionError::Corrupt {
                    path: dir.join(MANIFEST),
                    line: 1,
                    reason: format!("the last run's simulator settings: {e}"),
                })?,
                (None, None) => SimConfig::default(),
            };
            if let Some(s) = m.seed {
                sim.seed = s;
            }
            (m.config, dir.clone(), true, sim)
        }
        None => {
            let mut cfg = sweep_config(args.config.as_deref())?;
            cfg.adaptive.enabled |= args.adaptive;
            let sim = sim_config(args.sim_config.as_deref(), None)?;
            let dir = match args.out.clone() {
                Some(d) => d,
                None => default_dir(&cfg.output.dir, "session")?,
            };
            (cfg, dir, false, sim)
        }
    };
    if let Some(s) = args.seed {
        sim.seed = s;
    }
    // A GSP profile names the link; a rig's is opened from its profile.
    if let Some(p) = profile.take_if(|p| p.is_gsp()) {
        gsp_link(&p, &mut link);
    }
    if let Some(p) = &profile
        && !resume
    {
        // The arms come no closer than the rig allows.
        let g = &mut cfg.geometry;
        g.occlusion_min_deg = g.occlusion_min_deg.max(p.instrument.occlusion_min_deg);
        if cfg.adaptive.enabled && cfg.adaptive.time_scale == 0.0 {
            // The budget in the rig's own seconds; the manifest keeps the scale
            // for a resume and a replay.
            let mut plan = cfg.plan().map_err(|e| UsageError(format!("sweep plan: {e}")))?;
            p.fit_plan(&mut plan).map_err(UsageError)?;
            let run = runtime(true)?.block_on(super::rig::dry_run(p, &cfg, &plan))?;
            cfg.adaptive.time_scale = super::rig::time_scale(&run, &cfg, &plan, p.passes_source_straight());
        }
    }
    let simulated = match &profile {
        Some(_) => link.sim,
        None => link.port.is_none() && link.tcp.is_none(),
    };
    let claim = claim(&dir)?;
    let start = crate::session::whole_micros(SystemTime::now());
    let ctrl_c = CtrlC::install()?;
    let result = runtime(simulated)?.block_on(async {
        let opened = match profile {
            Some(p) => {
                let faults = rig_faults(&sim.faults);
                super::rig::open(p, simulated, sim, faults).await
            }
            None => open(&link, sim).await,
        };
        let source = match opened {
            Ok(s) => s,
            Err(e) => {
                claim.abandon();
                return Err(e);
            }
        };
        sweep(
            cfg,
            source,
            &claim,
            resume,
            &mut live,
            printer,
            start,
            ctrl_c.stop_signal(),
        )
        .await
    });
    ctrl_c.kill_from_now();
    // The worker finishes the orientation in hand even if the sweep stopped.
    let interim = live.map(LiveFit::finish).unwrap_or_default();
    let (dir, n) = result?;
    outln!("measured {n} points; session in {}", dir.display());
    if let Some(models) = &args.fit {
        outln!("{} orientations fitted while the sweep ran", interim.len());
        fit_session(&dir, models)?;
    }
    Ok(())
}

/// Fits `models` jointly to the session in `dir` right after acquisition, prints the ranking and writes `fit/`.
fn fit_session(dir: &Path, models: &str) -> Result<()> {
    let mut input = crate::dataset::gsp::read(&dir.join(crate::session::MEASUREMENTS), 80.0)?;
    // An adaptive session's rows by their shares of its grid, as `gonio fit` weighs them.
    let manifest = Manifest::load(&dir.join(MANIFEST))?;
    if let Some(w) = super::grid_weights::weigh(&mut input.data, &manifest, dir, 80.0)? {
        input.source.weights = Some(w.describe());
        outln!("weights: {}", w.describe());
    }
    let data = input.data;
    let start = std::time::Instant::now();
    let fits = crate::fit::run::fit_all(&data, models, crate::fit::run::Mode::Joint, 1)?;
    // The files first: a reader that stops early (`| head`) must not cost the results.
    let found = crate::dataset::features::features(&data);
    crate::fit::results::write_results(
        &dir.join("fit"),
        &data,
        &fits,
        1,
        Some(&input.source),
        &found,
        &crate::fit::budget::Budget::default(),
    )?;
    outln!();
    outln!(
        "joint fit of {} samples (θ ≤ 80°) over every orientation, {:.1} s:",
        data.samples.len(),
        start.elapsed().as_secs_f64()
    );
    out!("{}", crate::fit::results::ranking_table(&fits));
    outln!("fit results in {}", dir.join("fit").display());
    Ok(())
}

/// `gonio demo`: the default plan on the simulator, then a short summary.
pub fn run_demo(args: DemoArgs) -> Result<()> {
    // The models before the sweep, so a mistyped name costs nothing.
    if !args.models.eq_ignore_ascii_case("none") {
        crate::fit::run::chosen(&args.models)?;
    }
    let cfg = SweepConfig::default();
    let sim = sim_config(args.sim_config.as_deref(), args.seed)?;
    let sample = sim.sample.model.name();
    let dir = match args.out.clone() {
        Some(d) => d,
        None => default_dir(&cfg.output.dir, "demo")?,
    };
    let claim = claim(&dir)?;
    let link = LinkArgs {
        port: None,
        baud: serial::DEFAULT_BAUD,
        tcp: None,
        sim: true,
    };
    let mut collect = Collect::default();
    let start = std::time::Instant::now();
    let wall_start = crate::session::whole_micros(SystemTime::now());
    let ctrl_c = CtrlC::install()?;
    let (dir, n) = runtime(true)?
        .block_on(async {
            let source = open(&link, sim).await?;
            let stop = ctrl_c.stop_signal();
            sweep(
                cfg,
                source,
                &claim,
                false,
                &mut collect,
                Printer::default(),
                wall_start,
                stop,
            )
            .await
        })
        .context("demo sweep")?;
    ctrl_c.kill_from_now();
    let wall = start.elapsed();
    let points: Vec<&Measurement> = collect
        .0
        .iter()
        .filter_map(|e| match e {
            SweepEvent::Point { m, .. } => Some(m.as_ref()),
            _ => None,
        })
        .collect();
    let instrument_s = points.last().map_or(0.0, |m| m.t_s);
    outln!("gonio demo: the default plan on the built-in simulator (sample: {sample}, docs/cloth.md)");
    outln!(
        "measured {n} points in {:.0} min of instrument time ({:.2} s wall)",
        instrument_s / 60.0,
        wall.as_secs_f64()
    );
    outln!();
    outln!("Y (D65/10°) at θi = 45°, by sample orientation ψ and viewing angle θv:");
    let views = [-60.0, -30.0, 0.0, 20.0, 44.0, 60.0, 80.0];
    let at_45 = |o: f64| {
        points
            .iter()
            .filter(move |m| m.orientation == o && (m.pose.inc - 45.0).abs() < 0.5)
    };
    out!("{:>10}", "ψ \\ θv");
    for v in views {
        out!("{v:>8.0}°");
    }
    outln!();
    for o in [0.0, 45.0, 90.0] {
        out!("{o:>9.0}°");
        for v in views {
            let y = at_45(o)
                .min_by(|a, b| (a.pose.rcv - v).abs().total_cmp(&(b.pose.rcv - v).abs()))
                .map_or(f64::NAN, |m| m.xyz.y);
            out!("{y:>9.1}");
        }
        outln!();
    }
    outln!();
    // Where the sample is brightest, as measured: the sentence follows the data, whatever the sample.
    let brightest: Vec<String> = [0.0, 45.0, 90.0]
        .into_iter()
        .filter_map(|o| {
            let m = at_45(o).max_by(|a, b| a.xyz.y.total_cmp(&b.xyz.y))?;
            let side = if m.pose.rcv < 0.0 {
                "source side"
            } else {
                "specular side"
            };
            Some(format!("ψ {o:.0}° at θv = {:+.0}° ({side})", m.pose.rcv))
        })
        .collect();
    outln!("brightest at θi = 45°: {}", brightest.join(", "));
    if !args.models.eq_ignore_ascii_case("none") {
        fit_session(&dir, &args.models)?;
    }
    let report = crate::report::write(&dir, None)?;
    outln!("session     {}", dir.display());
    outln!("            manifest.toml, measurements.csv, raw.csv, transcript.log, gonio.log, fit/, report/");
    outln!("report      {}", report.index.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_session_names_within_one_second_are_distinct() {
        let tmp = tempfile::tempdir().unwrap();
        let names: Vec<PathBuf> = (0..3).map(|_| default_dir(tmp.path(), "session").unwrap()).collect();
        assert!(names.iter().all(|d| d.is_dir()));
        assert!(
            names[0] != names[1] && names[1] != names[2] && names[0] != names[2],
            "{names:?}"
        );
    }
}
