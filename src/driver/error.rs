//! What can go wrong talking to an instrument; every variant names the command.

use std::time::Duration;

use crate::protocol::Rejection;
use crate::protocol::command::ResponseError;

/// A failed driver operation.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    /// The device refused the command.
    #[error("`{command}` rejected: {reason} (device said {reply:?})")]
    Rejected {
        /// The command line sent.
        command: String,
        /// The reason given.
        reason: Rejection,
        /// The whole reply.
        reply: String,
    },
    /// No usable reply after every attempt.
    #[error("`{command}`: no reply within {per_attempt:?} after {attempts} attempts{}", detail_suffix(.detail))]
    Timeout {
        /// The command line sent.
        command: String,
        /// Time allowed per attempt.
        per_attempt: Duration,
        /// Attempts made.
        attempts: u32,
        /// What was seen instead (garbled lines, noise), if anything.
        detail: String,
    },
    /// The device rebooted (banner, `RESET` alert or an unexpected not-homed flag).
    #[error("`{command}`: the instrument reset and lost its reference; re-home before going on")]
    DeviceReset {
        /// The command during which it was seen.
        command: String,
    },
    /// A motion stopped on a limit switch.
    #[error("`{command}`: {} hit a limit switch and stopped", axis_name(*axis))]
    LimitHit {
        /// The motion command.
        command: String,
        /// The axis (1–4) that tripped, 0 if unknown.
        axis: u8,
    },
    /// A motion was stopped (`stop`) before it reached its target.
    #[error("`{command}`: interrupted by stop before reaching its target")]
    Interrupted {
        /// The motion command.
        command: String,
    },
    /// The lamp reports a failure.
    #[error("`{command}`: lamp failure (FL): replace or restart the lamp")]
    LampFault {
        /// The command that saw it.
        command: String,
    },
    /// A wait for completion ran out of time.
    #[error("{what}: not finished after {:.1} s", after.as_secs_f64())]
    WaitTimeout {
        /// What was awaited.
        what: String,
        /// How long.
        after: Duration,
    },
    /// An accepted reply did not have the promised form.
    #[error("`{command}`: {source}")]
    BadResponse {
        /// The command line sent.
        command: String,
        /// What was wrong.
        source: ResponseError,
    },
    /// Reading or writing failed.
    #[error("`{command}`: transport failed: {source}")]
    Io {
        /// The command in progress.
        command: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The device sent alerts without pause, drowning every reply.
    #[error(
        "`{command}`: device {device:02} floods the link with alerts (over {} while waiting); check the instrument",
        crate::driver::ALERT_FLOOD
    )]
    AlertFlood {
        /// The command or wait in progress.
        command: String,
        /// The device sending them.
        device: u8,
    },
    /// The instrument is serving another host and refused this connection.
    #[error("`{command}`: the instrument is in use by another client, which must disconnect first")]
    InUse {
        /// The command in progress.
        command: String,
    },
    /// The transport closed (port unplugged, peer gone).
    #[error("`{command}`: the connection to the instrument closed")]
    Closed {
        /// The command in progress.
        command: String,
    },
}

fn detail_suffix(d: &str) -> String {
    if d.is_empty() { String::new() } else { format!("; {d}") }
}

impl DriverError {
    /// True if the instrument can no longer be reached (rather than it refusing
    /// something): the link is gone, silent, drowned in alerts or another host's.
    pub fn is_link_lost(&self) -> bool {
        matches!(
            self,
            DriverError::Closed { .. }
                | DriverError::Io { .. }
                | DriverError::Timeout { .. }
                | DriverError::AlertFlood { .. }
                | DriverError::InUse { .. }
        )
    }
}

/// The goniometer axis a protocol axis number names (`protocol/README.md` §3).
fn axis_name(axis: u8) -> String {
    match axis {
        1 => "the incidence arm (axis 1)".into(),
        2 => "the receiver arm (axis 2)".into(),
        3 => "the tilt axis (axis 3)".into(),
        4 => "the sample rotation (axis 4)".into(),
        0 => "an axis (which one the instrument did not say)".into(),
        n => format!("axis {n}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limit_switches_and_time_outs_are_said_in_words() {
        let e = DriverError::LimitHit {
            command: "move geom".into(),
            axis: 2,
        };
        assert_eq!(
            e.to_string(),
            "`move geom`: the receiver arm (axis 2) hit a limit switch and stopped"
        );
        let e = DriverError::WaitTimeout {
            what: "homing".into(),
            after: Duration::from_micros(7_475_075),
        };
        assert_eq!(e.to_string(), "homing: not finished after 7.5 s");
    }
}
