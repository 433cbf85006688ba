//! A scripted mock transport: the test declares the conversation as data.
//!
//! Each step is either bytes the host must write ([`Step::Expect`]) or bytes
//! the device sends ([`Step::Send`]). The device stays silent while the host's
//! turn is next, so a host waiting for a reply times out exactly as it would
//! against a silent instrument. A write that differs from the script fails the
//! write (and is remembered); a script left unconsumed fails
//! [`ScriptHandle::finish`], and panics on drop in tests that forget to call it.

use std::collections::VecDeque;
use std::io;
use std::pin::Pin;
use std::sync::{Arc, Mutex, MutexGuard};
use std::task::{Context, Poll, Waker};

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

use crate::protocol::transcript::{Direction, Entry, Transcript, escape};

/// One step of a scripted conversation.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Step {
    /// The host must write exactly these bytes.
    Expect(Vec<u8>),
    /// The device sends these bytes.
    Send(Vec<u8>),
}

#[derive(Debug, Default)]
struct State {
    steps: VecDeque<Step>,
    offset: usize,
    failures: Vec<String>,
    read_waker: Option<Waker>,
    finished: bool,
}

/// The transport end handed to the code under test.
#[derive(Debug)]
pub struct ScriptedTransport {
    state: Arc<Mutex<State>>,
    max_chunk: usize,
}

/// The test's handle on the script, to check it was followed.
#[derive(Debug, Clone)]
pub struct ScriptHandle {
    state: Arc<Mutex<State>>,
}

fn lock(state: &Mutex<State>) -> MutexGuard<'_, State> {
    state.lock().unwrap_or_else(|p| p.into_inner())
}

/// Builds a script step by step.
#[derive(Debug, Default)]
pub struct Script {
    steps: VecDeque<Step>,
    max_chunk: Option<usize>,
}

impl Script {
    /// An empty script.
    pub fn new() -> Self {
        Self::default()
    }

    /// The host must write `bytes` next.
    pub fn expect(mut self, bytes: impl AsRef<[u8]>) -> Self {
        self.steps.push_back(Step::Expect(bytes.as_ref().to_vec()));
        self
    }

    /// The device sends `bytes` next.
    pub fn send(mut self, bytes: impl AsRef<[u8]>) -> Self {
        self.steps.push_back(Step::Send(bytes.as_ref().to_vec()));
        self
    }

    /// Serve device bytes at most `n` at a time, to exercise reassembly.
    pub fn chunked(mut self, n: usize) -> Self {
        self.max_chunk = Some(n.max(1));
        self
    }

    /// The conversation of a recorded transcript.
    pub fn from_transcript(t: &Transcript) -> Self {
        t.entries
            .iter()
            .fold(Script::new(), |s, Entry { dir, bytes, .. }| match dir {
                Direction::ToDevice => s.expect(bytes),
                Direction::ToHost => s.send(bytes),
            })
    }

    /// The transport and its handle.
    pub fn build(self) -> (ScriptedTransport, ScriptHandle) {
        let state = Arc::new(Mutex::new(State {
            steps: self.steps,
            ..State::default()
        }));
        (
            ScriptedTransport {
                state: state.clone(),
                max_chunk: self.max_chunk.unwrap_or(usize::MAX),
            },
            ScriptHandle { state },
        )
    }
}

impl ScriptHandle {
    /// Ok if every step was consumed and no write went astray.
    pub fn finish(&self) -> Result<(), String> {
        let mut s = lock(&self.state);
        s.finished = true;
        if !s.failures.is_empty() {
            return Err(s.failures.join("; "));
        }
        if let Some(step) = s.steps.front() {
            let left = s.steps.len();
            return Err(match step {
                Step::Expect(b) => {
                    format!("{left} steps left; the host never wrote {:?}", escape(b))
                }
                Step::Send(b) => format!("{left} steps left; the host never read {:?}", escape(b)),
            });
        }
        Ok(())
    }
}

impl Drop for ScriptHandle {
    fn drop(&mut self) {
        let s = lock(&self.state);
        let unchecked = !s.finished && (!s.steps.is_empty() || !s.failures.is_empty());
        drop(s);
        // Only the last handle may judge, and never while already unwinding.
        if unchecked && Arc::strong_count(&self.state) == 1 && !std::thread::panicking() {
            panic!("scripted transport dropped unfinished: {:?}", self.finish());
        }
    }
}

impl AsyncRead for ScriptedTransport {
    fn poll_read(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        let max = self.max_chunk;
        let mut s = lock(&self.state);
        let offset = s.offset;
        match s.steps.front() {
            Some(Step::Send(bytes)) => {
                let n = (bytes.len() - offset).min(buf.remaining()).min(max);
                buf.put_slice(&bytes[offset..offset + n]);
                if offset + n == bytes.len() {
                    s.steps.pop_front();
                    s.offset = 0;
                } else {
                    s.offset += n;
                }
                Poll::Ready(Ok(()))
            }
            _ => {
                s.read_waker = Some(cx.waker().clone());
                Poll::Pending
            }
        }
    }
}

impl AsyncWrite for ScriptedTransport {
    fn poll_write(self: Pin<&mut Self>, _cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        let mut s = lock(&self.state);
        let offset = s.offset;
        let failure = match s.steps.front() {
            Some(Step::Expect(want)) => {
                let rest = &want[offset..];
                let n = rest.len().min(buf.len());
                if buf[..n] == rest[..n] && n == buf.len() {
                    if offset + n == want.len() {
                        s.steps.pop_front();
                        s.offset = 0;
                        if let Some(w) = s.read_waker.take() {
                            w.wake();
                        }
                    } else {
                        s.offset += n;
                    }
                    return Poll::Ready(Ok(buf.len()));
                }
                format!("host wrote {:?}, script expected {:?}", escape(buf), escape(rest))
            }
            Some(Step::Send(pending)) => format!(
                "host wrote {:?} while the device still had {:?} to send",
                escape(buf),
                escape(&pending[offset..])
            ),
            None => format!("host wrote {:?} after the end of the script", escape(buf)),
        };
        s.failures.push(failure.clone());
        Poll::Ready(Err(io::Error::other(failure)))
    }

    fn poll_flush(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }

    fn poll_shutdown(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};

    #[tokio::test]
    async fn script_followed_to_the_end_finishes_clean() {
        let (mut t, h) = Script::new().expect("ping\n").send("pong\r\n").chunked(2).build();
        t.write_all(b"ping\n").await.unwrap();
        let mut got: Vec<u8> = Vec::new();
        while got.len() < 6 {
            let mut b = [0u8; 16];
            let n = t.read(&mut b).await.unwrap();
            assert!(n <= 2);
            got.extend(&b[..n]);
        }
        assert_eq!(got, b"pong\r\n");
        h.finish().unwrap();
    }

    #[tokio::test]
    async fn unexpected_write_fails_and_is_reported() {
        let (mut t, h) = Script::new().expect("ping\n").build();
        assert!(t.write_all(b"pang\n").await.is_err());
        let e = h.finish().unwrap_err();
        assert!(e.contains("pang"), "{e}");
    }

    #[tokio::test(start_paused = true)]
    async fn device_is_silent_while_the_host_owes_a_write() {
        let (mut t, h) = Script::new().expect("x").build();
        let mut b = [0u8; 4];
        let r = tokio::time::timeout(std::time::Duration::from_secs(1), t.read(&mut b)).await;
        assert!(r.is_err());
        let e = h.finish().unwrap_err();
        assert!(e.contains("never wrote"), "{e}");
    }
}
