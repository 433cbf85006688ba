//! The command line: parse, run, and map failures to exit codes.
//!
//! Layer 5 (edge). Exit codes: 0 ok, 1 finished with failures, 2 usage or
//! configuration error, 3 device or transport error.

use std::io::Write as _;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};

/// `println!` that returns the error (a full disk, say) instead of panicking:
/// an unwritable standard output ends the command with exit 3.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout(), $($arg)*).map_err($crate::cli::StdoutError)?
    }};
}

/// `print!` that returns the error instead of panicking (see `outln!`).
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        write!(std::io::stdout(), $($arg)*).map_err($crate::cli::StdoutError)?
    }};
}

mod eval;
pub mod fit;
mod grid_weights;
mod interrupt;
pub mod live_fit;
pub mod log;
mod oneoff;
mod replay;
mod reprocess;
mod rig;
mod sweep;

use crate::config::{self, ConfigError};
use crate::driver::Driver;
use crate::protocol::command::{GONIO, SPECTRO};
use crate::sim::{SimConfig, Simulator};
use crate::sweep::plan::SweepConfig;
use crate::transport::{BoxedTransport, serial, tcp};

/// gonio: drive a goniospectrophotometer (or its simulator), sweep, replay and fit.
#[derive(Debug, Parser)]
#[command(name = "gonio", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Measure the default plan on the built-in simulator into a session, fit the models, and summarise it.
    Demo(sweep::DemoArgs),
    /// Measure a sweep plan into a session directory (or resume one).
    Sweep(sweep::SweepArgs),
    /// Serve the simulated instrument on a pseudo-terminal, TCP or standard input/output.
    Sim(SimArgs),
    /// Replay a recorded session through the driver and check it reproduces (or re-process it).
    Replay(replay::ReplayArgs),
    /// Fit BRDF models to a session or a CSV file and rank them.
    Fit(fit::FitArgs),
    /// Evaluate a BRDF model at the geometries of a CSV file (`--model list` lists the models).
    Eval(eval::EvalArgs),
    /// Write a session's report: one self-contained HTML page, every figure as SVG and PNG, a rendered preview.
    Report(ReportArgs),
    /// Export a session's fits or measurements: toml, json, merl, explorer (BRDF Explorer), astm (E1392 table).
    Export(ExportArgs),
    /// Check a sweep plan and show what it would measure, in which order, and how long it takes.
    Plan(PlanArgs),
    /// List the serial ports of this machine.
    Ports,
    /// Ask an instrument who it is and where its axes are (`--instrument` for a rig).
    Identify(oneoff::InstrumentArgs),
    /// Home every axis of an instrument.
    Home(oneoff::InstrumentArgs),
    /// Move an instrument's axes (those not given stay put) and read them back.
    Move(oneoff::MoveArgs),
    /// Take one spectrum at the current position and print it (counts, or a radiance).
    Measure(oneoff::MeasureArgs),
}

/// Options of `gonio report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The session directory.
    pub session: PathBuf,
    /// Where to write it (default: `report/` in the session).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Options of `gonio export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The session directory.
    pub session: PathBuf,
    /// toml, json, merl, explorer or astm.
    #[arg(long)]
    pub format: String,
    /// The model to export (merl, explorer; default silk-ward).
    #[arg(long)]
    pub model: Option<String>,
    /// The fit group: `joint` (the default), or an orientation as `ψ 0°` or `psi0` (merl, explorer).
    #[arg(long)]
    pub group: Option<String>,
    /// Where to write (default: `export/` in the session).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Options of `gonio plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Sweep plan (TOML); defaults to the built-in plan (`config/sweep.toml`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The plan as this profile's rig would measure it (what it leaves out, how it passes the source).
    #[arg(long, value_name = "PROFILE")]
    pub instrument: Option<PathBuf>,
}

