//! Reading measurements into a [`Dataset`](crate::fit::Dataset), whatever they come
//! from: one submodule per format.
//!
//! - [`gsp`]: a session's `measurements.csv` (gsp-csv), or any CSV with its
//!   geometry columns and `brdf_Y_sr` or `Y`;
//! - [`merl`]: the MERL binary format's geometry (the export writes it);
//! - [`events`]: the points a sweep (live or replayed) emits;
//! - [`table`]: the CSV splitting and cell checks the CSV readers (and `gonio eval`) share.
//!
//! Layer 3: reads files (through `session`'s text reader) and sweep events; never a port.
//! Every error names the file and line, and is a [`UsageError`] (exit 2) unless the
//! file is not UTF-8 (a corrupt session file, also exit 2).

pub mod events;
pub mod gsp;
pub mod merl;
pub mod table;

use std::path::Path;

use anyhow::Result;

pub use crate::error::UsageError;
pub use events::{dataset_from_events, row_of};
pub use gsp::{read_dataset, read_rows};

/// The text of an input file named on the command line: one that cannot be
/// read is the caller's mistake (exit 2), and bytes that are not UTF-8 make it
/// corrupt at their line.
pub fn read_input(path: &Path) -> Result<String> {
    crate::session::read_text(path).map_err(|e| match e {
        crate::session::SessionError::Io { .. } => UsageError(e.to_string()).into(),
        other => other.into(),
    })
}
