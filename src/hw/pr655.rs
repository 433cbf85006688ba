//! Driver for a Photo Research PR-655/670 spectroradiometer in remote mode.
//!
//! The wire (docs/hardware.md §3, grammar in `protocol::pr655`):
//!
//! - **Pacing.** The instrument's USB interface loses characters that come
//!   faster than about one per 10 ms, so every byte goes out on its own,
//!   [`CHAR_GAP`] after the previous one (tokio time).
//! - **Time-outs.** A query's reply comes at once: [`QUERY_TIMEOUT`] per line.
//!   `M5` answers only after the adaptive exposure, which the instrument
//!   chooses: up to 30 s of light and as long again of dark, so its first line
//!   is given [`MEASURE_TIMEOUT`]; a short time-out there would abandon a dim
//!   point the instrument is still measuring.
//! - **Confirmation.** Nothing on this wire is checksummed, and a flipped bit
//!   in a digit is still a digit, so a reply is accepted only when two
//!   consecutive reads agree: a query is asked again, and a spectrum is read
//!   again with `D5` (which re-sends the last measurement without measuring).
//! - **Lost replies and resets.** After a silent command the driver sends
//!   `PHOTO`: an instrument that reset (and dropped out of remote mode)
//!   answers `REMOTE MODE`; one still in remote mode takes the letters as a
//!   command line, which a CR ends and `-1000` answers. After a reset the
//!   command is sent again; otherwise the reply is read again (`D5` for a
//!   spectrum, which is the measurement that was taken, not a new one).
//! - **Codes.** Weak light, an illegal command, too many fields and an invalid
//!   data request are [`DeviceError::Rejected`]; a light source that is not
//!   constant or cannot be synchronised to is a [`DeviceError::Fault`]; an
//!   overload still comes with its (clipped) spectrum, returned with
//!   `saturated = 1`.
//! - **The spectrum** (101 points, 380–780 nm in 4 nm steps, as `D120` says) is
//!   linearly interpolated to the session grid: the instrument's bandwidth
//!   (8 nm) is twice its step, so the samples are already smooth at that scale
//!   and interpolation adds no bias an average would not.
//!
//! The instrument subtracts its own dark: [`Detector::self_darkening`] is true.

use std::io;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::time::Instant;

use super::{DetectorSpectrum, DeviceError, GRID_POINTS, SpectrumUnit, grid_nm};
use crate::protocol::pr655::{
    self as wire, Code, ENTER_REMOTE, REMOTE_ACK, SpectralRange, code_carries_spectrum, encode_command, parse_reply,
};
use crate::transport::Transport;

/// Time between two characters written.
pub const CHAR_GAP: Duration = Duration::from_millis(10);
/// Time allowed for each line of a reply, and for the first line of a query's.
pub const QUERY_TIMEOUT: Duration = Duration::from_secs(2);
/// Time allowed for the first line of a measurement's reply: the longest
/// exposure (30 s), its dark (30 s) and the instrument's overhead, with margin.
pub const MEASURE_TIMEOUT: Duration = Duration::from_secs(90);
/// Silence during a measurement after which the driver asks whether it is over.
pub const PROBE_EVERY: Duration = Duration::from_secs(5);
/// An illegal command: answered `-1000` by an idle instrument, ignored by a measuring one.
const PROBE: &[u8] = b"X\r";
/// Silence that ends a reply being discarded.
pub const QUIET: Duration = Duration::from_millis(200);
/// Reads of one command before giving up.
pub const MAX_READS: u32 = 8;

/// What went wrong on the wire so far, for logs and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Pr655Stats {
    /// Commands that got no reply.
    pub lost: u32,
    /// Replies not of the documented form, or that a second read contradicted.
    pub garbled: u32,
    /// Times the instrument was found out of remote mode.
    pub resets: u32,
    /// Measurements found over, by a probe, after their reply was lost.
    pub probes_answered: u32,
}

/// One read of a reply.
enum Got {
    Lines(Vec<String>),
    Silent,
    Garbled(String),
}

/// A PR-655/670 on `T`.
pub struct Pr655<T> {
    io: T,
    name: String,
    rx: Vec<u8>,
    next_char: Option<Instant>,
    range: Option<SpectralRange>,
    measured_ms: Option<f64>,
    /// How long the last `M0` took, for the spectrum `D5` fetches.
    exposed_ms: Option<f64>,
    stats: Pr655Stats,
}