/// Options of `gonio sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Simulator settings (TOML).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seed (overrides the config).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Let motion and integration take real time instead of a virtual clock.
    #[arg(long)]
    pub realtime: bool,
    /// Serve on a new pseudo-terminal; its path is the first line printed.
    #[arg(long, conflicts_with_all = ["tcp", "stdio"])]
    pub pty: bool,
    /// Serve on TCP at this address (loopback unless --allow-remote).
    #[arg(long, value_name = "ADDR", conflicts_with = "stdio")]
    pub tcp: Option<SocketAddr>,
    /// Allow --tcp to listen on a non-loopback address.
    #[arg(long, requires = "tcp")]
    pub allow_remote: bool,
    /// Serve on standard input and output (default).
    #[arg(long)]
    pub stdio: bool,
    /// Simulate the rig of this instrument profile instead: each controller on
    /// its own pseudo-terminal (with --pty), in real time, the profile printed
    /// with their paths.
    #[arg(long, value_name = "PROFILE", requires = "pty")]
    pub instrument: Option<PathBuf>,
}

/// How to reach an instrument.
#[derive(Debug, Clone, Args)]
pub struct LinkArgs {
    /// Serial port path.
    #[arg(long, conflicts_with_all = ["tcp", "sim"])]
    pub port: Option<String>,
    /// Baud rate of the serial port (1 to 4 000 000).
    #[arg(long, default_value_t = serial::DEFAULT_BAUD, requires = "port",
          value_parser = clap::value_parser!(u32).range(1..=4_000_000))]
    pub baud: u32,
    /// A serial-to-network bridge (or `gonio sim --tcp`), host:port.
    #[arg(long, conflicts_with = "sim", value_parser = host_port)]
    pub tcp: Option<String>,
    /// The built-in simulator (the default when no --port or --tcp is named;
    /// with --instrument, the profile's simulated rig instead of its ports).
    #[arg(long)]
    pub sim: bool,
}

/// A `--tcp` address: `host:port` (`[v6]:port` for IPv6), with a port from 1 to 65535.
fn host_port(text: &str) -> Result<String, String> {
    let (host, port) = text
        .rsplit_once(':')
        .ok_or_else(|| format!("{text:?} is not host:port (e.g. 127.0.0.1:5025)"))?;
    match port.parse::<u16>() {
        Ok(p) if p > 0 && !host.is_empty() => Ok(text.to_string()),
        _ => Err(format!("{text:?} is not host:port with a port from 1 to 65535")),
    }
}

/// The exit code for an error: 1 a sweep stopped on request (it resumes) or a
/// replay that departed from its recording; 2 a usage, configuration or input
/// error (nothing was done, or a file needs repair); 3 a device, transport or
/// disk error, or any other failure while running (finished rows are on disk).
/// The README's table lists the causes; a test holds the two together.
pub fn exit_code(e: &anyhow::Error) -> u8 {
    if e.downcast_ref::<replay::Diverged>().is_some() {
        return 1;
    }
    if let Some(i) = e.downcast_ref::<sweep::Interrupted>() {
        return if i.device { 3 } else { 1 };
    }
    if e.downcast_ref::<ConfigError>().is_some()
        || e.downcast_ref::<UsageError>().is_some()
        || e.downcast_ref::<crate::domain::OutOfDomain>().is_some()
    {
        return 2;
    }
    match e.downcast_ref::<crate::session::SessionError>() {
        Some(crate::session::SessionError::Io { .. }) => 3,
        Some(_) => 2,
        None => 3,
    }
}

/// The error and its causes on one line, leaving out a cause its effect already quotes.
pub fn describe(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !text.contains(&c) {
            text = format!("{text}: {c}");
        }
    }
    text
}

/// Standard output could not be written (a full disk, a device that refuses).
#[derive(Debug, thiserror::Error)]
#[error("cannot write to standard output: {0}")]
pub struct StdoutError(pub std::io::Error);

pub(crate) use crate::dataset::read_input;
pub use crate::error::UsageError;

fn sim_config(path: Option<&Path>, seed: Option<u64>) -> Result<SimConfig> {
    let mut cfg = match path {
        Some(p) => config::load::<SimConfig>(p)?,
        None => SimConfig::default(),
    };
    if let Some(s) = seed {
        cfg.seed = s;
    }
    Ok(cfg)
}

fn sweep_config(path: Option<&Path>) -> Result<SweepConfig> {
    Ok(match path {
        Some(p) => config::load::<SweepConfig>(p)?,
        None => SweepConfig::default(),
    })
}

