//! `gonio replay`: run the unchanged sweep through a recorded session and compare what it writes.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::Args;

use super::sweep::{Source, sweep};
use super::{UsageError, runtime};
use crate::protocol::transcript::Transcript;
use crate::session::manifest::Manifest;
use crate::session::{MANIFEST, MEASUREMENTS, RAW, SessionError, TRANSCRIPT, io_err};
use crate::sweep::event::Collect;
use crate::transport::replay::ReplayTransport;

/// Options of `gonio replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recorded session directory.
    pub session: PathBuf,
    /// Where to regenerate the session (default: `<session>.replay`).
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

fn load_transcript(path: &Path) -> Result<Transcript, SessionError> {
    if !path.exists() {
        return Err(SessionError::Missing {
            path: path.to_path_buf(),
        });
    }
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    Transcript::parse(&text).map_err(|e| SessionError::Corrupt {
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

fn compare(original: &Path, replay: &Path) -> Result<Vec<(String, usize)>> {
    let mut counts = Vec::new();
    for name in [MEASUREMENTS, RAW] {
        let (a, b) = (original.join(name), replay.join(name));
        let ta = std::fs::read_to_string(&a).map_err(io_err(&a))?;
        let tb = std::fs::read_to_string(&b).map_err(io_err(&b))?;
        if let Some((line, want, got)) = first_difference(&ta, &tb) {
            let seq = got.split(',').next().unwrap_or("?");
            bail!(Diverged(format!(
                "{name} differs first at line {line} (row {seq}):\n  recorded: {}\n  replayed: {}",
                want.chars().take(160).collect::<String>(),
                got.chars().take(160).collect::<String>()
            )));
        }
        counts.push((
            name.to_string(),
            ta.lines().filter(|l| !l.starts_with('#')).count().saturating_sub(1),
        ));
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
    if manifest.runs.len() != 1 {
        bail!(UsageError(format!(
            "{} was recorded in {} runs (it was resumed); replay reproduces sessions recorded in one run",
            session.display(),
            manifest.runs.len()
        )));
    }
    let transcript = load_transcript(&session.join(TRANSCRIPT))?;
    let wall_start = start_time(&session.join(MEASUREMENTS))?;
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
    let entries = transcript.entries.len();
    let (transport, handle) = ReplayTransport::new(transcript.entries);
    let source = Source {
        transport: Box::new(transport),
        link: format!("replay of {}", session.display()),
        seed: manifest.seed,
    };
    let mut collect = Collect::default();
    let result = runtime(true)?.block_on(sweep(
        manifest.config.clone(),
        source,
        out.clone(),
        false,
        &mut collect,
        wall_start,
    ));
    if let Some(d) = handle.divergence() {
        let rows = collect
            .0
            .iter()
            .filter(|e| matches!(e, crate::sweep::event::SweepEvent::Point { .. }))
            .count();
        bail!(Diverged(format!(
            "the replay diverged at transcript entry {} of {entries} (t = {:.6} s), during `{}`:\n  recorded: {}\n  sent:     {}\n  it affects row {} of measurements.csv",
            d.entry + 1,
            d.t,
            handle.command_before(d.entry.saturating_sub(1)).unwrap_or_default(),
            d.expected,
            d.actual,
            rows + 1
        )));
    }
    let (dir, n) = match result {
        Ok(r) => r,
        Err(e)
            if e.downcast_ref::<super::sweep::Interrupted>().is_some()
                && manifest.status != crate::session::manifest::Status::Complete =>
        {
            (out.clone(), collect.0.len())
        }
        Err(e) => return Err(e),
    };
    let _ = n;
    let counts = compare(session, &dir)?;
    println!(
        "reproduced {}: identical {}",
        session.display(),
        counts
            .iter()
            .map(|(f, n)| format!("{f} ({n} rows)"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!("replayed session in {}", dir.display());
    if let Some(models) = &args.fit {
        // The fitter takes the very events the replayed sweep emitted, as it would a live sweep's.
        let data = super::fit::dataset_from_events(&collect.0, 80.0);
        let fits = super::fit::fit_all(&data, models, super::fit::Mode::Joint, 1, 2)?;
        print!("{}", super::fit::ranking_table(&fits));
        super::fit::write_results(&dir.join("fit"), &data, &fits, 1)?;
        println!("fit results in {}", dir.join("fit").display());
    }
    Ok(())
}
