//! Seeded fault injection: which opportunity fails, and how a failed message looks on the wire.
//!
//! The fault stream is its own generator, drawn a fixed number of times per
//! opportunity, so it never disturbs the physics stream: a run with faults
//! measures exactly what a run without them measures.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{FaultConfig, FaultKind};

/// One chunk to write `delay` seconds after the message was produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Write {
    /// Seconds after production.
    pub delay: f64,
    /// Bytes.
    pub bytes: Vec<u8>,
}

/// Decides faults from rates and a schedule.
#[derive(Debug, Clone)]
pub struct FaultInjector {
    cfg: FaultConfig,
    rng: ChaCha8Rng,
    messages: u64,
    commands: u64,
    moves: u64,
    scans: u64,
}

const WIRE: [FaultKind; 6] = [
    FaultKind::Timeout,
    FaultKind::Garble,
    FaultKind::Split,
    FaultKind::Truncate,
    FaultKind::Duplicate,
    FaultKind::Late,
];

impl FaultInjector {
    /// An injector whose stream is derived from `seed` (stream 1; physics uses stream 0).
    pub fn new(cfg: FaultConfig, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(1);
        FaultInjector {
            cfg,
            rng,
            messages: 0,
            commands: 0,
            moves: 0,
            scans: 0,
        }
    }

    fn rate(&self, kind: FaultKind) -> f64 {
        let c = &self.cfg;
        match kind {
            FaultKind::Timeout => c.timeout,
            FaultKind::Garble => c.garble,
            FaultKind::Split => c.split,
            FaultKind::Truncate => c.truncate,
            FaultKind::Duplicate => c.duplicate,
            FaultKind::Late => c.late,
            FaultKind::GarbleIn => c.garble_in,
            FaultKind::Reset => c.reset,
            FaultKind::Limit => c.limit,
            FaultKind::Lamp => c.lamp,
            FaultKind::Saturation => c.saturation,
        }
    }

    /// Draws one uniform per candidate (always all of them), then applies the schedule.
    fn decide(&mut self, n: u64, candidates: &[FaultKind]) -> Option<FaultKind> {
        let draws: Vec<f64> = candidates.iter().map(|_| self.rng.random::<f64>()).collect();
        if let Some(s) = self
            .cfg
            .schedule
            .iter()
            .find(|s| s.at == n && candidates.contains(&s.fault))
        {
            return Some(s.fault);
        }
        candidates
            .iter()
            .zip(draws)
            .find(|(k, u)| *u < self.rate(**k))
            .map(|(k, _)| *k)
    }

    /// A uniform number in [0, 1) from the fault stream, for the details of a fault.
    pub fn uniform(&mut self) -> f64 {
        self.rng.random()
    }

    /// The wire fault (if any) for the next outgoing message.
    pub fn on_message(&mut self) -> Option<FaultKind> {
        self.messages += 1;
        self.decide(self.messages, &WIRE)
    }

    /// The fault (if any) for the next incoming command; a reset only hits the goniometer.
    pub fn on_command(&mut self, to_goniometer: bool) -> Option<FaultKind> {
        self.commands += 1;
        let f = self.decide(self.commands, &[FaultKind::GarbleIn, FaultKind::Reset]);
        match f {
            Some(FaultKind::Reset) if !to_goniometer => None,
            other => other,
        }
    }

    /// Fraction of the move at which a limit switch trips, if one does.
    pub fn on_move(&mut self) -> Option<f64> {
        self.moves += 1;
        let hit = self.decide(self.moves, &[FaultKind::Limit]).is_some();
        let fraction = 0.3 + 0.6 * self.uniform();
        hit.then_some(fraction)
    }

    /// The fault (if any) for the next accepted scan.
    pub fn on_scan(&mut self) -> Option<FaultKind> {
        self.scans += 1;
        self.decide(self.scans, &[FaultKind::Lamp, FaultKind::Saturation])
    }

    /// How `message` goes out under `fault`.
    pub fn apply(&mut self, fault: Option<FaultKind>, message: Vec<u8>) -> Vec<Write> {
        let now = |bytes| Write { delay: 0.0, bytes };
        let len = message.len();
        let pick = |u: f64, n: usize| ((u * n as f64) as usize).min(n.saturating_sub(1));
        let u = self.uniform();
        match fault {
            Some(FaultKind::Timeout) => vec![],
            Some(FaultKind::Garble) => {
                let digits: Vec<usize> = (1..len).filter(|&i| message[i].is_ascii_digit()).collect();
                let mut m = message;
                if !digits.is_empty() {
                    m[digits[pick(u, digits.len())]] ^= 1;
                }
                vec![now(m)]
            }
            Some(FaultKind::Split) if len > 2 => {
                let at = 1 + pick(u, len - 2);
                let mut m = message;
                let tail = m.split_off(at);
                vec![
                    now(m),
                    Write {
                        delay: self.cfg.split_ms / 1000.0,
                        bytes: tail,
                    },
                ]
            }
            Some(FaultKind::Truncate) if len > 3 => {
                let at = 1 + pick(u, len - 3);
                let mut m = message;
                m.truncate(at);
                vec![now(m)]
            }
            Some(FaultKind::Duplicate) => vec![now(message.clone()), now(message)],
            Some(FaultKind::Late) => vec![Write {
                delay: self.cfg.late_ms / 1000.0,
                bytes: message,
            }],
            _ => vec![now(message)],
        }
    }

    /// Flips one digit of an incoming line (a command corrupted in transit).
    pub fn corrupt(&mut self, line: &str) -> String {
        let mut b = line.as_bytes().to_vec();
        let digits: Vec<usize> = (1..b.len()).filter(|&i| b[i].is_ascii_digit()).collect();
        let u = self.uniform();
        if let Some(&i) = digits.get(((u * digits.len() as f64) as usize).min(digits.len().saturating_sub(1))) {
            b[i] ^= 1;
        }
        String::from_utf8(b).unwrap_or_else(|_| line.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::config::ScheduledFault;

    #[test]
    fn scheduled_fault_hits_exactly_its_opportunity() {
        let cfg = FaultConfig {
            schedule: vec![ScheduledFault {
                at: 3,
                fault: FaultKind::Garble,
            }],
            ..FaultConfig::default()
        };
        let mut f = FaultInjector::new(cfg, 1);
        let got: Vec<_> = (0..5).map(|_| f.on_message()).collect();
        assert_eq!(got, [None, None, Some(FaultKind::Garble), None, None]);
    }

    #[test]
    fn garble_flips_a_digit_and_keeps_the_line_ascii() {
        let mut f = FaultInjector::new(FaultConfig::default(), 1);
        let m = b"@01 0 05 OK IDLE -- 0:AB\r\n".to_vec();
        let w = f.apply(Some(FaultKind::Garble), m.clone());
        assert_eq!(w.len(), 1);
        let diff: Vec<_> = w[0].bytes.iter().zip(&m).filter(|(a, b)| a != b).collect();
        assert_eq!(diff.len(), 1);
        assert!(diff[0].0.is_ascii_digit());
    }

    #[test]
    fn rates_are_met_in_the_long_run() {
        let mut f = FaultInjector::new(FaultConfig::wire(0.02), 9);
        let n = 20_000;
        let hits = (0..n).filter(|_| f.on_message().is_some()).count();
        // Six independent 2 % chances: 1 − 0.98⁶ ≈ 11.4 %.
        let rate = hits as f64 / n as f64;
        assert!((0.10..0.13).contains(&rate), "{rate}");
    }
}