fn hms(s: f64) -> String {
    let s = s.round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

fn print_plan(cfg: &SweepConfig, profile: Option<&crate::instrument::profile::Profile>) -> Result<()> {
    let mut plan = cfg.plan().map_err(|e| UsageError(format!("sweep plan: {e}")))?;
    let fit = match profile {
        Some(p) => Some(p.fit_plan(&mut plan).map_err(UsageError)?),
        None => None,
    };
    if let Some(p) = profile {
        outln!("instrument   {}", p.instrument.name);
    }
    outln!("sample       {}", cfg.sample.label());
    let incs: Vec<String> = plan.incidences.iter().map(|i| format!("{i}°")).collect();
    outln!("incidences   {}", incs.join(", "));
    for o in &plan.orientations {
        outln!("ψ = {o:>5.1}°   {} points", plan.count_at(*o));
    }
    outln!("total        {} points", plan.steps.len());
    let per_o = plan.skipped.len() / plan.orientations.len().max(1);
    let list: Vec<String> = plan
        .skipped
        .iter()
        .take(per_o)
        .map(|s| format!("{}/{}", s.point.inc, s.point.rcv))
        .collect();
    outln!(
        "skipped      {} occluded (within {}° of the source){}",
        plan.skipped.len(),
        cfg.geometry.occlusion_min_deg + cfg.geometry.occlusion_margin_deg,
        if list.is_empty() {
            String::new()
        } else {
            format!(", {per_o} per orientation, θi/θv: {}", list.join(" "))
        }
    );
    let detours = plan.steps.iter().filter(|s| !s.via.is_empty()).count();
    let passing = match fit {
        Some(f) if f.far_side_left_out > 0 => rig::far_side_words(f.far_side_left_out),
        Some(f) if f.straight > 0 => format!("{} moves pass the source straight (arms_can_pass)", f.straight),
        _ => format!(
            "{detours} moves go round the source (tilt {}°)",
            cfg.geometry.detour_tilt_deg
        ),
    };
    outln!("order        orientations outermost, incidences ascending, views serpentine; {passing}");
    let first: Vec<String> = plan
        .steps
        .iter()
        .take(4)
        .map(|s| format!("({}, {}, ψ {})", s.point.inc, s.point.rcv, s.point.orientation))
        .collect();
    outln!("first        {} …", first.join(" → "));
    outln!(
        "motion       {} (naive order, views always ascending: {}; saves {:.0} %)",
        hms(plan.motion_s),
        hms(plan.naive_motion_s),
        // A plan that never moves (one point, at the home pose) saves nothing rather than 0/0.
        if plan.naive_motion_s > 0.0 {
            100.0 * (1.0 - plan.motion_s / plan.naive_motion_s)
        } else {
            0.0
        }
    );
    let on_a_rig = profile.is_some_and(|p| !p.is_gsp());
    // A rig whose arms pass each other moves straight past the source, and its estimates with it.
    let straight = profile.is_some_and(|p| p.passes_source_straight());
    let rig = match profile.filter(|_| on_a_rig) {
        // The plan's [timing] is GSP's; a rig's stages and detector keep their own
        // time, which only running the plan on them tells: here on their simulators.
        Some(p) => match runtime(true)?.block_on(rig::dry_run(p, cfg, &plan)) {
            Ok(run) => Some(run),
            Err(e) => {
                // The plan is still worth showing; its estimate is then the model's.
                outln!("estimate     none from the rig's simulated devices: {e:#}");
                None
            }
        },
        None => None,
    };
    match &rig {
        // A rig's plan may hold fewer points than the grid's estimate was made of.
        None if on_a_rig => outln!(
            "estimate     {} of instrument time, with exposures and references, after the warm-up (by the plan's [timing], a GSP instrument's)",
            hms(rig::timing_model_s(cfg, &plan, 1.0, straight))
        ),
        None => outln!(
            "estimate     {} of instrument time, with exposures and references, after the warm-up",
            hms(plan.total_s)
        ),
        Some(run) => {
            outln!(
                "estimate     {} of instrument time{}, by a dry run of {} on the rig's simulated devices",
                hms(run.total_s - run.warmup_s),
                if run.warmup_s > 0.0 { " after the warm-up" } else { "" },
                if cfg.adaptive.enabled {
                    "the full grid"
                } else {
                    "the plan"
                }
            );
            outln!(
                "             (the devices at their factory settings, on the simulator's sample, whose light sets an adaptive exposure such as a PR-655's; by the plan's [timing], for a GSP instrument: {})",
                hms(rig::timing_model_s(cfg, &plan, 1.0, straight))
            );
        }
    }
    let (whites, darks) = rig.map_or(plan.references, |r| r.references);
    outln!(
        "references   {whites} whites and {darks} dark{}, {}",
        if darks == 1 { "" } else { "s" },
        match cfg.references.schedule {
            crate::sweep::references::ReferenceSchedule::Passes =>
                "the whites each orientation's run needs taken in one pass before it",
            crate::sweep::references::ReferenceSchedule::OnDemand => "each white where its incidence is first reached",
        }
    );
    if cfg.adaptive.enabled {
        // On a rig the budget is kept in its own seconds, as its sweep will keep it.
        let mut scaled = cfg.clone();
        if let Some(run) = &rig
            && scaled.adaptive.time_scale == 0.0
        {
            scaled.adaptive.time_scale = rig::time_scale(run, cfg, &plan, straight);
        }
        let cfg = &scaled;
        let a = &cfg.adaptive;
        let chooser = crate::sweep::adaptive::Chooser::new(cfg, &plan)
            .map_err(|e| UsageError(format!("sweep plan: {e}")))?
            .going_straight(straight);
        let coarse = chooser.coarse();
        let points: Vec<_> = match &coarse.decision {
            crate::sweep::adaptive::Decision::Measure(p) => p.iter().map(|p| p.point).collect(),
            crate::sweep::adaptive::Decision::Stop(_) => vec![],
        };
        let mut budget = vec![format!("{} points", chooser.point_budget())];
        if a.max_time_s > 0.0 {
            budget.push(hms(a.max_time_s));
        }
        outln!(
            "adaptive     the grid above is the candidates: a coarse pass of {} points ({}), then rounds of {} fitting {}; \
             stops when every parameter is within {} % or at {}",
            points.len(),
            hms(chooser.estimate_s(std::slice::from_ref(&points))),
            a.batch,
            a.models.join(", "),
            100.0 * a.target_rel_uncertainty,
            budget.join(" or ")
        );
    }
    Ok(())
}

/// A runtime whose clock is virtual (paused: it jumps to the next timer when idle) or real.
fn runtime(virtual_clock: bool) -> Result<tokio::runtime::Runtime> {
    let mut b = tokio::runtime::Builder::new_current_thread();
    b.enable_all();
    if virtual_clock {
        b.start_paused(true);
    }
    Ok(b.build()?)
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Demo(args) => sweep::run_demo(args),
        Command::Sweep(args) => sweep::run_sweep(args),
        Command::Replay(args) => replay::run_replay(args),
        Command::Eval(args) => eval::run(args),
        Command::Export(args) => {
            let path = crate::report::export::write(
                &args.session,
                &args.format,
                args.model.as_deref(),
                args.group.as_deref(),
                args.out.as_deref(),
            )?;
            outln!("wrote {}", path.display());
            Ok(())
        }
        Command::Report(args) => {
            let w = crate::report::write(&args.session, args.out.as_deref())?;
            outln!(
                "report in {} ({} figure{}, each also as SVG and PNG)",
                w.index.display(),
                w.figures.len(),
                if w.figures.len() == 1 { "" } else { "s" }
            );
            Ok(())
        }
        Command::Fit(args) => fit::run(args),
        Command::Sim(args) => {
            let cfg = sim_config(args.config.as_deref(), args.seed)?;
            if let Some(addr) = args.tcp
                && !addr.ip().is_loopback()
                && !args.allow_remote
            {
                bail!(UsageError(format!(
                    "--tcp {addr} is not a loopback address; add --allow-remote to serve other machines"
                )));
            }
            if let Some(path) = &args.instrument {
                let profile = rig::load_profile(path)?;
                // Real time: a host over a serial port paces and times out by the wall clock,
                // and a PR-655 loses characters that come closer than its interface takes.
                return runtime(false)?.block_on(rig::serve_on_ptys(profile, cfg));
            }
            runtime(!args.realtime)?.block_on(serve_sim(cfg, &args))
        }
        Command::Plan(args) => {
            let mut cfg = sweep_config(args.config.as_deref())?;
            let profile = match &args.instrument {
                Some(path) => Some(rig::load_profile(path)?),
                None => None,
            };
            if let Some(p) = &profile {
                let g = &mut cfg.geometry;
                g.occlusion_min_deg = g.occlusion_min_deg.max(p.instrument.occlusion_min_deg);
            }
            print_plan(&cfg, profile.as_ref())
        }
        Command::Ports => {
            let ports = serial::list()?;
            if ports.is_empty() {
                outln!("no serial ports found (the simulator is always available: gonio sim --pty)");
            }
            for p in ports {
                outln!("{}\t{}", p.path, p.description);
            }
            Ok(())
        }
        Command::Identify(args) if args.instrument.is_some() => oneoff::run_identify(args),
        Command::Identify(args) => {
            let virtual_clock = args.link.port.is_none() && args.link.tcp.is_none();
            runtime(virtual_clock)?.block_on(identify(args.link))
        }
        Command::Home(args) => oneoff::run_home(args),
        Command::Move(args) => oneoff::run_move(args),
        Command::Measure(args) => oneoff::run_measure(args),
    }
}

