//! A simulated Ocean Insight STS-VIS spectrometer speaking OBP over serial.
//!
//! What it models (docs/hardware.md §4, framing in `protocol::obp`):
//!
//! - 1024 pixels, 14-bit: counts saturate at [`FULL_SCALE`] (16383).
//! - Pixel p is at λ = c0 + c1·p + c2·p² + c3·p³ nm with the EEPROM
//!   coefficients [`COEFFS`] (338–823 nm, an STS-VIS's span), read with
//!   "wavelength coefficient count" (4) and "wavelength coefficient i" (f32).
//! - "Set integration time" takes u32 µs in the immediate data, within
//!   [`MIN_INT_US`]–[`MAX_INT_US`] (the STS's 10 µs to 85 s); it answers only
//!   when an ACK is requested, as every setting does.
//! - Acquisition free-runs: frames follow one another, each integrating for
//!   the time set when it began. "Get raw spectrum now" returns the frame in
//!   progress when it ends, so the first spectrum after a change of
//!   integration time still belongs to the old one. Counts = offset + dark
//!   current·t + response(λ)·radiance(λ)·t plus shot and read noise, one
//!   normal draw per pixel from the bench's stream, as u16 little-endian.
//! - NACKs with error numbers: unknown message type (2), bad checksum (3),
//!   payload length mismatch (5), payload invalid (6: an integration time out
//!   of range, a trigger mode other than 0), information that does not exist
//!   (12: a coefficient index past the count), and whatever a malformed frame
//!   earns (`FrameError::error_number`). The STS has no TE cooler: its message
//!   is unknown here. Replies use the request's checksum type.
//!
//! Faults from [`DeviceFaults`]: a lost reply, a garbled one (one flipped bit,
//! which the MD5 catches), and a reset (answered with error 9, the
//! integration time back to [`DEFAULT_INT_US`]).
//!
//! Bookkeeping that keeps a recovering host's measurements equal to a clean
//! run's (not device behaviour): a request repeating the previous one's type
//! and `regarding` is the host's retry; after an injected fault this device's
//! frame timeline stands still
//! until the next fresh request, which counts from the end of the previous
//! exchange; and a retried spectrum whose reply was spoilt is answered at once
//! with that spectrum. A real STS would take a new one, which is as valid.

use std::collections::VecDeque;

use rand_distr::{Distribution, StandardNormal};

use super::{DeviceFaults, Fault, FaultDice, SharedBench, SimDevice, lock};
use crate::protocol::obp::{self, Deframer, ErrorNumber, Frame, flags, msg};

/// Pixels.
pub const PIXELS: usize = 1024;
/// Full scale of the 14-bit converter, counts.
pub const FULL_SCALE: u16 = 16383;
/// Wavelength polynomial, nm: c0 + c1·p + c2·p² + c3·p³.
pub const COEFFS: [f32; 4] = [338.0, 0.4866, -1.0e-5, -2.0e-9];
/// Integration time at power-up, µs.
pub const DEFAULT_INT_US: u32 = 100_000;
/// Shortest integration time, µs.
pub const MIN_INT_US: u32 = 10;
/// Longest integration time, µs.
pub const MAX_INT_US: u32 = 85_000_000;
/// Electronic offset, counts.
pub const OFFSET: f64 = 1000.0;
/// Dark current, counts/s.
pub const DARK_RATE: f64 = 50.0;
/// Peak response: counts/s per W·sr⁻¹·m⁻²·nm⁻¹ at [`PEAK_NM`].
pub const PEAK_RESPONSE: f64 = 5.0e5;
/// Wavelength of peak response, nm.
pub const PEAK_NM: f64 = 560.0;
/// Width of the response curve (Gaussian 1/e half-width), nm.
const RESPONSE_WIDTH_NM: f64 = 170.0;
/// Read noise, counts RMS.
const READ_NOISE: f64 = 3.0;
/// Photo-electrons per count.
const ELECTRONS_PER_COUNT: f64 = 2.0;
/// The serial number.
pub const SERIAL: &str = "S06183";
/// Within this of a frame's end, s, the frame counts as ended (the clock's µs rounding).
const EPS: f64 = 1e-6;

/// Wavelength of pixel `p`, nm, by the EEPROM polynomial.
pub fn pixel_nm(p: usize) -> f64 {
    let x = p as f64;
    COEFFS.iter().rev().fold(0.0, |acc, c| acc * x + f64::from(*c))
}

/// Response of the detector at `nm`: counts/s per W·sr⁻¹·m⁻²·nm⁻¹.
pub fn response(nm: f64) -> f64 {
    PEAK_RESPONSE * (-((nm - PEAK_NM) / RESPONSE_WIDTH_NM).powi(2)).exp()
}

struct Pending {
    due_local: f64,
    int_us: u32,
    request: Frame,
}