impl<T: Transport> Pr655<T> {
    /// A driver for the instrument the profile calls `name`, on `io`; nothing is sent yet.
    pub fn new(io: T, name: impl Into<String>) -> Self {
        Pr655 {
            io,
            name: name.into(),
            rx: Vec::new(),
            next_char: None,
            range: None,
            measured_ms: None,
            exposed_ms: None,
            stats: Pr655Stats::default(),
        }
    }

    /// What went wrong on the wire so far.
    pub fn stats(&self) -> Pr655Stats {
        self.stats
    }

    /// The instrument's spectral range, once connected.
    pub fn range(&self) -> Option<SpectralRange> {
        self.range
    }

    fn io_err(&self, command: &str, source: io::Error) -> DeviceError {
        DeviceError::Io {
            device: self.name.clone(),
            command: command.into(),
            source,
        }
    }

    fn malformed(&self, command: &str, reply: &str, why: impl ToString) -> DeviceError {
        DeviceError::Malformed {
            device: self.name.clone(),
            command: command.into(),
            reply: reply.into(),
            why: why.to_string(),
        }
    }

    /// Enters remote mode and reads the spectral range (done by the first command otherwise).
    pub async fn connect(&mut self) -> Result<(), DeviceError> {
        if !self.resync().await? {
            tracing::debug!(device = %self.name, "already in remote mode");
        }
        let lines = self.confirmed(wire::RANGE, wire::RANGE).await?;
        let range = wire::parse_range(&lines[0]).map_err(|e| self.malformed(wire::RANGE, &lines[0], e))?;
        self.range = Some(range);
        Ok(())
    }

    /// Leaves remote mode (`Q`); the instrument answers nothing.
    pub async fn leave_remote(&mut self) -> Result<(), DeviceError> {
        self.write_paced(wire::LEAVE_REMOTE, &encode_command(wire::LEAVE_REMOTE))
            .await?;
        self.range = None;
        Ok(())
    }

    async fn ensure_connected(&mut self) -> Result<SpectralRange, DeviceError> {
        if self.range.is_none() {
            self.connect().await?;
        }
        self.range
            .ok_or_else(|| self.malformed(wire::RANGE, "", "no spectral range"))
    }

    async fn write_paced(&mut self, command: &str, bytes: &[u8]) -> Result<(), DeviceError> {
        for b in bytes {
            if let Some(t) = self.next_char {
                tokio::time::sleep_until(t).await;
            }
            let r = async {
                self.io.write_all(std::slice::from_ref(b)).await?;
                self.io.flush().await
            }
            .await;
            r.map_err(|e| self.io_err(command, e))?;
            self.next_char = Some(Instant::now() + CHAR_GAP);
        }
        Ok(())
    }

    /// The next line (CR LF stripped), or `None` after `limit` without one.
    async fn read_line(&mut self, command: &str, limit: Duration) -> Result<Option<String>, DeviceError> {
        let deadline = Instant::now() + limit;
        loop {
            if let Some(pos) = self.rx.iter().position(|b| *b == b'\n') {
                let mut line: Vec<u8> = self.rx.drain(..=pos).collect();
                line.pop();
                if line.last() == Some(&b'\r') {
                    line.pop();
                }
                return Ok(Some(String::from_utf8_lossy(&line).into_owned()));
            }
            let mut buf = [0u8; 1024];
            match tokio::time::timeout_at(deadline, self.io.read(&mut buf)).await {
                Err(_) => return Ok(None),
                Ok(Ok(0)) => return Err(self.io_err(command, io::ErrorKind::UnexpectedEof.into())),
                Ok(Ok(n)) => self.rx.extend_from_slice(&buf[..n]),
                Ok(Err(e)) => return Err(self.io_err(command, e)),
            }
        }
    }

    /// Discards input until the line has been quiet for [`QUIET`] (the rest of a spoilt reply).
    async fn drain_quiet(&mut self, command: &str) -> Result<(), DeviceError> {
        self.rx.clear();
        let mut buf = [0u8; 1024];
        loop {
            match tokio::time::timeout(QUIET, self.io.read(&mut buf)).await {
                Err(_) => return Ok(()),
                Ok(Ok(0)) => return Err(self.io_err(command, io::ErrorKind::UnexpectedEof.into())),
                Ok(Ok(_)) => {}
                Ok(Err(e)) => return Err(self.io_err(command, e)),
            }
        }
    }