async fn open_link(link: &LinkArgs) -> Result<BoxedTransport> {
    if let Some(path) = &link.port {
        return Ok(Box::new(serial::open(path, link.baud)?));
    }
    if let Some(addr) = &link.tcp {
        return Ok(Box::new(tcp::connect(addr).await?));
    }
    eprintln!("no instrument named (--port or --tcp): using the built-in simulator");
    let (host, _task) = crate::sim::spawn_in_memory(SimConfig::default());
    Ok(Box::new(host))
}

async fn identify(link: LinkArgs) -> Result<()> {
    let mut d = Driver::new(open_link(&link).await?);
    for (device, name) in [(GONIO, "goniometer"), (SPECTRO, "spectrometer")] {
        let id = d.identify(device).await?;
        outln!("{name:<13} {} {} {}", id.model, id.version, id.serial);
    }
    outln!("axes          {}", d.status(0).await?.word());
    outln!("positions     {}", d.positions().await?);
    outln!("lamp          {}", d.lamp_state().await?);
    outln!("temperature   {:.2} °C", d.temperature().await?);
    Ok(())
}

async fn serve_sim(cfg: SimConfig, args: &SimArgs) -> Result<()> {
    let clock = if args.realtime { "real-time" } else { "virtual" };
    let origin = tokio::time::Instant::now();
    let mut sim = Simulator::new(cfg);
    if args.pty {
        let pty = crate::sim::pty::open().context("cannot open a pseudo-terminal")?;
        outln!("{}", pty.path.display());
        std::io::stdout().flush()?;
        eprintln!(
            "GSP-SIM serving on {} ({clock} clock); try: picocom -c {}",
            pty.path.display(),
            pty.path.display()
        );
        crate::sim::serve(&mut sim, origin, pty.master).await?;
    } else if let Some(addr) = args.tcp {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .with_context(|| format!("cannot listen on {addr}"))?;
        outln!("{}", listener.local_addr()?);
        std::io::stdout().flush()?;
        eprintln!("GSP-SIM listening on {} ({clock} clock)", listener.local_addr()?);
        loop {
            let (stream, peer) = listener.accept().await?;
            // Line-at-a-time traffic: Nagle's algorithm would hold each reply for the host's delayed ACK.
            stream.set_nodelay(true)?;
            eprintln!("connection from {peer}");
            let served = crate::sim::serve(&mut sim, origin, stream);
            tokio::pin!(served);
            // One instrument, one host: others are told so and closed, not left to time out.
            let ended = loop {
                tokio::select! {
                    r = &mut served => break r,
                    other = listener.accept() => {
                        let (other, from) = other?;
                        eprintln!("refused {from}: in use by {peer}");
                        tokio::spawn(crate::sim::refuse(other));
                    }
                }
            };
            if let Err(e) = ended {
                eprintln!("connection from {peer} ended: {e}");
            }
        }
    } else {
        let io = tokio::io::join(tokio::io::stdin(), tokio::io::stdout());
        crate::sim::serve(&mut sim, origin, io).await?;
        // Let motions and scans started by the last commands finish and report.
        let mut out = std::io::stdout();
        for chunk in sim.drain() {
            out.write_all(&chunk)?;
        }
        out.flush()?;
    }
    Ok(())
}
