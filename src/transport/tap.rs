//! A transport wrapper that hands every byte in and out to a [`Recorder`].
//!
//! Wrapping the transport (rather than hooking the driver) guarantees nothing
//! escapes the record: flushed stale input, retries and noise all pass here.

use std::io;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::time::Instant;

use crate::protocol::transcript::{Direction, Entry};

/// Receives every chunk of bytes crossing a tapped transport.
pub trait Recorder: Send {
    /// `bytes` crossed in direction `dir` just now.
    fn record(&mut self, dir: Direction, bytes: &[u8]);
}

/// A transport whose traffic is copied to a recorder.
pub struct Tap<T, R> {
    inner: T,
    recorder: R,
}

impl<T, R: Recorder> Tap<T, R> {
    /// Wraps `inner`, recording into `recorder`.
    pub fn new(inner: T, recorder: R) -> Self {
        Tap { inner, recorder }
    }

    /// Unwraps.
    pub fn into_parts(self) -> (T, R) {
        (self.inner, self.recorder)
    }
}

/// Splits `bytes` after each `\n`, so each recorded entry is at most one line.
fn lines_of(bytes: &[u8]) -> impl Iterator<Item = &[u8]> {
    bytes.split_inclusive(|b| *b == b'\n')
}

impl<T: AsyncRead + Unpin, R: Recorder + Unpin> AsyncRead for Tap<T, R> {
    fn poll_read(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let before = buf.filled().len();
        let r = Pin::new(&mut this.inner).poll_read(cx, buf);
        if let Poll::Ready(Ok(())) = r {
            for chunk in lines_of(&buf.filled()[before..]) {
                this.recorder.record(Direction::ToHost, chunk);
            }
        }
        r
    }
}

impl<T: AsyncWrite + Unpin, R: Recorder + Unpin> AsyncWrite for Tap<T, R> {
    fn poll_write(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        let r = Pin::new(&mut this.inner).poll_write(cx, buf);
        if let Poll::Ready(Ok(n)) = r {
            for chunk in lines_of(&buf[..n]) {
                this.recorder.record(Direction::ToDevice, chunk);
            }
        }
        r
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_shutdown(cx)
    }
}

/// A recorder that keeps timestamped entries in memory; clones share the record.
#[derive(Clone)]
pub struct MemoryRecorder {
    start: Instant,
    entries: Arc<Mutex<Vec<Entry>>>,
}

impl MemoryRecorder {
    /// Starts the clock at now (the tokio clock, so virtual under a paused runtime).
    pub fn new() -> Self {
        MemoryRecorder {
            start: Instant::now(),
            entries: Arc::default(),
        }
    }

    /// Everything recorded so far.
    pub fn entries(&self) -> Vec<Entry> {
        self.entries.lock().map(|e| e.clone()).unwrap_or_default()
    }
}

impl Default for MemoryRecorder {
    fn default() -> Self {
        Self::new()
    }
}

impl Recorder for MemoryRecorder {
    fn record(&mut self, dir: Direction, bytes: &[u8]) {
        let t = self.start.elapsed().as_secs_f64();
        if let Ok(mut e) = self.entries.lock() {
            e.push(Entry {
                wall: None,
                t,
                dir,
                bytes: bytes.to_vec(),
            });
        }
    }
}
