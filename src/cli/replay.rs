//! `gonio replay`: run the unchanged sweep through a recorded session and compare what it writes.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::Args;

use super::live_fit::{LiveFit, Paced, Wall};
use super::rig::{ReopenWith, Replayed, RigWire};
use super::sweep::{Source, Wire, sweep};
use super::{UsageError, runtime};
use crate::instrument::profile::Profile;
use crate::protocol::transcript::{Entry, Transcript};
use crate::session::manifest::Manifest;
use crate::session::{CRASHED, STOP_MARK};
use crate::session::{MANIFEST, MEASUREMENTS, RAW, SessionError, TRANSCRIPT};
use crate::sweep::event::{Collect, Sink, SinkError, SweepEvent, Tee};
use crate::sweep::runner::StopSignal;
use crate::transport::replay::{ReplayHandle, ReplayTransport};

/// Options of `gonio replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recorded session directory.
    pub session: PathBuf,
    /// Where to regenerate the session (default: `<session>.replay`, or
    /// `<session>.reprocessed` with --reprocess).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Recompute β, f_r, XYZ and CIELAB from `raw.csv` instead of replaying the wire.
    #[arg(long)]
    pub reprocess: bool,
    /// With --reprocess: a sweep configuration whose colorimetry to use.
    #[arg(long, requires = "reprocess")]
    pub config: Option<PathBuf>,
    /// Feed the measurements the replay emits to the fitter (comma-separated models, or `all`).
    #[arg(long, value_name = "MODELS", conflicts_with = "reprocess", num_args = 0..=1, default_missing_value = "all")]
    pub fit: Option<String>,
    /// With --fit: deliver the recorded points to the fitter at X times the pace they
    /// were measured at (default: as fast as the replay runs).
    #[arg(long, value_name = "X", requires = "fit")]
    pub speed: Option<f64>,
}

/// The replay went another way than the recording.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Diverged(pub String);

fn start_time(path: &Path) -> Result<std::time::SystemTime, SessionError> {
    let (meta, _) = crate::session::measurements::read_keys(path)?;
    let corrupt = |reason: String| SessionError::Corrupt {
        path: path.to_path_buf(),
        line: 1,
        reason,
    };
    let v = meta
        .iter()
        .find(|(k, _)| k == "start_time")
        .map(|(_, v)| v.clone())
        .ok_or_else(|| corrupt("no `# start_time:` header".into()))?;
    humantime::parse_rfc3339(&v).map_err(|e| corrupt(format!("start_time {v:?}: {e}")))
}

/// Ends a replayed run where the recorded run stopped writing rows. A run killed after
/// the instrument's reply reached the transcript, but before its row reached
/// `measurements.csv`, is replayed that far and no further, as it ended.
struct RowLimit {
    rows: Option<usize>,
    seen: usize,
    reached: bool,
}

impl Sink for RowLimit {
    fn emit(&mut self, event: &SweepEvent) -> Result<(), SinkError> {
        if let SweepEvent::Point { .. } = event {
            if self.rows.is_some_and(|r| self.seen >= r) {
                self.reached = true;
                return Err(SinkError {
                    what: "replaying a run that ended here".into(),
                    source: std::io::Error::other("the recorded run wrote no further rows"),
                });
            }
            self.seen += 1;
        }
        Ok(())
    }
}

/// One port's recording being replayed.
#[derive(Clone)]
struct ReplayedPort {
    /// The controller's name (`None`: the one port of a GSP instrument).
    name: Option<String>,
    /// The replay's handle.
    handle: ReplayHandle,
    /// Entries recorded on the port.
    entries: usize,
}

