//! A simulated Photo Research PR-655 spectroradiometer in remote mode.
//!
//! What it models of the real instrument (docs/hardware.md §3):
//!
//! - Until the host sends `PHOTO` it ignores everything else; then it answers
//!   `REMOTE MODE` and reads CR-terminated commands. `Q` leaves remote mode.
//! - Its USB interface takes one character at a time: a character that follows
//!   the previous one by less than [`CHAR_GAP_S`] is lost. This is why every
//!   host program for the PR-655 writes commands a character at a time about
//!   10 ms apart; a host that writes `D110\r` in one go gets only the `D`
//!   through, and no reply. Characters that arrive while it measures are lost
//!   too (it does not read its port then).
//! - `M0`/`M5` take an adaptive exposure: the instrument chooses the time that
//!   fills its detector to [`TARGET_COUNTS`] at the spectrum's peak, between
//!   [`MIN_EXPOSURE_S`] and [`MAX_EXPOSURE_S`], then takes a dark exposure of the
//!   same length behind its shutter and subtracts it; a measurement lasts
//!   [`OVERHEAD_S`] plus twice the exposure. Too little light even at the
//!   longest exposure is `-8` (weak light); more than full scale at the shortest
//!   is `-2` (overload), whose clipped spectrum is still sent.
//! - The spectrum: `bench.radiance(nm)` at 380–780 nm in 4 nm steps (101 points,
//!   as `D120` says), with shot noise and the read noise of the light and dark
//!   readouts, one normal draw per point from the bench's stream for every
//!   measurement, whatever its outcome.
//! - `-1` (light not constant) and `-3` (cannot sync) are not simulated: the
//!   bench's lamp is DC.
//!
//! Faults from [`DeviceFaults`]: a lost or garbled reply, or a reset (the
//! instrument reboots on a command, answers nothing, forgets its last
//! measurement and is out of remote mode).
//!
//! The physics clock counts only the instrument's measurements (the bench
//! sums each device's busy time), so the re-reads a careful host makes to
//! confirm replies on this unchecksummed wire (`D5` after `M5`, a query sent
//! again), and its recovery from lost and garbled replies, never change what
//! is measured.

use std::collections::VecDeque;

use rand_distr::{Distribution, StandardNormal};

use super::{DeviceFaults, Fault, FaultDice, SharedBench, SimDevice, lock};
use crate::protocol::pr655::{
    self as wire, Code, ENTER_REMOTE, REMOTE_ACK, SpectralRange, SpectrumHeader, encode_spectrum,
};

/// Shortest gap between two characters the instrument still reads, s.
pub const CHAR_GAP_S: f64 = 0.008;
/// Detector counts the adaptive exposure aims for at the spectrum's peak.
pub const TARGET_COUNTS: f64 = 45_000.0;
/// Full scale of the detector, counts.
pub const FULL_SCALE: f64 = 65_535.0;
/// Shortest exposure, s.
pub const MIN_EXPOSURE_S: f64 = 0.006;
/// Longest exposure, s.
pub const MAX_EXPOSURE_S: f64 = 30.0;
/// Peak counts below which even the longest exposure is weak light.
pub const WEAK_COUNTS: f64 = 200.0;
/// Time of a measurement besides its light and dark exposures (probe exposure, shutter), s.
pub const OVERHEAD_S: f64 = 0.4;
/// Default sensitivity: counts per second per W·sr⁻¹·m⁻²·nm⁻¹ (a white
/// standard under the bench's lamp needs about 0.1 s).
pub const SENSITIVITY: f64 = 1.8e6;
/// Photo-electrons per count (shot noise).
const ELECTRONS_PER_COUNT: f64 = 4.0;
/// Read noise per readout, counts RMS.
const READ_NOISE: f64 = 8.0;
/// The `D120` reply (fields besides points, start, end and step as the manual's example).
pub const RANGE_REPLY: &str = "00000,101,0.00,380,780,4,256,7,247";
/// The serial number `D110` reports by default.
pub const SERIAL: &str = "67065106";
/// The model `D111` reports.
pub const MODEL: &str = "PR-655";
/// Longest command line kept; the rest of a longer one is dropped.
const MAX_LINE: usize = 64;

