//! A session directory: the unit that is resumed, replayed, fitted and reported.
//!
//! Layer 2. `manifest.toml` (what, with which settings, how far), the
//! acquisition log `measurements.csv` (gsp-csv v1), `raw.csv` (every count of
//! every scan) and `transcript.log` (every byte on the wire); `gonio.log`
//! holds the program's log lines, and `session.lock` (see [`lock`]) keeps a
//! second process out while one writes. Rows are flushed as they are written and synced to disk at least every
//! [`SYNC_EVERY`], so a crash loses at most the line being written, which
//! [`repair_torn_tail`] removes on resume. An adaptive sweep also writes
//! `adaptive.csv` ([`adaptive`]), why each point was chosen.

pub mod adaptive;
pub mod lock;
pub mod manifest;
pub mod measurements;
pub mod raw;
pub mod transcript;
mod writer;

use std::io;
use std::path::{Path, PathBuf};
use std::time::Duration;

pub use writer::{CRASHED, STOP_MARK, SessionWriter};

/// Longest a written row may stay only in the operating system's cache.
pub const SYNC_EVERY: Duration = Duration::from_secs(2);

/// File names inside a session directory.
pub const MANIFEST: &str = "manifest.toml";
/// The acquisition log.
pub const MEASUREMENTS: &str = "measurements.csv";
/// Raw counts.
pub const RAW: &str = "raw.csv";
/// Wire transcript.
pub const TRANSCRIPT: &str = "transcript.log";
/// The program's log lines.
pub const LOG: &str = "gonio.log";

/// A session file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// Reading or writing failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: io::Error,
    },
    /// The file's content is not what its format says.
    #[error("{}:{line}: {reason}", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// The file was written by a newer, incompatible gonio.
    #[error("{}: format {format} version {found} is newer than this gonio reads ({supported}); use a newer gonio", path.display())]
    TooNew {
        /// The file.
        path: PathBuf,
        /// Format name.
        format: String,
        /// Version found.
        found: String,
        /// Major version this build reads.
        supported: String,
    },
    /// Another process is writing the session.
    #[error("{} is in use by {holder}: wait for it to end, or stop it (Ctrl-C) and resume", dir.display())]
    Busy {
        /// The session directory.
        dir: PathBuf,
        /// Who holds it, as its lock file says.
        holder: String,
    },
    /// The session directory lacks a file.
    #[error("{}: missing from the session", path.display())]
    Missing {
        /// The file.
        path: PathBuf,
    },
}

/// Wraps an I/O error with its path.
pub fn io_err(path: &Path) -> impl FnOnce(io::Error) -> SessionError + '_ {
    move |source| SessionError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Reads a session's text file; bytes that are not UTF-8 make it corrupt at
/// their line (a damaged file is a file to repair, not a disk failure).
pub fn read_text(path: &Path) -> Result<String, SessionError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    String::from_utf8(bytes).map_err(|e| {
        let good = e.utf8_error().valid_up_to();
        let line = e.as_bytes()[..good].iter().filter(|b| **b == b'\n').count() + 1;
        SessionError::Corrupt {
            path: path.to_path_buf(),
            line,
            reason: "not UTF-8 text".into(),
        }
    })
}

/// Checks a `major.minor` version against the major this build reads.
pub fn check_version(path: &Path, format: &str, found: &str, major: u32) -> Result<(), SessionError> {
    let m: Option<u32> = found.split('.').next().and_then(|m| m.parse().ok());
    match m {
        Some(m) if m <= major => Ok(()),
        Some(_) => Err(SessionError::TooNew {
            path: path.to_path_buf(),
            format: format.to_string(),
            found: found.to_string(),
            supported: format!("{major}.x"),
        }),
        None => Err(SessionError::Corrupt {
            path: path.to_path_buf(),
            line: 1,
            reason: format!("version {found:?} is not major.minor"),
        }),
    }
}

/// Cuts a file back to its last complete line (a crash can leave a torn
/// one); returns the number of bytes removed.
pub fn repair_torn_tail(path: &Path) -> Result<u64, SessionError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let keep = bytes.iter().rposition(|b| *b == b'\n').map_or(0, |i| i + 1);
    let cut = (bytes.len() - keep) as u64;
    if cut > 0 {
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(io_err(path))?;
        f.set_len(keep as u64).map_err(io_err(path))?;
        f.sync_all().map_err(io_err(path))?;
    }
    Ok(cut)
}

/// `t` cut to whole microseconds, so that it survives being written and read back.
pub fn whole_micros(t: std::time::SystemTime) -> std::time::SystemTime {
    let d = t.duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    std::time::UNIX_EPOCH + Duration::from_micros(d.as_micros() as u64)
}

/// `t` as RFC 3339 UTC with microseconds.
pub fn utc(t: std::time::SystemTime) -> String {
    humantime::format_rfc3339_micros(t).to_string()
}

/// Now, as RFC 3339 UTC with microseconds.
pub fn now_utc() -> String {
    humantime::format_rfc3339_micros(std::time::SystemTime::now()).to_string()
}

/// `start` plus `secs`, as RFC 3339 UTC with microseconds.
pub fn utc_after(start: std::time::SystemTime, secs: f64) -> String {
    humantime::format_rfc3339_micros(start + Duration::from_secs_f64(secs.max(0.0))).to_string()
}
