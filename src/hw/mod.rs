//! Drivers for the lab hardware a goniometer rig is built from: Zaber ASCII
//! stages, Newport SMC100 / CONEX-CC controllers, the Photo Research
//! PR-655/670 spectroradiometer and Ocean Insight spectrometers (OBP).
//!
//! Layer 3, beside the GSP driver. Each driver is async, generic over any
//! [`Transport`](crate::transport::Transport), and implements one of two
//! roles: a [`MotionController`] (axes in the controller's native units) or a
//! [`Detector`] (a spectrum on the session's 380–780 nm / 10 nm grid). The
//! instrument layer composes them by an instrument profile; the wire grammar
//! of each protocol is in `protocol::<vendor>`, and the simulators that
//! speak it are in `sim::rig`. `docs/hardware.md` gives the protocol facts.

pub mod obp;
pub mod pr655;
pub mod smc100;
pub mod zaber;

use std::time::Duration;

/// First wavelength of the session grid, nm.
pub const GRID_FIRST_NM: f64 = 380.0;
/// Spacing of the session grid, nm.
pub const GRID_STEP_NM: f64 = 10.0;
/// Points of the session grid (380–780 nm).
pub const GRID_POINTS: usize = 41;

/// Wavelength of session-grid point `i`, nm.
pub fn grid_nm(i: usize) -> f64 {
    GRID_FIRST_NM + GRID_STEP_NM * i as f64
}

/// Where an axis sits on its controller: Zaber device number (1–99) and axis
/// (1–9, 0 for the whole device); SMC100 controller address (1–31) with axis 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct AxisAddr {
    /// Device number on a daisy chain, or SMC100 address.
    pub device: u8,
    /// Axis on the device (0 = the device itself).
    pub axis: u8,
}

pub use crate::sweep::event::SpectrumUnit;

/// One measured spectrum, resampled to the session grid.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorSpectrum {
    /// One value per grid point, 380–780 nm in 10 nm steps.
    pub values: Vec<f64>,
    /// What the values are.
    pub unit: SpectrumUnit,
    /// Integration time the device used, ms (a spectroradiometer chooses its own).
    pub int_ms: f64,
    /// Pixels (or, for a radiometer, 1 for an overload) at full scale.
    pub saturated: u32,
    /// Detector temperature, °C, where the device reports one.
    pub temp_c: Option<f64>,
}

/// A failed operation on one device; every variant names the device and the command.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// No usable reply within the time allowed, after every retry.
    #[error("{device}: `{command}`: no reply within {:.1} s after {attempts} attempts", per_attempt.as_secs_f64())]
    Timeout {
        /// The device, as the profile names it (`stages`, `radiometer`).
        device: String,
        /// The command sent.
        command: String,
        /// Time allowed per attempt.
        per_attempt: Duration,
        /// Attempts made.
        attempts: u32,
    },
    /// The device refused the command, with its own reason.
    #[error("{device}: `{command}` refused: {reason}")]
    Rejected {
        /// The device.
        device: String,
        /// The command sent.
        command: String,
        /// The device's reason, in words (with its code).
        reason: String,
    },
    /// The device reports a condition that must stop the sweep (a stall, a
    /// limit switch, a following error, an overload).
    #[error("{device}: `{command}`: {fault}")]
    Fault {
        /// The device.
        device: String,
        /// The command during which it was seen.
        command: String,
        /// The condition, in words.
        fault: String,
    },
    /// The device rebooted and lost its reference; it must be homed again.
    #[error("{device}: `{command}`: the device reset and lost its reference; re-home before going on")]
    Reset {
        /// The device.
        device: String,
        /// The command during which it was seen.
        command: String,
    },
    /// A reply that does not have the documented form.
    #[error("{device}: `{command}`: unexpected reply {reply:?}: {why}")]
    Malformed {
        /// The device.
        device: String,
        /// The command sent.
        command: String,
        /// The reply received.
        reply: String,
        /// What was wrong with it.
        why: String,
    },
    /// A wait for motion or measurement ran out of time.
    #[error("{device}: {what}: not finished after {:.1} s", after.as_secs_f64())]
    WaitTimeout {
        /// The device.
        device: String,
        /// What was awaited.
        what: String,
        /// How long.
        after: Duration,
    },
    /// Reading or writing failed, or the port closed.
    #[error("{device}: `{command}`: the connection failed: {source}")]
    Io {
        /// The device.
        device: String,
        /// The command in progress.
        command: String,
        /// The I/O error (`UnexpectedEof` when the port closed).
        source: std::io::Error,
    },
}