/// An STS on the rig's bench.
pub struct Sts {
    bench: SharedBench,
    dice: FaultDice,
    id: usize,
    int_us: u32,
    frame_start: f64,
    frame_int_us: u32,
    paused: f64,
    recovering_since: Option<f64>,
    exchange_end: f64,
    deframer: Deframer,
    prev_request: Option<(u32, u32)>,
    pending: Option<Pending>,
    spoilt: Option<Vec<u8>>,
    out: VecDeque<(f64, Vec<u8>)>,
    last_int_us: Option<u32>,
}

impl Sts {
    /// An STS, device number `id` of the rig, reading `bench`, with its own fault stream of `seed`.
    pub fn new(bench: SharedBench, faults: DeviceFaults, seed: u64, id: usize) -> Sts {
        Sts {
            bench,
            dice: FaultDice::new(faults, seed, id),
            id,
            int_us: DEFAULT_INT_US,
            frame_start: 0.0,
            frame_int_us: DEFAULT_INT_US,
            paused: 0.0,
            recovering_since: None,
            exchange_end: 0.0,
            deframer: Deframer::new(),
            prev_request: None,
            pending: None,
            spoilt: None,
            out: VecDeque::new(),
            last_int_us: None,
        }
    }

    /// The integration time set, µs.
    pub fn integration_us(&self) -> u32 {
        self.int_us
    }

    /// The integration time of the last spectrum sent, µs.
    pub fn last_spectrum_int_us(&self) -> Option<u32> {
        self.last_int_us
    }

    fn local(&self, now: f64) -> f64 {
        self.recovering_since.unwrap_or(now) - self.paused
    }

    /// Moves the frame in progress up to `local`: frames that ended are over,
    /// and each new one takes the integration time set when it begins.
    fn roll(&mut self, local: f64) {
        loop {
            let t = f64::from(self.frame_int_us) * 1e-6;
            if self.frame_start + t > local + EPS {
                return;
            }
            self.frame_start += t;
            if self.frame_int_us != self.int_us {
                self.frame_int_us = self.int_us;
            } else {
                let k = ((local + EPS - self.frame_start) / t).floor().max(0.0);
                self.frame_start += k * t;
            }
        }
    }

    fn start_recovering(&mut self, at: f64) {
        if self.recovering_since.is_none() {
            self.recovering_since = Some(at);
        }
    }

    fn emit(&mut self, at: f64, bytes: Vec<u8>, spectrum: bool) {
        self.exchange_end = self.exchange_end.max(at);
        match self.dice.on_reply() {
            Some(Fault::Lose) => {
                if spectrum {
                    self.spoilt = Some(bytes);
                }
                self.start_recovering(at);
            }
            Some(Fault::Garble) => {
                let mut bad = bytes.clone();
                self.dice.garble(&mut bad);
                if spectrum {
                    self.spoilt = Some(bytes);
                }
                self.start_recovering(at);
                self.out.push_back((at, bad));
            }
            None => {
                if spectrum {
                    self.spoilt = None;
                }
                self.out.push_back((at, bytes));
            }
        }
    }

    fn answer(request: &Frame, data: &[u8]) -> Frame {
        let mut f = Frame::new(request.message_type, data);
        f.flags = flags::RESPONSE;
        if request.has(flags::ACK_REQUESTED) {
            f.flags |= flags::ACK;
        }
        f.regarding = request.regarding;
        f.checksum = request.checksum;
        f
    }

    fn nack(&mut self, now: f64, message_type: u32, regarding: u32, checksum: obp::Checksum, e: ErrorNumber) {
        let mut f = Frame::new(message_type, &[]);
        f.flags = flags::RESPONSE | flags::NACK;
        f.error = e.number();
        f.regarding = regarding;
        f.checksum = checksum;
        self.emit(now, f.encode(), false);
    }