/// The wire a run is replayed over: its one GSP port, or each port of its rig
/// with the entries recorded on it.
fn replay_wire(
    session: &Path,
    profile: Option<toml::Table>,
    entries: Vec<Entry>,
    losses: &[(usize, String)],
) -> Result<(Wire, Vec<ReplayedPort>)> {
    let Some(table) = profile else {
        let n = entries.len();
        let (transport, handle) = ReplayTransport::new(entries);
        let port = ReplayedPort {
            name: None,
            handle: handle.clone(),
            entries: n,
        };
        let wire = Wire::Gsp {
            transport: Box::new(transport),
            recording: Some(handle),
        };
        return Ok((wire, vec![port]));
    };
    let profile: Profile = table.try_into().map_err(|e| SessionError::Corrupt {
        path: session.join(MANIFEST),
        line: 1,
        reason: format!("a run's instrument profile: {e}"),
    })?;
    // Each port's entries, in stretches: a new one begins where the port vanished.
    let mut by_port: BTreeMap<String, Vec<Vec<Entry>>> = profile
        .controllers
        .keys()
        .map(|k| (k.clone(), vec![Vec::new()]))
        .collect();
    let mut losses = losses.iter().peekable();
    for (i, e) in entries.into_iter().enumerate() {
        while let Some((_, name)) = losses.next_if(|(at, _)| *at <= i) {
            if let Some(stretches) = by_port.get_mut(name) {
                stretches.push(Vec::new());
            }
        }
        let name = e.port.clone().unwrap_or_default();
        match by_port.get_mut(&name).and_then(|s| s.last_mut()) {
            Some(list) => list.push(e),
            None => {
                return Err(SessionError::Corrupt {
                    path: session.join(TRANSCRIPT),
                    line: 1,
                    reason: format!("an entry on port {name:?}, which the run's profile does not have"),
                }
                .into());
            }
        }
    }
    for (_, name) in losses {
        // A port lost after the last entry: its stretch ends there too.
        if let Some(stretches) = by_port.get_mut(name) {
            stretches.push(Vec::new());
        }
    }
    let mut ports = Vec::new();
    let mut transports = BTreeMap::new();
    let mut recordings = BTreeMap::new();
    let mut later: BTreeMap<String, VecDeque<(crate::transport::BoxedTransport, ReplayHandle)>> = BTreeMap::new();
    for (name, stretches) in by_port {
        let last = stretches.len() - 1;
        for (k, list) in stretches.into_iter().enumerate() {
            let n = list.len();
            // Every stretch but the last ended with its port vanishing.
            let (t, h) = if k < last {
                ReplayTransport::vanishing(list)
            } else {
                ReplayTransport::new(list)
            };
            ports.push(ReplayedPort {
                name: Some(name.clone()),
                handle: h.clone(),
                entries: n,
            });
            let t: crate::transport::BoxedTransport = Box::new(t);
            if k == 0 {
                transports.insert(name.clone(), t);
                recordings.insert(name.clone(), h);
            } else {
                later.entry(name.clone()).or_default().push_back((t, h));
            }
        }
    }
    let wire = Wire::Rig(Box::new(RigWire {
        profile,
        ports: transports,
        recordings,
        hand: Box::new(Replayed),
        reopen: ReopenWith::Replay(later),
    }));
    Ok((wire, ports))
}

/// One run of a session transcript.
struct RecordedRun {
    /// When it started.
    start: std::time::SystemTime,
    /// Its exchange.
    transcript: Transcript,
    /// Entries before the run saw a stop request (Ctrl-C), if it saw one.
    stop_after: Option<usize>,
    /// Where a rig's port vanished: entries before it, and the controller.
    losses: Vec<(usize, String)>,
}

/// The runs of a session transcript.
fn load_runs(path: &Path) -> Result<Vec<RecordedRun>, SessionError> {
    if !path.exists() {
        return Err(SessionError::Missing {
            path: path.to_path_buf(),
        });
    }
    let text = crate::session::read_text(path)?;
    let mut runs: Vec<(std::time::SystemTime, usize, String)> = Vec::new();
    for (i, line) in whole_lines(&text).lines().enumerate() {
        if let Some(rest) = line.strip_prefix("# run started ") {
            let stamp = rest.split_whitespace().next().unwrap_or("");
            let t = humantime::parse_rfc3339(stamp).map_err(|e| SessionError::Corrupt {
                path: path.to_path_buf(),
                line: i + 1,
                reason: format!("run start {stamp:?}: {e}"),
            })?;
            runs.push((t, i, String::new()));
        } else if let Some(r) = runs.last_mut() {
            r.2.push_str(line);
            r.2.push('\n');
        }
    }
    if runs.is_empty() {
        return Err(SessionError::Corrupt {
            path: path.to_path_buf(),
            line: 1,
            reason: "no `# run started` line".into(),
        });
    }
    runs.into_iter()
        .map(|(start, first, body)| {
            // Line numbers in errors count from the top of the file.
            let parse = |text: &str| {
                Transcript::parse(text).map_err(|e| SessionError::Corrupt {
                    path: path.to_path_buf(),
                    line: first + 1 + e.line,
                    reason: e.reason,
                })
            };
            let marks = marks(&body);
            let stop = STOP_MARK.trim_start_matches("# ");
            let stop_after = marks.iter().find(|(_, m)| *m == stop).map(|(n, _)| *n);
            let losses = marks
                .iter()
                .filter_map(|(n, m)| Some((*n, m.strip_prefix("port ")?.strip_suffix(" lost")?.to_string())))
                .collect();
            Ok(RecordedRun {
                start,
                transcript: parse(&body)?,
                stop_after,
                losses,
            })
        })
        .collect()
}