    /// Discards input that is already waiting (a reply from before a time-out).
    async fn discard_waiting(&mut self, command: &str) -> Result<(), DeviceError> {
        self.rx.clear();
        let mut buf = [0u8; 1024];
        loop {
            match tokio::time::timeout(Duration::ZERO, self.io.read(&mut buf)).await {
                Err(_) => return Ok(()),
                Ok(Ok(0)) => return Err(self.io_err(command, io::ErrorKind::UnexpectedEof.into())),
                Ok(Ok(_)) => {}
                Ok(Err(e)) => return Err(self.io_err(command, e)),
            }
        }
    }

    /// Sends `PHOTO` until the instrument is known to be in remote mode;
    /// true if it was not (it had reset, or was never in it).
    async fn resync(&mut self) -> Result<bool, DeviceError> {
        let cmd = "PHOTO";
        self.drain_quiet(cmd).await?;
        for _ in 0..3 {
            self.write_paced(cmd, ENTER_REMOTE).await?;
            if let Some(line) = self.read_line(cmd, QUERY_TIMEOUT).await? {
                // In remote mode `PHOTO` without CR answers nothing, so any
                // answer is the acknowledgement, however garbled.
                if line != REMOTE_ACK {
                    tracing::warn!(device = %self.name, ?line, "garbled remote-mode acknowledgement");
                }
                return Ok(true);
            }
            // Still in remote mode: the letters wait for a CR, and are illegal.
            self.write_paced(cmd, b"\r").await?;
            if self.read_line(cmd, QUERY_TIMEOUT).await?.is_some() {
                return Ok(false);
            }
        }
        Err(DeviceError::Timeout {
            device: self.name.clone(),
            command: cmd.into(),
            per_attempt: QUERY_TIMEOUT,
            attempts: 3,
        })
    }