    fn frame_in(&mut self, now: f64, r: Frame) {
        let ids = (r.message_type, r.regarding);
        let retry = self.prev_request == Some(ids);
        self.prev_request = Some(ids);
        if !retry && let Some(from) = self.recovering_since.take() {
            let resume = self.exchange_end.max(from);
            self.paused += resume - from;
        }
        self.exchange_end = now;
        if self.dice.on_command() {
            // A reboot: settings back to their power-up values, frames start over.
            self.int_us = DEFAULT_INT_US;
            self.frame_int_us = DEFAULT_INT_US;
            self.frame_start = self.local(now);
            self.pending = None;
            self.spoilt = None;
            self.prev_request = None;
            self.nack(now, r.message_type, r.regarding, r.checksum, ErrorNumber::DeviceReset);
            return;
        }
        let data = r.data().to_vec();
        let need = |n: usize| data.len() == n;
        match r.message_type {
            msg::GET_SERIAL if need(0) => {
                let f = Self::answer(&r, SERIAL.as_bytes());
                self.emit(now, f.encode(), false);
            }
            msg::WL_COEFF_COUNT if need(0) => {
                let f = Self::answer(&r, &[COEFFS.len() as u8]);
                self.emit(now, f.encode(), false);
            }
            msg::WL_COEFF if need(1) => match COEFFS.get(data[0] as usize) {
                Some(c) => {
                    let f = Self::answer(&r, &c.to_le_bytes());
                    self.emit(now, f.encode(), false);
                }
                None => self.nack(
                    now,
                    r.message_type,
                    r.regarding,
                    r.checksum,
                    ErrorNumber::NoSuchInformation,
                ),
            },
            msg::SET_INTEGRATION if need(4) => {
                let us = u32::from_le_bytes([data[0], data[1], data[2], data[3]]);
                if !(MIN_INT_US..=MAX_INT_US).contains(&us) {
                    self.nack(
                        now,
                        r.message_type,
                        r.regarding,
                        r.checksum,
                        ErrorNumber::PayloadInvalid,
                    );
                    return;
                }
                let local = self.local(now);
                self.roll(local);
                self.int_us = us;
                if r.has(flags::ACK_REQUESTED) {
                    let f = Self::answer(&r, &[]);
                    self.emit(now, f.encode(), false);
                }
            }
            msg::SET_TRIGGER if need(1) => {
                if data[0] != 0 {
                    self.nack(
                        now,
                        r.message_type,
                        r.regarding,
                        r.checksum,
                        ErrorNumber::PayloadInvalid,
                    );
                } else if r.has(flags::ACK_REQUESTED) {
                    let f = Self::answer(&r, &[]);
                    self.emit(now, f.encode(), false);
                }
            }
            msg::GET_RAW_SPECTRUM if need(0) => {
                if retry && let Some(bytes) = self.spoilt.clone() {
                    self.emit(now, bytes, true);
                    return;
                }
                let local = self.local(now);
                self.roll(local);
                self.pending = Some(Pending {
                    due_local: self.frame_start + f64::from(self.frame_int_us) * 1e-6,
                    int_us: self.frame_int_us,
                    request: r,
                });
            }
            msg::GET_SERIAL
            | msg::WL_COEFF_COUNT
            | msg::WL_COEFF
            | msg::SET_INTEGRATION
            | msg::SET_TRIGGER
            | msg::GET_RAW_SPECTRUM => {
                self.nack(
                    now,
                    r.message_type,
                    r.regarding,
                    r.checksum,
                    ErrorNumber::PayloadLengthMismatch,
                );
            }
            t => self.nack(now, t, r.regarding, r.checksum, ErrorNumber::UnknownMessageType),
        }
    }

    fn deliver(&mut self, at: f64, p: Pending) {
        let mut b = lock(&self.bench);
        let t = f64::from(p.int_us) * 1e-6;
        // The frame's exposure is the activity: the wait for the frame to end
        // depends on when the host asked, which retries on other ports shift.
        b.set_busy(at - t, self.id, true);
        b.set_busy(at, self.id, false);
        let mut data = Vec::with_capacity(2 * PIXELS);
        let nms: Vec<f64> = (0..PIXELS).map(pixel_nm).collect();
        let radiance = b.radiance_at(&nms);
        for (&nm, &l) in nms.iter().zip(&radiance) {
            let signal = response(nm) * l * t;
            let dark = DARK_RATE * t;
            let sigma = ((signal + dark) / ELECTRONS_PER_COUNT + READ_NOISE * READ_NOISE).sqrt();
            let z: f64 = StandardNormal.sample(b.rng());
            let counts = (OFFSET + dark + signal + sigma * z)
                .round()
                .clamp(0.0, f64::from(FULL_SCALE)) as u16;
            data.extend_from_slice(&counts.to_le_bytes());
        }
        drop(b);
        self.last_int_us = Some(p.int_us);
        let f = Self::answer(&p.request, &data);
        self.emit(at, f.encode(), true);
    }
}

impl SimDevice for Sts {
    fn receive(&mut self, now: f64, bytes: &[u8]) {
        self.advance(now);
        self.deframer.push(bytes);
        while let Some(r) = self.deframer.next_frame() {
            match r {
                Ok(f) => self.frame_in(now, f),
                Err(obp::FrameError::Start(..)) => {}
                Err(e) => {
                    let (t, regarding) = self.deframer.last_ids().unwrap_or((0, 0));
                    self.nack(now, t, regarding, obp::Checksum::None, e.error_number());
                }
            }
        }
    }

    fn advance(&mut self, now: f64) {
        if let Some(p) = self.pending.take() {
            let due = p.due_local + self.paused;
            if due <= now + EPS {
                self.deliver(due, p);
            } else {
                self.pending = Some(p);
            }
        }
    }

    fn next_wake(&self) -> Option<f64> {
        let out = self.out.front().map(|(t, _)| *t);
        let due = self.pending.as_ref().map(|p| p.due_local + self.paused);
        match (out, due) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    fn take_due(&mut self, now: f64) -> Vec<Vec<u8>> {
        let mut due = Vec::new();
        while self.out.front().is_some_and(|(t, _)| *t <= now + EPS) {
            if let Some((_, b)) = self.out.pop_front() {
                due.push(b);
            }
        }
        due
    }
}

#[cfg(test)]
mod tests;
