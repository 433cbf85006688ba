//! The domain of every numeric input, and the error that names an input outside it.
//!
//! Layer 0: pure. Configuration structs implement [`Validate`], which the TOML
//! loader calls after parsing (so a file's error names its file, line and key);
//! CSV readers and command-line value parsers check cells and options against
//! an [`Interval`] the same way. NaN and ±∞ lie outside every interval, so a
//! value that passes a check is always finite.

/// A value outside its domain: the input it came from and what was wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}`: {reason}")]
pub struct OutOfDomain {
    /// The input: a dotted configuration key, a column or an option.
    pub key: String,
    /// What is wrong, with the value.
    pub reason: String,
}

impl OutOfDomain {
    /// `key` is wrong because of `reason`.
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> Self {
        OutOfDomain {
            key: key.into(),
            reason: reason.into(),
        }
    }
}

/// A configuration whose values can be checked against their domains once parsed.
pub trait Validate {
    /// The first value outside its domain, named by its dotted key (`motion.arm_speed_dps`).
    fn validate(&self) -> Result<(), OutOfDomain>;
}

/// An interval of finite numbers, closed at the top and closed or open at the bottom.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    /// Lower end.
    pub lo: f64,
    /// Upper end (included).
    pub hi: f64,
    /// Whether `lo` itself is left out.
    pub open_lo: bool,
}

impl Interval {
    /// [lo, hi].
    pub const fn closed(lo: f64, hi: f64) -> Self {
        Interval { lo, hi, open_lo: false }
    }

    /// (lo, hi].
    pub const fn above(lo: f64, hi: f64) -> Self {
        Interval { lo, hi, open_lo: true }
    }

    /// A probability, [0, 1].
    pub const PROBABILITY: Interval = Interval::closed(0.0, 1.0);

    /// Whether `v` is a finite number inside.
    pub fn contains(&self, v: f64) -> bool {
        v.is_finite() && (if self.open_lo { v > self.lo } else { v >= self.lo }) && v <= self.hi
    }

    /// `v` if it is inside, else an error naming `key`.
    pub fn check(&self, key: &str, v: f64) -> Result<f64, OutOfDomain> {
        if self.contains(v) {
            Ok(v)
        } else {
            Err(OutOfDomain::new(key, format!("must be a number in {self}, not {v}")))
        }
    }

    /// Every value of `vs` inside, else an error naming `key` and the first value outside.
    pub fn check_all(&self, key: &str, vs: &[f64]) -> Result<(), OutOfDomain> {
        vs.iter().try_for_each(|v| self.check(key, *v).map(|_| ()))
    }
}

impl std::fmt::Display for Interval {
    /// `[0, 1]` or `(0, 1000]`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let open = if self.open_lo { '(' } else { '[' };
        write!(f, "{open}{}, {}]", self.lo, self.hi)
    }
}

/// Axis top speeds, °/s: below 0.1 °/s a sweep's estimate runs to years, and no
/// goniometer arm turns a thousand degrees a second.
pub const SPEED_DPS: Interval = Interval::closed(0.1, 1000.0);
/// Axis accelerations, °/s².
pub const ACCEL_DPS2: Interval = Interval::closed(0.1, 10_000.0);
/// Settle and readout times, ms: up to a minute.
pub const DURATION_MS: Interval = Interval::closed(0.0, 60_000.0);
/// Time limits and ages in instrument seconds: positive, up to a day.
pub const AGE_S: Interval = Interval::above(0.0, 86_400.0);
/// Checks the arm and rotation top speeds, accelerations and settle times, in
/// that order, of the table `table` (the simulator's `motion`, the plan's
/// `timing`: both name them the same).
pub fn check_axis_dynamics(table: &str, values: [f64; 6]) -> Result<(), OutOfDomain> {
    let [arm_v, arm_a, rot_v, rot_a, arm_s, rot_s] = values;
    let checks = [
        (SPEED_DPS, "arm_speed_dps", arm_v),
        (ACCEL_DPS2, "arm_accel_dps2", arm_a),
        (SPEED_DPS, "rot_speed_dps", rot_v),
        (ACCEL_DPS2, "rot_accel_dps2", rot_a),
        (DURATION_MS, "arm_settle_ms", arm_s),
        (DURATION_MS, "rot_settle_ms", rot_s),
    ];
    checks
        .iter()
        .try_for_each(|(i, name, v)| i.check(&format!("{table}.{name}"), *v).map(|_| ()))
}

/// The instrument's closest source–detector approach, degrees.
pub const OCCLUSION_MIN_DEG: Interval = Interval::closed(3.0, 10.0);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_and_infinities_lie_outside_every_interval() {
        let all = Interval::closed(f64::NEG_INFINITY, f64::INFINITY);
        for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(!all.contains(v), "{v}");
        }
        assert!(all.contains(1e300));
    }

    #[test]
    fn an_open_lower_end_is_left_out_and_the_error_names_the_key() {
        let i = Interval::above(0.0, 1.0);
        assert!(!i.contains(0.0) && i.contains(1.0));
        let e = i.check("lamp.warmup_tau_s", 0.0).unwrap_err();
        assert_eq!(e.to_string(), "`lamp.warmup_tau_s`: must be a number in (0, 1], not 0");
    }
}
