//! Line framing over any byte stream: split reads, CR, over-long lines, resynchronisation.
//!
//! [`Framer`] is the pure state machine (bytes in, frames out) so it can be
//! property-tested; [`FramedIo`] drives it over an `AsyncRead + AsyncWrite`.
//! A line starts at one of the direction's start characters and ends at CR or
//! LF; a start character inside a line begins a new line (the torn one is
//! reported as noise), which is how a reader resynchronises after garbage.

use std::collections::VecDeque;
use std::io;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

use super::message::MAX_LINE;

/// Start characters of lines a device sends.
pub const DEVICE_STARTS: &[u8] = b"@#!";
/// Start character of lines a host sends.
pub const HOST_STARTS: &[u8] = b"/";

/// Why some bytes were not part of any line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoiseKind {
    /// Bytes outside any line (before a start character).
    Stray,
    /// A line cut short by the start of another.
    Torn,
    /// A line longer than [`MAX_LINE`]; discarded up to its end.
    TooLong,
    /// A complete line that is not ASCII text.
    NotText,
}

/// In words, for messages: `stray`, `torn`, `over-long`, `non-text`.
impl std::fmt::Display for NoiseKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            NoiseKind::Stray => "stray",
            NoiseKind::Torn => "torn",
            NoiseKind::TooLong => "over-long",
            NoiseKind::NotText => "non-text",
        })
    }
}

/// One unit of framed input.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Frame {
    /// A complete line, start character included, terminator removed.
    Line(String),
    /// Bytes that could not be part of a line.
    Noise {
        /// What went wrong.
        kind: NoiseKind,
        /// The discarded bytes (truncated to [`MAX_LINE`] for reporting).
        bytes: Vec<u8>,
    },
}

/// Bytes-to-lines state machine.
#[derive(Debug, Clone)]
pub struct Framer {
    starts: &'static [u8],
    line: Option<Vec<u8>>,
    stray: Vec<u8>,
    skipping: bool,
}

impl Framer {
    /// A framer for lines beginning with one of `starts`.
    pub fn new(starts: &'static [u8]) -> Self {
        Framer {
            starts,
            line: None,
            stray: Vec::new(),
            skipping: false,
        }
    }

    fn flush_stray(&mut self, out: &mut Vec<Frame>) {
        if !self.stray.is_empty() {
            let mut bytes = std::mem::take(&mut self.stray);
            bytes.truncate(MAX_LINE);
            out.push(Frame::Noise {
                kind: NoiseKind::Stray,
                bytes,
            });
        }
    }

    /// Feeds bytes; returns the frames they complete.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Frame> {
        let mut out = Vec::new();
        for &b in bytes {
            if self.starts.contains(&b) {
                self.flush_stray(&mut out);
                if let Some(torn) = self.line.take() {
                    out.push(Frame::Noise {
                        kind: NoiseKind::Torn,
                        bytes: torn,
                    });
                }
                self.skipping = false;
                self.line = Some(vec![b]);
            } else if b == b'\r' || b == b'\n' {
                self.flush_stray(&mut out);
                self.skipping = false;
                if let Some(line) = self.line.take() {
                    match String::from_utf8(line) {
                        Ok(text) if text.is_ascii() => out.push(Frame::Line(text)),
                        Ok(text) => out.push(Frame::Noise {
                            kind: NoiseKind::NotText,
                            bytes: text.into_bytes(),
                        }),
                        Err(e) => out.push(Frame::Noise {
                            kind: NoiseKind::NotText,
                            bytes: e.into_bytes(),
                        }),
                    }
                }
            } else if self.skipping {
                continue;
            } else if let Some(line) = self.line.as_mut() {
                line.push(b);
                if line.len() > MAX_LINE {
                    let mut bytes = self.line.take().unwrap_or_default();
                    bytes.truncate(MAX_LINE);
                    out.push(Frame::Noise {
                        kind: NoiseKind::TooLong,
                        bytes,
                    });
                    self.skipping = true;
                }
            } else {
                self.stray.push(b);
                if self.stray.len() >= MAX_LINE {
                    self.flush_stray(&mut out);
                }
            }
        }
        out
    }

    /// True when a line has started but not ended.
    pub fn in_line(&self) -> bool {
        self.line.is_some()
    }
}

/// A byte stream with line framing on its read side.
#[derive(Debug)]
pub struct FramedIo<T> {
    io: T,
    framer: Framer,
    ready: VecDeque<Frame>,
}

