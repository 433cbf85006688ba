//! Logging to the terminal and, once a session is open, to its `gonio.log` too.

use std::fs::File;
use std::io::{self, Write};
use std::path::Path;
use std::sync::Mutex;

use tracing_subscriber::fmt::MakeWriter;

static SESSION_LOG: Mutex<Option<File>> = Mutex::new(None);

/// Also write log lines to `path` (appending) from now on.
pub fn to_file(path: &Path) -> io::Result<()> {
    let f = std::fs::OpenOptions::new().create(true).append(true).open(path)?;
    if let Ok(mut slot) = SESSION_LOG.lock() {
        *slot = Some(f);
    }
    Ok(())
}

/// A `tracing` writer that copies every line to stderr and to the session log.
#[derive(Debug, Clone, Copy, Default)]
pub struct Logs;

/// One log record being written.
pub struct LogWriter;

impl Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if let Ok(mut slot) = SESSION_LOG.lock()
            && let Some(f) = slot.as_mut()
        {
            // A failing session log must not stop the sweep: the terminal still has the line.
            let _ = f.write_all(buf);
        }
        io::stderr().write_all(buf)?;
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        io::stderr().flush()
    }
}

impl<'a> MakeWriter<'a> for Logs {
    type Writer = LogWriter;

    fn make_writer(&'a self) -> Self::Writer {
        LogWriter
    }
}