impl DeviceError {
    /// True if the device can no longer be reached (rather than refusing something).
    pub fn is_link_lost(&self) -> bool {
        matches!(self, DeviceError::Io { .. } | DeviceError::Timeout { .. })
    }

    /// True if the device rebooted and needs homing again.
    pub fn is_reset(&self) -> bool {
        matches!(self, DeviceError::Reset { .. })
    }
}

/// A motion controller: one port, one or more axes, positions in native units
/// (microsteps for Zaber, the stage's unit for SMC100). The instrument layer
/// converts degrees and millimetres by the profile.
#[allow(async_fn_in_trait)]
pub trait MotionController {
    /// Each device's identity on this port (model, firmware, serial), one line per device.
    async fn identify(&mut self) -> Result<Vec<String>, DeviceError>;
    /// Starts homing `axis` (completion: [`MotionController::wait_idle`]).
    async fn home(&mut self, axis: AxisAddr) -> Result<(), DeviceError>;
    /// Starts an absolute move of `axis` to `native`.
    async fn move_abs(&mut self, axis: AxisAddr, native: f64) -> Result<(), DeviceError>;
    /// Waits until `axis` is idle, at most `limit`; a fault seen meanwhile is an error.
    async fn wait_idle(&mut self, axis: AxisAddr, limit: Duration) -> Result<(), DeviceError>;
    /// Where `axis` is now, native units.
    async fn position(&mut self, axis: AxisAddr) -> Result<f64, DeviceError>;
    /// Stops `axis` (decelerating); a stop is not an error.
    async fn stop(&mut self, axis: AxisAddr) -> Result<(), DeviceError>;
    /// Recovers a controller that reports a reset or a fault (Zaber `system
    /// reset`, SMC100 `RS`), leaving it to be homed again.
    async fn recover(&mut self, axis: AxisAddr) -> Result<(), DeviceError>;
}

/// A spectrometer or spectroradiometer.
#[allow(async_fn_in_trait)]
pub trait Detector {
    /// The device's identity (model and serial number).
    async fn identify(&mut self) -> Result<String, DeviceError>;
    /// Sets the integration time, ms; a device that chooses its own exposure ignores it.
    async fn set_integration(&mut self, int_ms: f64) -> Result<(), DeviceError>;
    /// Takes one spectrum and returns it on the session grid.
    async fn measure(&mut self) -> Result<DetectorSpectrum, DeviceError>;
    /// True if the device can take a spectrum and send it later
    /// ([`Detector::expose`], then [`Detector::fetch`]), so the light path may
    /// change while the spectrum crosses the wire. By default it cannot.
    fn holds_spectrum(&self) -> bool {
        false
    }
    /// Takes one spectrum and keeps it for [`Detector::fetch`]; true if the
    /// exposure is known to have ended cleanly (not saturated, not refused), so
    /// the axes may move at once. A device that cannot hold a spectrum takes
    /// nothing here and returns false: its [`Detector::fetch`] measures.
    async fn expose(&mut self) -> Result<bool, DeviceError> {
        Ok(false)
    }
    /// The spectrum [`Detector::expose`] took, on the session grid; `None` if
    /// the device lost it (it reset) and it must be taken again.
    async fn fetch(&mut self) -> Result<Option<DetectorSpectrum>, DeviceError> {
        self.measure().await.map(Some)
    }
    /// True if the device subtracts its own dark (no dark reference needed).
    fn self_darkening(&self) -> bool;
}