impl<T: AsyncRead + AsyncWrite + Unpin> FramedIo<T> {
    /// Frames `io`'s input as lines starting with one of `starts`.
    pub fn new(io: T, starts: &'static [u8]) -> Self {
        FramedIo {
            io,
            framer: Framer::new(starts),
            ready: VecDeque::new(),
        }
    }

    /// The next frame; `Ok(None)` at end of stream. Cancel-safe: no input is
    /// lost if the future is dropped before it completes.
    pub async fn read_frame(&mut self) -> io::Result<Option<Frame>> {
        loop {
            if let Some(f) = self.ready.pop_front() {
                return Ok(Some(f));
            }
            let mut chunk = [0u8; 256];
            let n = self.io.read(&mut chunk).await?;
            if n == 0 {
                return Ok(None);
            }
            self.ready.extend(self.framer.push(&chunk[..n]));
        }
    }

    /// Writes `bytes` and flushes.
    pub async fn write_all(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.io.write_all(bytes).await?;
        self.io.flush().await
    }

    /// The underlying stream.
    pub fn get_mut(&mut self) -> &mut T {
        &mut self.io
    }

    /// Gives the stream back.
    pub fn into_inner(self) -> T {
        self.io
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(frames: &[Frame]) -> Vec<&str> {
        frames
            .iter()
            .filter_map(|f| match f {
                Frame::Line(l) => Some(l.as_str()),
                Frame::Noise { .. } => None,
            })
            .collect()
    }

    #[test]
    fn decoder_reassembles_a_reply_split_across_reads() {
        let mut f = Framer::new(DEVICE_STARTS);
        assert!(f.push(b"@01 0 OK ID").is_empty());
        assert!(f.in_line());
        let out = f.push(b"LE -- 0:AB\r\n");
        assert_eq!(lines(&out), ["@01 0 OK IDLE -- 0:AB"]);
    }

    #[test]
    fn decoder_strips_cr_and_accepts_bare_cr_or_lf() {
        let mut f = Framer::new(HOST_STARTS);
        let out = f.push(b"/01 0 get id\r/01 0 get pos\n/02 get temp\r\n");
        assert_eq!(lines(&out), ["/01 0 get id", "/01 0 get pos", "/02 get temp"]);
    }

    #[test]
    fn decoder_resynchronises_on_a_start_character_after_garbage() {
        let mut f = Framer::new(DEVICE_STARTS);
        let out = f.push(b"\x00zz@01 0 05 OK I!01 0 IDLE -- 0\r\n");
        assert_eq!(
            out,
            vec![
                Frame::Noise {
                    kind: NoiseKind::Stray,
                    bytes: b"\x00zz".to_vec()
                },
                Frame::Noise {
                    kind: NoiseKind::Torn,
                    bytes: b"@01 0 05 OK I".to_vec()
                },
                Frame::Line("!01 0 IDLE -- 0".into()),
            ]
        );
    }

    #[test]
    fn decoder_refuses_an_over_long_line_and_recovers_after_it() {
        let mut f = Framer::new(DEVICE_STARTS);
        let mut long = b"@".to_vec();
        long.extend(std::iter::repeat_n(b'x', 200));
        long.extend(b"\r\n@01 0 OK IDLE -- 0\r\n");
        let out = f.push(&long);
        assert!(matches!(
            out[0],
            Frame::Noise {
                kind: NoiseKind::TooLong,
                ..
            }
        ));
        assert_eq!(lines(&out), ["@01 0 OK IDLE -- 0"]);
    }

    #[tokio::test]
    async fn framed_io_reads_lines_from_a_stream_in_pieces() {
        let (mut a, b) = tokio::io::duplex(8);
        let mut framed = FramedIo::new(b, DEVICE_STARTS);
        let writer = tokio::spawn(async move {
            for piece in [&b"@01 0 OK "[..], b"IDLE -- 0\r", b"\n#01 0 hello\r\n"] {
                a.write_all(piece).await.unwrap();
            }
        });
        let mut got = Vec::new();
        while let Some(Frame::Line(l)) = framed.read_frame().await.unwrap() {
            got.push(l);
            if got.len() == 2 {
                break;
            }
        }
        writer.await.unwrap();
        assert_eq!(got, ["@01 0 OK IDLE -- 0", "#01 0 hello"]);
    }
}