    /// The first line of a measurement's reply, waiting up to [`MEASURE_TIMEOUT`]
    /// from `sent`; `None` if the measurement is over and its reply was lost.
    ///
    /// Every [`PROBE_EVERY`] without a reply it sends an illegal command: the
    /// instrument ignores input while it measures, and answers `-1000` once it
    /// is done, so a lost reply costs seconds rather than the longest exposure.
    async fn await_measurement(&mut self, cmd: &str, sent: Instant) -> Result<Option<String>, DeviceError> {
        let deadline = sent + MEASURE_TIMEOUT;
        loop {
            let window = PROBE_EVERY.min(deadline.saturating_duration_since(Instant::now()));
            if let Some(line) = self.read_line(cmd, window).await? {
                return Ok(Some(line));
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
            self.write_paced(cmd, PROBE).await?;
            if let Some(line) = self.read_line(cmd, QUERY_TIMEOUT).await? {
                if parse_reply(&line).map(|r| r.code).ok() == Some(Code::IllegalCommand) {
                    // Done, and its reply lost: the caller reads the spectrum with `D5`.
                    self.stats.probes_answered += 1;
                    return Ok(None);
                }
                // The measurement's own reply, finished as the probe went out.
                return Ok(Some(line));
            }
        }
    }

    /// One read of the reply to `cmd`.
    async fn attempt(&mut self, cmd: &str) -> Result<Got, DeviceError> {
        self.discard_waiting(cmd).await?;
        self.write_paced(cmd, &encode_command(cmd)).await?;
        let measuring = cmd.starts_with('M');
        let sent = Instant::now();
        let first = if measuring {
            self.await_measurement(cmd, sent).await?
        } else {
            self.read_line(cmd, QUERY_TIMEOUT).await?
        };
        let Some(first) = first else {
            return Ok(Got::Silent);
        };
        if measuring {
            self.measured_ms = Some(sent.elapsed().as_secs_f64() * 1e3);
        }
        let code = match parse_reply(&first) {
            Ok(r) if !matches!(r.code, Code::Other(_)) => r.code,
            _ => {
                self.drain_quiet(cmd).await?;
                return Ok(Got::Garbled(first));
            }
        };
        let mut lines = vec![first];
        if matches!(cmd, wire::MEASURE_SPECTRUM | wire::SPECTRUM) && code_carries_spectrum(code) {
            let points = self.range.map_or(0, |r| r.points);
            for _ in 0..points {
                match self.read_line(cmd, QUERY_TIMEOUT).await? {
                    Some(l) => lines.push(l),
                    None => return Ok(Got::Garbled(lines.join("\n"))),
                }
            }
        }
        Ok(Got::Lines(lines))
    }

    /// The reply to `cmd`, read until two consecutive reads agree; reads after
    /// the first the instrument carried out use `reread`.
    async fn confirmed(&mut self, cmd: &str, reread: &str) -> Result<Vec<String>, DeviceError> {
        let mut prev: Option<Vec<String>> = None;
        let mut taken = false;
        let mut last = String::new();
        let mut silent = 0;
        for _ in 0..MAX_READS {
            let send = if taken { reread } else { cmd };
            match self.attempt(send).await? {
                Got::Lines(lines) => {
                    let code = parse_reply(&lines[0]).map(|r| r.code).ok();
                    last = lines[0].clone();
                    if code == Some(Code::IllegalCommand) {
                        // The command did not get through whole: send it again.
                        prev = None;
                        taken = false;
                        continue;
                    }
                    if taken && send != cmd && code == Some(Code::InvalidDataRequest) {
                        // The instrument forgot the measurement (an unseen reset): measure again.
                        self.stats.resets += 1;
                        prev = None;
                        taken = false;
                        continue;
                    }
                    if prev.as_ref() == Some(&lines) {
                        return Ok(lines);
                    }
                    if prev.is_some() {
                        self.stats.garbled += 1;
                    }
                    prev = Some(lines);
                    taken = true;
                }
                Got::Garbled(text) => {
                    self.stats.garbled += 1;
                    last = text;
                    taken = true;
                }
                Got::Silent => {
                    self.stats.lost += 1;
                    silent += 1;
                    if self.resync().await? {
                        tracing::warn!(device = %self.name, command = send, "the instrument had left remote mode (reset)");
                        self.stats.resets += 1;
                        taken = false;
                        if cmd != reread {
                            // A reset forgets the measurement: measure again.
                            // A query's earlier reply still stands.
                            prev = None;
                        }
                    } else {
                        taken = true;
                    }
                }
            }
        }
        if prev.is_none() && silent == MAX_READS {
            return Err(DeviceError::Timeout {
                device: self.name.clone(),
                command: cmd.into(),
                per_attempt: if cmd.starts_with('M') {
                    MEASURE_TIMEOUT
                } else {
                    QUERY_TIMEOUT
                },
                attempts: MAX_READS,
            });
        }
        if last.starts_with(&Code::IllegalCommand.encode()) {
            return Err(self.rejected(cmd, Code::IllegalCommand));
        }
        Err(self.malformed(
            cmd,
            &last,
            format!("no two consecutive replies agreed in {MAX_READS} reads"),
        ))
    }

    fn rejected(&self, command: &str, code: Code) -> DeviceError {
        DeviceError::Rejected {
            device: self.name.clone(),
            command: command.into(),
            reason: code.to_string(),
        }
    }

    /// The error for a reply code other than OK.
    fn code_error(&self, command: &str, line: &str, code: Code) -> DeviceError {
        match code {
            Code::LightNotConstant | Code::CannotSync | Code::Overload => DeviceError::Fault {
                device: self.name.clone(),
                command: command.into(),
                fault: code.to_string(),
            },
            Code::Other(_) => self.malformed(command, line, "undocumented code"),
            _ => self.rejected(command, code),
        }
    }

    /// How long the measurement sent at `started` took: until its reply, or,
    /// when that reply was lost, until now.
    fn measurement_ms(&self, started: Instant) -> f64 {
        self.measured_ms
            .unwrap_or_else(|| started.elapsed().as_secs_f64() * 1e3)
    }

    /// The spectrum of a measurement's reply `lines` to `cmd`, on the session
    /// grid, its exposure having taken `ms`.
    fn spectrum(
        &self,
        cmd: &str,
        lines: &[String],
        range: &SpectralRange,
        ms: f64,
    ) -> Result<DetectorSpectrum, DeviceError> {
        let code = parse_reply(&lines[0])
            .map_err(|e| self.malformed(cmd, &lines[0], e))?
            .code;
        if !code_carries_spectrum(code) {
            return Err(self.code_error(cmd, &lines[0], code));
        }
        let s = wire::parse_spectrum(lines, range).map_err(|e| self.malformed(cmd, &lines[0], e))?;
        let mut values = Vec::with_capacity(GRID_POINTS);
        for i in 0..GRID_POINTS {
            let v = interpolate(range, &s.values, grid_nm(i)).ok_or_else(|| {
                self.malformed(
                    cmd,
                    &lines[0],
                    format!(
                        "the instrument's range {}–{} nm does not cover {} nm",
                        range.start_nm,
                        range.end_nm,
                        grid_nm(i)
                    ),
                )
            })?;
            values.push(v);
        }
        Ok(DetectorSpectrum {
            values,
            unit: SpectrumUnit::Radiance,
            int_ms: ms,
            saturated: u32::from(s.header.code == Code::Overload),
            temp_c: None,
        })
    }

    async fn text_query(&mut self, cmd: &str) -> Result<String, DeviceError> {
        self.ensure_connected().await?;
        let lines = self.confirmed(cmd, cmd).await?;
        match wire::parse_text(if cmd == wire::SERIAL { "D110" } else { "D111" }, &lines[0]) {
            Ok(s) => Ok(s),
            Err(wire::DecodeError::NotOk(code)) => Err(self.code_error(cmd, &lines[0], code)),
            Err(e) => Err(self.malformed(cmd, &lines[0], e)),
        }
    }
}

/// `values` on the range's wavelengths, linearly interpolated at `nm`; `None` outside the range.
pub fn interpolate(range: &SpectralRange, values: &[f64], nm: f64) -> Option<f64> {
    let x = (nm - range.start_nm) / range.step_nm;
    let last = values.len().checked_sub(1)?;
    if x < -1e-9 || x > last as f64 + 1e-9 {
        return None;
    }
    let i = (x.floor().max(0.0) as usize).min(last.saturating_sub(1));
    let f = (x - i as f64).clamp(0.0, 1.0);
    let next = values.get(i + 1).copied().unwrap_or(values[i]);
    Some(values[i] * (1.0 - f) + next * f)
}

impl<T: Transport> super::Detector for Pr655<T> {
    async fn identify(&mut self) -> Result<String, DeviceError> {
        let model = self.text_query(wire::MODEL).await?;
        let serial = self.text_query(wire::SERIAL).await?;
        Ok(format!("{model} serial {serial}"))
    }