const RANGE: SpectralRange = SpectralRange::PR655;

/// The result of a measurement, as `D5` reports it.
#[derive(Debug, Clone, PartialEq)]
enum Outcome {
    /// A spectrum (code `00000`, or `-0002` with clipped values).
    Spectrum { code: Code, values: Vec<f64> },
    /// No spectrum: weak light.
    Failed(Code),
}

#[derive(Debug, Clone)]
struct Measuring {
    done_at: f64,
    send_spectrum: bool,
    outcome: Outcome,
}

/// A PR-655 on the rig's bench.
pub struct Pr655 {
    bench: SharedBench,
    dice: FaultDice,
    id: usize,
    serial: String,
    sensitivity: f64,
    remote: bool,
    entry: Vec<u8>,
    line: Vec<u8>,
    last_char: Option<f64>,
    measuring: Option<Measuring>,
    last: Option<Outcome>,
    last_exposure_s: Option<f64>,
    out: VecDeque<(f64, Vec<u8>)>,
    dropped: u64,
}

impl Pr655 {
    /// A PR-655, device number `id` of the rig, reading `bench`, with its own fault stream of `seed`.
    pub fn new(bench: SharedBench, faults: DeviceFaults, seed: u64, id: usize) -> Pr655 {
        Pr655 {
            bench,
            dice: FaultDice::new(faults, seed, id),
            id,
            serial: SERIAL.into(),
            sensitivity: SENSITIVITY,
            remote: false,
            entry: Vec::new(),
            line: Vec::new(),
            last_char: None,
            measuring: None,
            last: None,
            last_exposure_s: None,
            out: VecDeque::new(),
            dropped: 0,
        }
    }

    /// The same instrument with another sensitivity (counts/s per unit radiance).
    pub fn with_sensitivity(mut self, counts_per_s: f64) -> Pr655 {
        self.sensitivity = counts_per_s;
        self
    }

    /// True while in remote mode.
    pub fn remote(&self) -> bool {
        self.remote
    }

    /// Characters lost so far because they came too fast or during a measurement.
    pub fn dropped_chars(&self) -> u64 {
        self.dropped
    }

    /// Exposure of the last measurement, s.
    pub fn last_exposure_s(&self) -> Option<f64> {
        self.last_exposure_s
    }

    fn emit(&mut self, at: f64, text: &str) {
        let mut bytes = text.as_bytes().to_vec();
        match self.dice.on_reply() {
            Some(Fault::Lose) => return,
            Some(Fault::Garble) => self.dice.garble(&mut bytes),
            None => {}
        }
        self.out.push_back((at, bytes));
    }

    fn reset(&mut self) {
        self.remote = false;
        self.entry.clear();
        self.line.clear();
        self.last = None;
    }

    fn char_in(&mut self, now: f64, b: u8) {
        if !self.remote {
            self.entry.push(b);
            if self.entry.len() > ENTER_REMOTE.len() {
                self.entry.remove(0);
            }
            if self.entry == ENTER_REMOTE {
                self.entry.clear();
                self.line.clear();
                self.remote = true;
                self.emit(now, &format!("{REMOTE_ACK}\r\n"));
            }
            return;
        }
        match b {
            b'\r' => {
                let line = std::mem::take(&mut self.line);
                self.line_done(now, &line);
            }
            b'\n' => {}
            _ if self.line.len() < MAX_LINE => self.line.push(b),
            _ => {}
        }
    }

