//! The instrument the sweep runner drives, whatever it is built from.
//!
//! Layer 3½: above the drivers (`driver` for GSP, `hw` for lab hardware),
//! below `sweep::runner`. [`Instrument`] is everything a sweep asks of a
//! goniospectrophotometer — go to a pose, say where it is, take a spectrum,
//! take a dark, put the white standard in — so the runner, the session files,
//! resume, replay and the live fit never learn which instrument they drive.
//! GSP-SIM's [`Driver`] is one implementation.

pub mod devices;
mod gsp;
pub mod profile;
pub mod rig;
pub mod simulate;

use std::time::Duration;

use crate::driver::DriverError;
use crate::hw::DeviceError;
use crate::protocol::command::{HolderSlot, Pose};
pub use crate::sweep::event::SpectrumUnit;

/// One spectrum as the sweep records it.
#[derive(Debug, Clone, PartialEq)]
pub struct Reading {
    /// Integration time, ms.
    pub int_ms: u32,
    /// Averaged exposures.
    pub avg: u32,
    /// Gain range (0 ×1, 1 ×1/10, 2 ×1/100).
    pub range: u8,
    /// Detector temperature, °C.
    pub temp_c: f64,
    /// Channels at full scale.
    pub saturated: u32,
    /// One value per channel, 380–780 nm in 10 nm steps.
    pub values: Vec<f64>,
    /// Taken while the lamp was still warming up.
    pub warmup: bool,
    /// Taken with a dark reference the detector considers stale.
    pub dark_stale: bool,
    /// What the values are.
    pub unit: SpectrumUnit,
}

/// A failed instrument operation.
#[derive(Debug, thiserror::Error)]
pub enum InstrumentError {
    /// The GSP instrument failed or could not be reached.
    #[error(transparent)]
    Gsp(#[from] DriverError),
    /// A device of a composite instrument failed or could not be reached.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// A requested pose lies outside what the instrument's axes can reach.
    #[error("{0}")]
    Unreachable(String),
    /// A device's port vanished and did not come back in time.
    #[error("{0}")]
    Vanished(String),
    /// A person was asked to act (put the white standard in, switch the lamp off) and could not.
    #[error("{0}")]
    Prompt(String),
}

impl InstrumentError {
    /// True if the instrument can no longer be reached (rather than it refusing something).
    pub fn is_link_lost(&self) -> bool {
        match self {
            InstrumentError::Gsp(e) => e.is_link_lost(),
            InstrumentError::Device(e) => e.is_link_lost(),
            InstrumentError::Vanished(_) => true,
            InstrumentError::Unreachable(_) | InstrumentError::Prompt(_) => false,
        }
    }

    /// Which device reset during which command, for the sweep's note.
    pub fn reset_context(&self) -> String {
        match self {
            InstrumentError::Gsp(DriverError::DeviceReset { command }) => {
                format!("instrument reset during `{command}`")
            }
            InstrumentError::Device(DeviceError::Reset { device, command }) => {
                format!("{device} reset during `{command}`")
            }
            other => other.to_string(),
        }
    }

    /// True if the instrument rebooted and must be homed again before going on.
    pub fn is_reset(&self) -> bool {
        match self {
            InstrumentError::Gsp(e) => matches!(e, DriverError::DeviceReset { .. }),
            InstrumentError::Device(e) => e.is_reset(),
            InstrumentError::Vanished(_) | InstrumentError::Unreachable(_) | InstrumentError::Prompt(_) => false,
        }
    }
}

/// What a sweep asks of a goniospectrophotometer.
#[allow(async_fn_in_trait)]
pub trait Instrument {
    /// Homes every axis; returns when done.
    async fn home(&mut self) -> Result<(), InstrumentError>;
    /// Moves to `pose` (degrees) and returns when there; the caller routes round the source.
    async fn move_to(&mut self, pose: Pose) -> Result<(), InstrumentError>;
    /// Where the axes are (read back), degrees.
    async fn positions(&mut self) -> Result<Pose, InstrumentError>;
    /// Switches the light source on, where the instrument controls it.
    async fn lamp_on(&mut self) -> Result<(), InstrumentError>;
    /// Waits for the light source to be warm, telling `each` the seconds left at
    /// every check and ending early with `Ok(false)` as soon as `stop` says so.
    async fn wait_lamp_ready_or(
        &mut self,
        limit: Duration,
        each: impl FnMut(f64),
        stop: impl Fn() -> bool,
    ) -> Result<bool, InstrumentError>;
    /// Sets integration time (ms), averages and gain range for the next spectra.
    async fn set_exposure(&mut self, int_ms: u32, avg: u32, range: u8) -> Result<(), InstrumentError>;
    /// Takes one spectrum of what is in the beam; `nominal` is its expected duration.
    async fn scan(&mut self, nominal: Duration) -> Result<Reading, InstrumentError>;
    /// Takes one spectrum as [`Instrument::scan`] does and, where the
    /// instrument can, starts the move to `next` once the exposure is over (and
    /// unsaturated), so the axes travel while the spectrum is fetched. Returns
    /// the reading and whether the move was started, which
    /// [`Instrument::finish_move`] then waits for; the caller routes round the
    /// source. By default nothing overlaps: the scan alone, and no move.
    async fn scan_then_start_move(
        &mut self,
        nominal: Duration,
        next: Pose,
    ) -> Result<(Reading, bool), InstrumentError> {
        let _ = next;
        Ok((self.scan(nominal).await?, false))
    }
    /// Waits for the move [`Instrument::scan_then_start_move`] started.
    async fn finish_move(&mut self) -> Result<(), InstrumentError> {
        Ok(())
    }
    /// Takes a dark spectrum at the current exposure, `None` if the detector
    /// subtracts its own dark and needs none.
    async fn dark(&mut self, nominal: Duration) -> Result<Option<Reading>, InstrumentError>;
    /// What this instrument's spectra are.
    fn spectrum_unit(&self) -> SpectrumUnit;
    /// Whether a move whose straight path would pass the source goes round it
    /// (the detector lifted on the tilt axis), as the caller routes it; false
    /// where the arms pass each other in the plane. True by default.
    fn goes_round_the_source(&self) -> bool {
        true
    }
    /// Puts the sample or the white standard in the beam.
    async fn holder(&mut self, slot: HolderSlot) -> Result<(), InstrumentError>;
}
