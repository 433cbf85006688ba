//! Reading measurements into a [`Dataset`], whatever they come from: one
//! submodule per format, chosen by [`read`] from the path and confirmed by content.
//!
//! - [`gsp`]: a session's `measurements.csv` (gsp-csv), or any CSV with its
//!   geometry columns (or their other spellings, [`table::SPELLINGS`]) and an
//!   f_r or `Y` column: a plain CSV;
//! - [`astm`]: an ASTM E1392-style table (what `gonio export --format astm` writes);
//! - [`alta`]: ALTA text data (`.dat`);
//! - [`merl`]: the MERL binary format (`.binary`);
//! - [`events`]: the points a sweep (live or replayed) emits;
//! - [`table`]: the CSV splitting and cell checks the CSV readers (and `gonio eval`) share;
//! - [`features`]: the retro-reflection peak and the specular lobe of each incidence.
//!
//! Layer 3: reads files (through `session`'s text reader) and sweep events; never a port.
//! Every error names the file and line (a MERL file: the header field or the byte
//! offset), and is a [`UsageError`] (exit 2) unless the file is not UTF-8 (a corrupt
//! session file, also exit 2).

pub mod alta;
pub mod astm;
pub mod events;
pub mod features;
pub mod gsp;
pub mod merl;
pub mod table;

use std::path::Path;

use anyhow::Result;
use serde::Serialize;

pub use crate::error::UsageError;
use crate::fit::Dataset;
pub use events::{dataset_from_events, row_of};
pub use gsp::{read_dataset, read_rows};

/// What an input is, as `gonio fit` prints it and `fit/summary.toml` records it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Source {
    /// The file read.
    pub path: String,
    /// Its format, with what its header declares (`ALTA text data, #PARAM_IN …`).
    pub format: String,
    /// The channel its values are (`Y`, `Y from RGB`, `monochrome …`).
    pub channel: String,
    /// The units of the values fitted, and whether a cosine factor was removed.
    pub units: String,
    /// Rows (samples, or a MERL table's cells) read, before any is left out.
    pub rows: usize,
    /// How the samples were weighted, when not alike (an adaptive session's
    /// rows by their shares of the plan's grid).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weights: Option<String>,
}

/// A data set and what it was read from.
#[derive(Debug, Clone)]
pub struct Input {
    /// The samples.
    pub data: Dataset,
    /// What they are.
    pub source: Source,
}

/// Reads `path` into a data set, samples with θ beyond `max_theta` left out: a
/// directory is a session (its `measurements.csv`); a `.dat` file ALTA text data,
/// a `.binary` file a MERL table; anything else a CSV, an ASTM E1392-style table
/// if its header has a scatter-angle column (`theta_s_deg`) or names E1392, else a
/// gsp-csv or plain CSV. A file that does not parse as its format says so,
/// naming the file and line.
pub fn read(path: &Path, max_theta: f64) -> Result<Input> {
    if path.is_dir() {
        return gsp::read(&path.join(crate::session::MEASUREMENTS), max_theta);
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    match ext.as_str() {
        "dat" => alta::read(path, max_theta),
        "binary" => merl::read(path, max_theta),
        _ => {
            // The head decides; a gsp-csv or plain CSV is then read as a stream.
            let stream = table::Stream::open(path)?;
            if astm::is_astm(&stream.head) {
                astm::parse(path, &read_input(path)?, max_theta)
            } else {
                gsp::read_stream(path, stream, max_theta)
            }
        }
    }
}

/// The text of an input file named on the command line: one that cannot be
/// read is the caller's mistake (exit 2), and bytes that are not UTF-8 make it
/// corrupt at their line.
pub fn read_input(path: &Path) -> Result<String> {
    crate::session::read_text(path).map_err(|e| match e {
        crate::session::SessionError::Io { .. } => UsageError(e.to_string()).into(),
        other => other.into(),
    })
}

/// A `UsageError` naming `path` and `line`: `path:line: what`.
pub(crate) fn at_line(path: &Path, line: usize, what: impl std::fmt::Display) -> anyhow::Error {
    UsageError(format!("{}:{line}: {what}", path.display())).into()
}