    async fn set_integration(&mut self, int_ms: f64) -> Result<(), DeviceError> {
        tracing::debug!(device = %self.name, int_ms, "the PR-655 chooses its own exposure");
        Ok(())
    }

    async fn measure(&mut self) -> Result<DetectorSpectrum, DeviceError> {
        let range = self.ensure_connected().await?;
        let cmd = wire::MEASURE_SPECTRUM;
        self.measured_ms = None;
        let started = Instant::now();
        let lines = self.confirmed(cmd, wire::SPECTRUM).await?;
        // The instrument does not report its exposure: this is the time from
        // `M5` to its reply (light, dark and overhead), or, when that reply was
        // lost, the time until it was read again.
        self.spectrum(cmd, &lines, &range, self.measurement_ms(started))
    }

    fn holds_spectrum(&self) -> bool {
        true
    }

    /// `M0`: the instrument measures and keeps the spectrum, answering its code alone.
    async fn expose(&mut self) -> Result<bool, DeviceError> {
        self.ensure_connected().await?;
        let cmd = wire::MEASURE;
        self.measured_ms = None;
        let started = Instant::now();
        for _ in 0..MAX_READS {
            let clean = match self.attempt(cmd).await? {
                Got::Lines(lines) => match parse_reply(&lines[0]).map(|r| r.code) {
                    // The command did not get through whole: send it again.
                    Ok(Code::IllegalCommand) => continue,
                    Ok(code) => code == Code::Ok,
                    Err(_) => false,
                },
                // Measured, but what it said is not known: `D5` will tell.
                Got::Garbled(_) => {
                    self.stats.garbled += 1;
                    false
                }
                Got::Silent => {
                    self.stats.lost += 1;
                    if self.resync().await? {
                        // It reset, forgetting the measurement if it took one: measure again.
                        tracing::warn!(device = %self.name, command = cmd, "the instrument had left remote mode (reset)");
                        self.stats.resets += 1;
                        continue;
                    }
                    false
                }
            };
            self.exposed_ms = Some(self.measurement_ms(started));
            return Ok(clean);
        }
        Err(self.rejected(cmd, Code::IllegalCommand))
    }

    /// `D5`, read until two reads agree; `None` if the instrument no longer has
    /// the measurement (`-2000`: it reset since `M0`).
    async fn fetch(&mut self) -> Result<Option<DetectorSpectrum>, DeviceError> {
        let range = self.ensure_connected().await?;
        let cmd = wire::SPECTRUM;
        let lines = self.confirmed(cmd, cmd).await?;
        if parse_reply(&lines[0]).map(|r| r.code).ok() == Some(Code::InvalidDataRequest) {
            self.stats.resets += 1;
            return Ok(None);
        }
        // The exposure's time is `M0`'s: light, dark and overhead.
        let ms = self.exposed_ms.take().unwrap_or(0.0);
        self.spectrum(cmd, &lines, &range, ms).map(Some)
    }

    fn self_darkening(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests;
