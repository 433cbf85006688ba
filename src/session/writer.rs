//! The session writer: a [`Sink`] that puts a sweep's events on disk.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use super::lock::SessionLock;
use super::manifest::{Manifest, Run, Status};
use super::{
    MANIFEST, MEASUREMENTS, RAW, SYNC_EVERY, SessionError, TRANSCRIPT, io_err, measurements, raw, repair_torn_tail,
};
use crate::sweep::event::{Sink, SinkError, SpectrumUnit, SweepEvent};
use crate::sweep::plan::{Plan, Progress};

/// Why a run that never closed the session ended.
pub const CRASHED: &str = "the process ended without closing the session (killed, crashed or lost power)";

/// The transcript line marking where a run saw a stop request (Ctrl-C).
pub const STOP_MARK: &str = "# stop requested";

/// Writes one session directory.
pub struct SessionWriter {
    dir: PathBuf,
    meas: BufWriter<File>,
    raw: BufWriter<File>,
    manifest: Manifest,
    wall_start: SystemTime,
    last_sync: std::time::Instant,
    /// How the next run reaches its instrument, recorded when it starts.
    next_link: String,
    /// The built-in simulator's settings for the next run, when it is simulated.
    next_sim: Option<toml::Table>,
    next_profile: Option<toml::Table>,
    /// `adaptive.csv`, opened (anew) at this run's first round.
    adaptive: Option<BufWriter<File>>,
    /// Why this run's adaptive sweep stopped, once a round has said.
    adaptive_stop: Option<String>,
}

fn open_append(path: &Path) -> Result<BufWriter<File>, SessionError> {
    let f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(io_err(path))?;
    Ok(BufWriter::new(f))
}