    fn line_done(&mut self, now: f64, raw: &[u8]) {
        let text = String::from_utf8_lossy(raw).trim().to_ascii_uppercase();
        if text.is_empty() {
            return;
        }
        if self.dice.on_command() {
            self.reset();
            return;
        }
        let mut parts = text.split(',');
        let cmd = parts.next().unwrap_or("").to_string();
        let extra = parts.count();
        let known = matches!(
            cmd.as_str(),
            wire::SERIAL
                | wire::MODEL
                | wire::RANGE
                | wire::MEASURE
                | wire::MEASURE_SPECTRUM
                | wire::SPECTRUM
                | wire::LEAVE_REMOTE
        );
        if !known {
            self.emit(now, &format!("{}\r\n", Code::IllegalCommand.encode()));
            return;
        }
        if extra > 0 {
            self.emit(now, &format!("{}\r\n", Code::TooManyFields.encode()));
            return;
        }
        match cmd.as_str() {
            wire::SERIAL => {
                let s = format!("{},{}\r\n", Code::Ok.encode(), self.serial);
                self.emit(now, &s);
            }
            wire::MODEL => self.emit(now, &format!("{},{MODEL}\r\n", Code::Ok.encode())),
            wire::RANGE => self.emit(now, &format!("{RANGE_REPLY}\r\n")),
            wire::MEASURE => self.start_measuring(now, false),
            wire::MEASURE_SPECTRUM => self.start_measuring(now, true),
            wire::SPECTRUM => {
                let reply = match &self.last {
                    Some(o) => report(o),
                    None => format!("{}\r\n", Code::InvalidDataRequest.encode()),
                };
                self.emit(now, &reply);
            }
            _ => self.remote = false, // Q: back to local mode, answering nothing.
        }
    }

    fn start_measuring(&mut self, now: f64, send_spectrum: bool) {
        let mut b = lock(&self.bench);
        b.set_busy(now, self.id, true);
        let nms: Vec<f64> = (0..RANGE.points).map(|i| RANGE.nm(i)).collect();
        let radiance = b.radiance_at(&nms);
        let z: Vec<f64> = (0..RANGE.points).map(|_| StandardNormal.sample(b.rng())).collect();
        drop(b);
        let peak = radiance.iter().cloned().fold(0.0, f64::max);
        let rate = self.sensitivity * peak;
        let exposure = if rate > 0.0 {
            ((TARGET_COUNTS / rate).clamp(MIN_EXPOSURE_S, MAX_EXPOSURE_S) * 1000.0).round() / 1000.0
        } else {
            MAX_EXPOSURE_S
        };
        let outcome = if rate * exposure < WEAK_COUNTS {
            Outcome::Failed(Code::WeakLight)
        } else {
            let code = if rate * exposure > FULL_SCALE {
                Code::Overload
            } else {
                Code::Ok
            };
            let per_unit = self.sensitivity * exposure;
            let values = radiance
                .iter()
                .zip(&z)
                .map(|(l, z)| {
                    let counts = (l * per_unit).min(FULL_SCALE);
                    let sigma = (counts / ELECTRONS_PER_COUNT + 2.0 * READ_NOISE * READ_NOISE).sqrt();
                    (counts + sigma * z) / per_unit
                })
                .collect();
            Outcome::Spectrum { code, values }
        };
        self.last_exposure_s = Some(exposure);
        self.measuring = Some(Measuring {
            done_at: now + OVERHEAD_S + 2.0 * exposure,
            send_spectrum,
            outcome,
        });
    }
}

/// The `D5` reply to a measurement's outcome.
fn report(o: &Outcome) -> String {
    match o {
        Outcome::Failed(code) => format!("{}\r\n", code.encode()),
        Outcome::Spectrum { code, values } => {
            let (peak_i, _) = values
                .iter()
                .enumerate()
                .fold((0, f64::MIN), |best, (i, v)| if *v > best.1 { (i, *v) } else { best });
            let header = SpectrumHeader {
                code: *code,
                units: 0,
                peak_nm: RANGE.nm(peak_i),
                integrated: values.iter().sum::<f64>() * RANGE.step_nm,
            };
            encode_spectrum(&header, &RANGE, values)
        }
    }
}