/// The comments of a run's transcript body (`# ` taken off), each with the
/// number of entries recorded before it: where the run saw a stop request,
/// where a rig's port was lost. A line that is neither a comment, a setting
/// nor blank is an entry, as `Transcript::parse` reads it.
fn marks(body: &str) -> Vec<(usize, &str)> {
    let mut entries = 0;
    let mut out = Vec::new();
    for line in body.lines() {
        let line = line.trim_start();
        if let Some(c) = line.strip_prefix('#') {
            out.push((entries, c.strip_prefix(' ').unwrap_or(c)));
        } else if !line.is_empty() && !line.starts_with('%') {
            entries += 1;
        }
    }
    out
}

/// `text` up to its last complete line: a process killed while writing leaves a torn one,
/// which resuming would cut and which no replay writes.
fn whole_lines(text: &str) -> &str {
    &text[..text.rfind('\n').map_or(0, |i| i + 1)]
}

/// The data rows of a CSV text (its lines but the `#` header and the column names).
fn data_rows(text: &str) -> usize {
    text.lines().filter(|l| !l.starts_with('#')).count().saturating_sub(1)
}

fn load_transcript(path: &Path) -> Result<Transcript, SessionError> {
    if !path.exists() {
        return Err(SessionError::Missing {
            path: path.to_path_buf(),
        });
    }
    let text = crate::session::read_text(path)?;
    Transcript::parse(whole_lines(&text)).map_err(|e| SessionError::Corrupt {
        path: path.to_path_buf(),
        line: e.line,
        reason: e.reason,
    })
}

/// The first line (1-based) where two texts differ, with both lines.
fn first_difference(a: &str, b: &str) -> Option<(usize, String, String)> {
    let (mut la, mut lb) = (a.lines(), b.lines());
    for n in 1.. {
        match (la.next(), lb.next()) {
            (None, None) => return None,
            (x, y) if x == y => continue,
            (x, y) => {
                return Some((
                    n,
                    x.unwrap_or("(end of file)").to_string(),
                    y.unwrap_or("(end of file)").to_string(),
                ));
            }
        }
    }
    None
}

/// Compares the recorded session's files with the replay's. `killed`: the last run was
/// killed, so the recorded `raw.csv` may end with the counts of a point whose row was
/// never written (the kill fell between the two), which the replay does not write.
fn compare(original: &Path, replay: &Path, killed: bool) -> Result<Vec<(String, usize)>> {
    let mut counts = Vec::new();
    for name in [MEASUREMENTS, RAW] {
        let (a, b) = (original.join(name), replay.join(name));
        let ta = crate::session::read_text(&a)?;
        let mut ta = whole_lines(&ta);
        let tb = crate::session::read_text(&b)?;
        if killed
            && name == RAW
            && let Some(orphan) = ta.strip_prefix(tb.as_str())
            && orphan.lines().count() == 1
            && orphan.split(',').nth(1) == Some("sample")
        {
            ta = &ta[..tb.len()];
        }
        if let Some((line, want, got)) = first_difference(ta, &tb) {
            let seq = got.split(',').next().unwrap_or("?");
            bail!(Diverged(format!(
                "{name} differs first at line {line} (row {seq}):\n  recorded: {}\n  replayed: {}",
                want.chars().take(160).collect::<String>(),
                got.chars().take(160).collect::<String>()
            )));
        }
        counts.push((name.to_string(), data_rows(ta)));
    }
    let (ta, tb) = (
        load_transcript(&original.join(TRANSCRIPT))?,
        load_transcript(&replay.join(TRANSCRIPT))?,
    );
    if let Some(i) = (0..ta.entries.len().max(tb.entries.len())).find(|&i| ta.entries.get(i) != tb.entries.get(i)) {
        bail!(Diverged(format!(
            "{TRANSCRIPT} differs first at entry {} ({:?} vs {:?})",
            i + 1,
            ta.entries.get(i).map(|e| e.to_line()),
            tb.entries.get(i).map(|e| e.to_line())
        )));
    }
    counts.push((TRANSCRIPT.to_string(), ta.entries.len()));
    Ok(counts)
}