impl SessionWriter {
    /// Creates the session in `dir` (which must not hold a session yet), whose
    /// lock the caller holds (`_held`: no second process writes it). The
    /// measurements header is written with `meta`, or later by the caller
    /// with [`measurements::write_header`] when `meta` is empty; `raw.csv` says
    /// whether its spectra are `unit` counts or radiances.
    pub fn create(
        dir: &Path,
        manifest: Manifest,
        meta: &[(&str, String)],
        unit: SpectrumUnit,
        _held: &SessionLock,
    ) -> Result<SessionWriter, SessionError> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let mpath = dir.join(MANIFEST);
        if mpath.exists() {
            return Err(SessionError::Corrupt {
                path: mpath,
                line: 1,
                reason: "a session is already here; resume it with --resume, or choose another --out".into(),
            });
        }
        manifest.save(&mpath)?;
        let mut w = SessionWriter {
            dir: dir.to_path_buf(),
            meas: open_append(&dir.join(MEASUREMENTS))?,
            raw: open_append(&dir.join(RAW))?,
            next_link: manifest.link.clone(),
            manifest,
            wall_start: SystemTime::now(),
            last_sync: std::time::Instant::now(),
            next_sim: None,
            next_profile: None,
            adaptive: None,
            adaptive_stop: None,
        };
        let h = if meta.is_empty() {
            None
        } else {
            Some(measurements::header(meta))
        };
        w.write_both(h.as_deref(), Some(&raw::header(unit)))
            .map_err(io_err(dir))?;
        Ok(w)
    }

    /// Opens `dir`, whose lock the caller holds, to continue it: repairs torn
    /// last lines, records how the last run ended, and says which points of
    /// `plan` are already measured.
    pub fn resume(dir: &Path, plan: &Plan, _held: &SessionLock) -> Result<(SessionWriter, Progress), SessionError> {
        let mpath = dir.join(MANIFEST);
        let mut manifest = Manifest::load(&mpath)?;
        let (mp, rp, tp) = (dir.join(MEASUREMENTS), dir.join(RAW), dir.join(TRANSCRIPT));
        for p in [&mp, &rp] {
            if !p.exists() {
                return Err(SessionError::Missing { path: p.clone() });
            }
        }
        // The transcript too: the next run's header must not be glued to a torn entry.
        for p in [&mp, &rp, &tp] {
            let cut = if p.exists() { repair_torn_tail(p)? } else { 0 };
            if cut > 0 {
                tracing::warn!("{}: removed a torn last line ({cut} bytes)", p.display());
            }
        }
        // A damaged transcript is refused now: a run appended to it could never be replayed.
        if tp.exists() {
            crate::protocol::transcript::Transcript::parse(&super::read_text(&tp)?).map_err(|e| {
                SessionError::Corrupt {
                    path: tp.clone(),
                    line: e.line,
                    reason: e.reason,
                }
            })?;
        }
        let (_, rows) = measurements::read_keys(&mp)?;
        let (max_ref, max_sample) = raw::max_ids(&rp)?;
        let mut progress = Progress {
            // Past any orphan raw row of a point that was being written when the process died.
            next_seq: rows.iter().map(|r| r.seq).max().unwrap_or(0).max(max_sample) + 1,
            next_ref: max_ref + 1,
            ..Progress::default()
        };
        for r in &rows {
            // A row is the plan point it was measured at: same orientation, read-back within 0.5°.
            if let Some(s) = plan.steps.iter().find(|s| {
                (s.point.orientation - r.orientation).abs() < 1e-6
                    && (s.point.inc - r.inc).abs() < 0.5
                    && (s.point.rcv - r.rcv).abs() < 0.5
            }) {
                progress.done.insert(s.point.key());
                progress.observed.push(crate::sweep::adaptive::Observation {
                    point: s.point,
                    angles: r.angles,
                    fr: r.fr,
                    u_rel: r.u_rel,
                });
            }
        }
        let earlier: usize = manifest.runs.iter().rev().skip(1).map(|r| r.measured).sum();
        if let Some(last) = manifest.runs.last_mut()
            && last.ended.is_none()
        {
            last.ended_because = Some(CRASHED.into());
            // Its count was never saved; the rows on disk say what it finished.
            last.measured = rows.len().saturating_sub(earlier);
        }
        manifest.points_measured = rows.len();
        manifest.save(&mpath)?;
        let w = SessionWriter {
            dir: dir.to_path_buf(),
            meas: open_append(&mp)?,
            raw: open_append(&rp)?,
            next_link: manifest.link.clone(),
            manifest,
            wall_start: SystemTime::now(),
            last_sync: std::time::Instant::now(),
            next_sim: None,
            next_profile: None,
            adaptive: None,
            adaptive_stop: None,
        };
        Ok((w, progress))
    }

    /// Records which instrument the session measures (known once it has answered).
    pub fn set_instrument(&mut self, instrument: &str) -> Result<(), SessionError> {
        self.manifest.instrument = instrument.to_string();
        self.manifest.save(&self.dir.join(MANIFEST))
    }

    /// Records how the run about to start reaches its instrument, and the
    /// built-in simulator's settings when it is simulated (written when it starts).
    pub fn set_link(&mut self, link: &str, sim: Option<toml::Table>) {
        self.next_link = link.to_string();
        self.next_sim = sim;
    }

    /// Records the instrument profile of the run about to start, when it is a rig.
    pub fn set_profile(&mut self, profile: Option<toml::Table>) {
        self.next_profile = profile;
    }

    /// Dates rows from `wall_start` (plus instrument time) instead of the moment of creation.
    pub fn set_clock(&mut self, wall_start: SystemTime) {
        self.wall_start = wall_start;
    }

    /// The session directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The manifest as it stands.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// Raw counts first, then the measurement row: a row in `measurements.csv`
    /// is the mark that a point is finished, so a crash between the two leaves
    /// at most an orphan raw row, never a row without its counts.
    fn write_both(&mut self, meas: Option<&str>, raw: Option<&str>) -> std::io::Result<()> {
        if let Some(r) = raw {
            self.raw.write_all(r.as_bytes())?;
            self.raw.flush()?;
        }
        if let Some(m) = meas {
            self.meas.write_all(m.as_bytes())?;
            self.meas.flush()?;
        }
        if self.last_sync.elapsed() >= SYNC_EVERY {
            self.sync()?;
        }
        Ok(())
    }

    fn sync(&mut self) -> std::io::Result<()> {
        self.meas.get_ref().sync_data()?;
        self.raw.get_ref().sync_data()?;
        self.last_sync = std::time::Instant::now();
        Ok(())
    }

    fn save_manifest(&mut self) -> Result<(), SinkError> {
        let path = self.dir.join(MANIFEST);
        self.manifest.save(&path).map_err(|e| SinkError {
            what: format!("writing {}", path.display()),
            source: std::io::Error::other(e.to_string()),
        })
    }

    fn end_run(&mut self, status: Status, because: Option<String>) -> Result<(), SinkError> {
        let _ = self.sync();
        self.manifest.status = status;
        if let Some(run) = self.manifest.runs.last_mut() {
            run.ended = Some(super::now_utc());
            run.ended_because = because;
        }
        self.save_manifest()
    }
}