impl SimDevice for Pr655 {
    fn receive(&mut self, now: f64, bytes: &[u8]) {
        self.advance(now);
        for &b in bytes {
            let too_soon = self.last_char.is_some_and(|t| now - t < CHAR_GAP_S - 1e-9);
            if too_soon || self.measuring.is_some() {
                self.dropped += 1;
                continue;
            }
            self.last_char = Some(now);
            self.char_in(now, b);
        }
    }

    fn advance(&mut self, now: f64) {
        if let Some(m) = self.measuring.take_if(|m| m.done_at <= now) {
            lock(&self.bench).set_busy(m.done_at, self.id, false);
            let reply = if m.send_spectrum {
                report(&m.outcome)
            } else {
                match &m.outcome {
                    Outcome::Spectrum { code, .. } | Outcome::Failed(code) => format!("{}\r\n", code.encode()),
                }
            };
            self.last = Some(m.outcome);
            self.emit(m.done_at, &reply);
        }
    }

    fn next_wake(&self) -> Option<f64> {
        let out = self.out.front().map(|(t, _)| *t);
        let done = self.measuring.as_ref().map(|m| m.done_at);
        match (out, done) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    fn take_due(&mut self, now: f64) -> Vec<Vec<u8>> {
        let mut due = Vec::new();
        while self.out.front().is_some_and(|(t, _)| *t <= now) {
            if let Some((_, b)) = self.out.pop_front() {
                due.push(b);
            }
        }
        due
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::command::HolderSlot;
    use crate::sim::SimConfig;
    use crate::sim::rig::Bench;

    fn bench() -> SharedBench {
        let mut b = Bench::new(&SimConfig::default());
        b.set_holder(Some(HolderSlot::White));
        b.shared()
    }

    fn device(bench: &SharedBench, faults: DeviceFaults) -> Pr655 {
        Pr655::new(bench.clone(), faults, 7, 3)
    }

    /// Types `text` a character every 10 ms from `t`; returns the time of the last one.
    fn type_in(d: &mut Pr655, t: f64, text: &str) -> f64 {
        let mut now = t;
        for (k, b) in text.bytes().enumerate() {
            now = t + 0.010 * k as f64;
            d.receive(now, &[b]);
        }
        now
    }

    /// Everything the device writes from `now` until it is idle, and when it is.
    fn run(d: &mut Pr655, mut now: f64) -> (f64, String) {
        let mut out = String::new();
        for b in d.take_due(now) {
            out.push_str(&String::from_utf8_lossy(&b));
        }
        while let Some(t) = d.next_wake() {
            now = now.max(t);
            d.advance(now);
            for b in d.take_due(now) {
                out.push_str(&String::from_utf8_lossy(&b));
            }
        }
        (now, out)
    }

    /// Sends `cmd` (typed at 10 ms a character) and returns the reply and when it ended.
    fn ask(d: &mut Pr655, t: f64, cmd: &str) -> (f64, String) {
        let t = type_in(d, t, cmd);
        let (end, out) = run(d, t);
        (end + 0.010, out)
    }

    fn remote(d: &mut Pr655) -> f64 {
        let (t, out) = ask(d, 0.0, "PHOTO");
        assert_eq!(out, "REMOTE MODE\r\n");
        t
    }

    #[test]
    fn the_quoted_exchanges_answer_byte_for_byte() {
        let b = bench();
        let mut d = device(&b, DeviceFaults::default());
        let t = remote(&mut d);
        let (t, out) = ask(&mut d, t, "D110\r");
        assert_eq!(out, "00000,67065106\r\n");
        let (t, out) = ask(&mut d, t, "D111\r");
        assert_eq!(out, "00000,PR-655\r\n");
        let (t, out) = ask(&mut d, t, "D120\r");
        assert_eq!(out, "00000,101,0.00,380,780,4,256,7,247\r\n");
        let (t, out) = ask(&mut d, t, "M0\r");
        assert_eq!(out, "00000\r\n");
        let (t, out) = ask(&mut d, t, "X9\r");
        assert_eq!(out, "-1000\r\n");
        let (t, out) = ask(&mut d, t, "D110,1\r");
        assert_eq!(out, "-1001\r\n");
        let (_, out) = ask(&mut d, t, "Q\r");
        assert_eq!(out, "");
        assert!(!d.remote());
    }

    #[test]
    fn before_photo_everything_else_is_ignored() {
        let b = bench();
        let mut d = device(&b, DeviceFaults::default());
        let (t, out) = ask(&mut d, 0.0, "D110\rM5\rPHOT");
        assert_eq!(out, "");
        let (_, out) = ask(&mut d, t, "O");
        assert_eq!(out, "REMOTE MODE\r\n", "PHOTO completes across the ignored input");
    }

    #[test]
    fn characters_faster_than_the_usb_interface_takes_are_lost() {
        let b = bench();
        let mut d = device(&b, DeviceFaults::default());
        d.receive(0.0, b"PHOTO");
        let (_, out) = run(&mut d, 0.0);
        assert_eq!(out, "", "only the P got through");
        assert_eq!(d.dropped_chars(), 4);
        let t = remote(&mut d);
        d.receive(t, b"D110\r");
        assert_eq!(run(&mut d, t).1, "");
        // A CR later shows that the instrument saw only the `D`.
        assert_eq!(ask(&mut d, t + 1.0, "\r").1, "-1000\r\n");
        // Five milliseconds apart is still too fast: every other character is lost.
        for (k, c) in b"D110\r".iter().enumerate() {
            d.receive(t + 2.0 + 0.005 * k as f64, &[*c]);
        }
        assert_eq!(run(&mut d, t + 2.1).1, "-1000\r\n");
    }

    #[test]
    fn m5_sends_the_header_and_one_line_per_point_of_the_white_radiance() {
        let b = bench();
        let mut d = device(&b, DeviceFaults::default());
        let t = remote(&mut d);
        let start = type_in(&mut d, t, "M5\r");
        let truth: Vec<f64> = (0..101).map(|i| lock(&b).radiance(380.0 + 4.0 * i as f64)).collect();
        let (end, out) = run(&mut d, start);
        let exposure = d.last_exposure_s().unwrap();
        assert!((end - start - (OVERHEAD_S + 2.0 * exposure)).abs() < 1e-9);
        assert!((0.05..0.5).contains(&exposure), "white standard: {exposure} s");
        let lines: Vec<&str> = out.split("\r\n").filter(|l| !l.is_empty()).collect();
        assert_eq!(lines.len(), 102);
        assert!(lines[0].starts_with("00000,0,"), "{}", lines[0]);
        assert!(lines[1].starts_with("380,") && lines[101].starts_with("780,"));
        let s = wire::parse_spectrum(&lines, &RANGE).unwrap();
        for (v, l) in s.values.iter().zip(&truth) {
            assert!((v / l - 1.0).abs() < 0.03, "{v} vs {l}");
        }
        // D5 sends the same measurement again, without measuring.
        let (_, again) = ask(&mut d, end + 0.01, "D5\r");
        assert_eq!(again, out);
    }

    #[test]
    fn the_exposure_follows_the_light_and_darkness_is_weak_light() {
        let b = bench();
        let mut d = device(&b, DeviceFaults::default());
        let t = remote(&mut d);
        let (t, _) = ask(&mut d, t, "M0\r");
        let bright = d.last_exposure_s().unwrap();
        lock(&b).set_holder(Some(HolderSlot::Sample));
        lock(&b).set_axis(
            &crate::sim::rig::AxisBinding {
                role: crate::sim::rig::Role::Incidence,
                scale: crate::units::AxisScale::new(1.0),
                holder_mm: (0.0, 0.0),
            },
            80.0,
        );
        let (t, _) = ask(&mut d, t, "M0\r");
        let dim = d.last_exposure_s().unwrap();
        assert!(dim > 5.0 * bright, "{dim} s vs {bright} s");
        lock(&b).set_lamp(false);
        let start = type_in(&mut d, t, "M5\r");
        let (end, out) = run(&mut d, start);
        assert_eq!(out, "-0008\r\n");
        assert!(end - start > 2.0 * MAX_EXPOSURE_S, "it tried its longest exposure");
        assert_eq!(ask(&mut d, end, "D5\r").1, "-0008\r\n");
    }

    #[test]
    fn overload_sends_the_clipped_spectrum_after_code_minus_2() {
        let b = bench();
        let mut d = device(&b, DeviceFaults::default()).with_sensitivity(1e9);
        let t = remote(&mut d);
        let (_, out) = ask(&mut d, t, "M5\r");
        assert!(out.starts_with("-0002,0,"), "{}", &out[..20]);
        assert_eq!(out.lines().count(), 102);
        assert_eq!(d.last_exposure_s(), Some(MIN_EXPOSURE_S));
    }

    #[test]
    fn d5_before_any_measurement_is_an_invalid_data_request() {
        let b = bench();
        let mut d = device(&b, DeviceFaults::default());
        let t = remote(&mut d);
        assert_eq!(ask(&mut d, t, "D5\r").1, "-2000\r\n");
    }

    #[test]
    fn a_measurement_draws_one_normal_per_point_whatever_its_outcome() {
        use rand::Rng;
        let count_draws = |lamp: bool| {
            let b = bench();
            lock(&b).set_lamp(lamp);
            let mut d = device(&b, DeviceFaults::default());
            let t = remote(&mut d);
            ask(&mut d, t, "M0\r");
            let next: f64 = lock(&b).rng().random();
            next
        };
        assert_eq!(count_draws(true), count_draws(false));
    }

    #[test]
    fn a_reset_drops_out_of_remote_mode_and_forgets_the_measurement() {
        let b = bench();
        let faults = DeviceFaults {
            reset: 1.0,
            ..DeviceFaults::default()
        };
        let mut d = device(&b, faults);
        let t = remote(&mut d);
        let (t, out) = ask(&mut d, t, "D110\r");
        assert_eq!(out, "");
        assert!(!d.remote());
        let (_, out) = ask(&mut d, t, "D111\r");
        assert_eq!(out, "", "ignored until PHOTO");
    }

    #[test]
    fn garbled_replies_differ_from_the_clean_one_and_lost_ones_are_silent() {
        let b = bench();
        let lose = DeviceFaults {
            lose: 1.0,
            ..DeviceFaults::default()
        };
        let mut d = device(&b, lose);
        assert_eq!(ask(&mut d, 0.0, "PHOTO").1, "");
        assert!(d.remote(), "the command was taken; only the reply was lost");
        let garble = DeviceFaults {
            garble: 1.0,
            ..DeviceFaults::default()
        };
        let mut d = device(&b, garble);
        let (t, out) = ask(&mut d, 0.0, "PHOTO");
        assert_ne!(out, "REMOTE MODE\r\n");
        assert!(out.ends_with("\r\n"));
        let (_, out) = ask(&mut d, t, "D111\r");
        assert_ne!(out, "00000,PR-655\r\n");
        assert_eq!(out.len(), "00000,PR-655\r\n".len());
    }

    #[test]
    fn queries_and_re_reads_do_not_move_the_physics_clock_and_a_measurement_does() {
        let b = bench();
        let mut d = device(&b, DeviceFaults::default());
        let t = remote(&mut d);
        let (t, _) = ask(&mut d, t, "D110\r");
        let (t, _) = ask(&mut d, t, "D110\r");
        let (t, _) = ask(&mut d, t + 5.0, "D5\r");
        assert_eq!(lock(&b).physics_time(), 0.0, "queries and re-reads are not activity");
        let (t, _) = ask(&mut d, t, "M5\r");
        let measured = lock(&b).physics_time();
        assert!(measured > 0.0);
        ask(&mut d, t, "D5\r");
        assert_eq!(lock(&b).physics_time(), measured);
    }
}