/// `gonio replay SESSION`.
pub fn run_replay(args: ReplayArgs) -> Result<()> {
    if args.reprocess {
        return super::reprocess::run(&args.session, args.out.as_deref(), args.config.as_deref());
    }
    let session = &args.session;
    let manifest = Manifest::load(&session.join(MANIFEST))?;
    let runs = load_runs(&session.join(TRANSCRIPT))?;
    if runs.len() != manifest.runs.len().max(1) {
        return Err(SessionError::Corrupt {
            path: session.join(TRANSCRIPT),
            line: 1,
            reason: format!(
                "{} runs recorded, but the manifest lists {}",
                runs.len(),
                manifest.runs.len()
            ),
        }
        .into());
    }
    start_time(&session.join(MEASUREMENTS))?;
    if !session.join(RAW).exists() {
        return Err(SessionError::Missing {
            path: session.join(RAW),
        }
        .into());
    }
    let out = args.out.clone().unwrap_or_else(|| {
        let mut name = session.file_name().unwrap_or_default().to_os_string();
        name.push(".replay");
        session.with_file_name(name)
    });
    if args.speed.is_some_and(|x| !(x.is_finite() && x > 0.0)) {
        bail!(UsageError("--speed must be a positive number".into()));
    }
    // Before the sweep's own check, whose advice (--resume) a replay has no flag for.
    if out.join(MANIFEST).exists() {
        bail!(UsageError(format!(
            "{} already holds a session (an earlier replay?); remove it, or choose another --out",
            out.display()
        )));
    }
    let printer = super::sweep::Printer::default();
    // The fitter takes each orientation while the replay goes on, as it would a live sweep's.
    let mut live = LiveFit::printing(args.fit.as_deref(), &printer)?;
    let claim = super::sweep::claim(&out)?;
    let mut collect = Collect::default();
    let last = runs.len() - 1;
    // A run that was killed is replayed as far as the rows it finished, which resuming
    // recorded; a kill can land after a reply reached the transcript but before its row.
    let mut limits: Vec<Option<usize>> = (0..runs.len())
        .map(|k| {
            let run = manifest
                .runs
                .get(k)
                .filter(|r| k < last && r.ended_because.as_deref() == Some(CRASHED));
            run.map(|r| r.measured)
        })
        .collect();
    // A last run that never closed the session (killed, and not resumed since) ends
    // where its recording ends, after the complete rows it left on disk.
    let killed_last = manifest.status == crate::session::manifest::Status::Running;
    if killed_last {
        let text = crate::session::read_text(&session.join(MEASUREMENTS))?;
        let rows = data_rows(whole_lines(&text));
        let earlier: usize = manifest.runs.iter().take(last).map(|r| r.measured).sum();
        limits[last] = Some(rows.saturating_sub(earlier));
    }
    for (k, run) in runs.into_iter().enumerate() {
        let profile = manifest.runs.get(k).and_then(|r| r.profile.clone());
        let (wire, ports) = replay_wire(session, profile, run.transcript.entries, &run.losses)?;
        // The stop is asked for where the recorded run saw it: once the entries before it are played.
        let stop = match run.stop_after {
            Some(n) => {
                let ports = ports.clone();
                StopSignal::when(move || ports.iter().map(|p| p.entries - p.handle.remaining()).sum::<usize>() >= n)
            }
            None => StopSignal::never(),
        };
        let source = Source {
            wire,
            link: format!("replay of {}", session.display()),
            seed: manifest.seed,
            sim: manifest.runs.get(k).and_then(|r| r.sim.clone()),
        };
        let mut paced;
        let fit_sink: &mut dyn Sink = match args.speed {
            Some(x) => {
                paced = Paced::new(&mut live, x, Wall::new());
                &mut paced
            }
            None => &mut live,
        };
        let mut limit = RowLimit {
            rows: limits[k],
            seen: 0,
            reached: false,
        };
        let mut fed = Tee(&mut collect, fit_sink);
        let mut sinks = Tee(&mut limit, &mut fed);
        let result = runtime(true)?.block_on(sweep(
            manifest.config.clone(),
            source,
            &claim,
            k > 0,
            &mut sinks,
            printer.clone(),
            run.start,
            stop,
        ));
        if limit.reached {
            // What the replay sends after that point (parking, say) was never recorded.
            continue;
        }
        // The port that departed first from its recording.
        let diverged = ports
            .iter()
            .filter_map(|p| p.handle.divergence().map(|d| (p, d)))
            .min_by(|a, b| a.1.t.total_cmp(&b.1.t));
        if let Some((port, d)) = diverged {
            let (handle, entries) = (&port.handle, port.entries);
            // An earlier run that was cut short (killed, unplugged) ends where its recording ends.
            let cut_short = (k < last || killed_last) && d.entry >= entries;
            if !cut_short {
                let rows = collect
                    .0
                    .iter()
                    .filter(|e| matches!(e, crate::sweep::event::SweepEvent::Point { .. }))
                    .count();
                let on = port.name.as_ref().map(|n| format!(" of port {n}")).unwrap_or_default();
                bail!(Diverged(format!(
                    "the replay of run {} diverged at transcript entry {}{on} of {entries} (t = {:.6} s), during `{}`:\n  recorded: {}\n  sent:     {}\n  it affects row {} of measurements.csv",
                    k + 1,
                    d.entry + 1,
                    d.t,
                    handle.command_before(d.entry.saturating_sub(1)).unwrap_or_default(),
                    d.expected,
                    d.actual,
                    rows + 1
                )));
            }
            continue;
        }
        match result {
            Ok(_) => {}
            // A run the user stopped, or whose instrument went away, ends the same way in the replay.
            Err(e) if e.downcast_ref::<super::sweep::Interrupted>().is_some() && k < last => {}
            Err(e)
                if e.downcast_ref::<super::sweep::Interrupted>().is_some()
                    && manifest.status != crate::session::manifest::Status::Complete => {}
            Err(e) => return Err(e),
        }
    }
    let interim = live.map(LiveFit::finish).unwrap_or_default();
    let dir = out.clone();
    let counts = compare(session, &dir, killed_last)?;
    outln!(
        "reproduced {}: identical {}",
        session.display(),
        counts
            .iter()
            .map(|(f, n)| format!("{f} ({n} rows)"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    outln!("replayed session in {}", dir.display());
    if let Some(models) = &args.fit {
        outln!("{} orientations fitted while the replay ran", interim.len());
        // The final fit takes the very events the replayed sweep emitted, as it would a live sweep's.
        let mut data = crate::dataset::dataset_from_events(&collect.0, 80.0);
        let white = crate::color::Weights::new(manifest.config.colorimetry).white;
        data.white = Some([white.x, white.y, white.z]);
        // An adaptive session's rows by their shares of its grid, as `gonio fit` weighs them.
        let weighed = super::grid_weights::weigh(&mut data, &manifest, session, 80.0)?;
        if let Some(w) = &weighed {
            outln!("weights: {}", w.describe());
        }
        let fits = crate::fit::run::fit_all(&data, models, crate::fit::run::Mode::Joint, 1)?;
        let source = crate::dataset::Source {
            path: session.display().to_string(),
            format: "the points the replayed sweep emitted".into(),
            channel: format!("Y, {}", manifest.config.colorimetry),
            units: "f_r = Y/100/π, sr⁻¹, no cosine factor".into(),
            rows: collect.0.iter().filter_map(crate::dataset::row_of).count(),
            weights: weighed.map(|w| w.describe()),
        };
        let found = crate::dataset::features::features(&data);
        crate::fit::results::write_results(
            &dir.join("fit"),
            &data,
            &fits,
            1,
            Some(&source),
            &found,
            &crate::fit::budget::Budget::default(),
        )?;
        out!("{}", crate::fit::results::ranking_table(&fits));
        outln!("fit results in {}", dir.join("fit").display());
    }
    Ok(())
}