impl Sink for SessionWriter {
    fn emit(&mut self, event: &SweepEvent) -> Result<(), SinkError> {
        let dir = self.dir.display().to_string();
        let fail = |source| SinkError {
            what: format!("writing the session in {dir}"),
            source,
        };
        match event {
            SweepEvent::Started { total, .. } => {
                self.manifest.status = Status::Running;
                self.manifest.points_planned = *total;
                self.manifest.runs.push(Run {
                    started: super::now_utc(),
                    ended: None,
                    measured: 0,
                    ended_because: None,
                    link: self.next_link.clone(),
                    sim: self.next_sim.clone(),
                    profile: self.next_profile.clone(),
                });
                self.save_manifest()
            }
            SweepEvent::Reference(r) => self.write_both(None, Some(&raw::row(r))).map_err(fail),
            SweepEvent::Point { raw: r, m } => {
                let ts = super::utc_after(self.wall_start, m.t_s);
                self.write_both(Some(&measurements::row(m, &ts)), Some(&raw::row(r)))
                    .map_err(fail)?;
                self.manifest.points_measured += 1;
                if let Some(run) = self.manifest.runs.last_mut() {
                    run.measured += 1;
                }
                Ok(())
            }
            SweepEvent::Note(_) | SweepEvent::Warmup { .. } => Ok(()),
            SweepEvent::StopRequested => {
                // Where the stop was seen, among the wire's entries: a replay asks for it there.
                let path = self.dir.join(super::TRANSCRIPT);
                let mut f = open_append(&path).map_err(|e| SinkError {
                    what: format!("writing {}", path.display()),
                    source: std::io::Error::other(e.to_string()),
                })?;
                f.write_all(format!("{STOP_MARK}\n").as_bytes())
                    .and_then(|()| f.flush())
                    .map_err(fail)
            }
            SweepEvent::Stopped { reason } => self.end_run(Status::Interrupted, Some(reason.clone())),
            SweepEvent::Round(r) => {
                if let crate::sweep::adaptive::Decision::Stop(why) = &r.decision {
                    self.adaptive_stop = Some(format!("adaptive sweep stopped: {why}"));
                }
                let path = self.dir.join(super::adaptive::FILE);
                let f = match &mut self.adaptive {
                    Some(f) => f,
                    None => {
                        let mut f = File::create(&path).map(BufWriter::new).map_err(fail)?;
                        f.write_all(super::adaptive::header().as_bytes()).map_err(fail)?;
                        self.adaptive.insert(f)
                    }
                };
                f.write_all(super::adaptive::round(r).as_bytes())
                    .and_then(|()| f.flush())
                    .map_err(fail)
            }
            SweepEvent::Finished { .. } => {
                let because = self
                    .adaptive_stop
                    .clone()
                    .unwrap_or_else(|| "every planned point measured".into());
                self.end_run(Status::Complete, Some(because))
            }
        }
    }
}
