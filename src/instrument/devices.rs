//! The drivers of a profile's controllers, opened on their transports and
//! dispatched by protocol: one [`AnyController`] type for every motion
//! controller and one [`AnyDetector`] for the detector, so a [`Rig`](super::rig::Rig)
//! holds any mix of them.

use std::collections::BTreeMap;
use std::time::Duration;

use super::InstrumentError;
use super::profile::{Profile, Protocol};
use super::rig::Part;
use crate::hw::obp::Obp;
use crate::hw::pr655::Pr655;
use crate::hw::smc100::{Smc100, Smc100Options};
use crate::hw::zaber::{Zaber, ZaberOptions};
use crate::hw::{AxisAddr, Detector, DetectorSpectrum, DeviceError, MotionController};
use crate::transport::BoxedTransport;

/// A motion controller of any supported protocol.
// A rig holds a handful: boxing the larger driver would buy nothing.
#[allow(clippy::large_enum_variant)]
pub enum AnyController {
    /// A Zaber ASCII chain.
    Zaber(Zaber<BoxedTransport>),
    /// An SMC100 / CONEX-CC chain.
    Smc100(Smc100<BoxedTransport>),
}

/// A detector of any supported protocol.
pub enum AnyDetector {
    /// A Photo Research PR-655 / PR-670.
    Pr655(Pr655<BoxedTransport>),
    /// An Ocean Insight spectrometer over OBP.
    Ocean(Obp<BoxedTransport>),
}

macro_rules! dispatch {
    ($self:ident, $c:ident => $e:expr) => {
        match $self {
            AnyController::Zaber($c) => $e,
            AnyController::Smc100($c) => $e,
        }
    };
}

impl MotionController for AnyController {
    async fn identify(&mut self) -> Result<Vec<String>, DeviceError> {
        dispatch!(self, c => c.identify().await)
    }
    async fn home(&mut self, axis: AxisAddr) -> Result<(), DeviceError> {
        dispatch!(self, c => c.home(axis).await)
    }
    async fn move_abs(&mut self, axis: AxisAddr, native: f64) -> Result<(), DeviceError> {
        dispatch!(self, c => c.move_abs(axis, native).await)
    }
    async fn wait_idle(&mut self, axis: AxisAddr, limit: Duration) -> Result<(), DeviceError> {
        dispatch!(self, c => c.wait_idle(axis, limit).await)
    }
    async fn position(&mut self, axis: AxisAddr) -> Result<f64, DeviceError> {
        dispatch!(self, c => c.position(axis).await)
    }
    async fn stop(&mut self, axis: AxisAddr) -> Result<(), DeviceError> {
        dispatch!(self, c => c.stop(axis).await)
    }
    async fn recover(&mut self, axis: AxisAddr) -> Result<(), DeviceError> {
        dispatch!(self, c => c.recover(axis).await)
    }
}

impl Detector for AnyDetector {
    async fn identify(&mut self) -> Result<String, DeviceError> {
        match self {
            AnyDetector::Pr655(d) => d.identify().await,
            AnyDetector::Ocean(d) => d.identify().await,
        }
    }
    async fn set_integration(&mut self, int_ms: f64) -> Result<(), DeviceError> {
        match self {
            AnyDetector::Pr655(d) => d.set_integration(int_ms).await,
            AnyDetector::Ocean(d) => d.set_integration(int_ms).await,
        }
    }
    async fn measure(&mut self) -> Result<DetectorSpectrum, DeviceError> {
        match self {
            AnyDetector::Pr655(d) => d.measure().await,
            AnyDetector::Ocean(d) => d.measure().await,
        }
    }
    fn holds_spectrum(&self) -> bool {
        match self {
            AnyDetector::Pr655(d) => d.holds_spectrum(),
            AnyDetector::Ocean(d) => d.holds_spectrum(),
        }
    }
    async fn expose(&mut self) -> Result<bool, DeviceError> {
        match self {
            AnyDetector::Pr655(d) => d.expose().await,
            AnyDetector::Ocean(d) => d.expose().await,
        }
    }
    async fn fetch(&mut self) -> Result<Option<DetectorSpectrum>, DeviceError> {
        match self {
            AnyDetector::Pr655(d) => d.fetch().await,
            AnyDetector::Ocean(d) => d.fetch().await,
        }
    }
    fn self_darkening(&self) -> bool {
        match self {
            AnyDetector::Pr655(d) => d.self_darkening(),
            AnyDetector::Ocean(d) => d.self_darkening(),
        }
    }
}

/// The driver of `profile`'s controller `name` on `io`.
pub fn open_one(
    profile: &Profile,
    name: &str,
    io: BoxedTransport,
) -> Result<Part<AnyController, AnyDetector>, InstrumentError> {
    let Some(c) = profile.controllers.get(name) else {
        return Err(InstrumentError::Unreachable(format!(
            "the profile has no controller {name:?}"
        )));
    };
    let axes: Vec<_> = profile.axes.iter().filter(|(_, a)| a.controller == name).collect();
    Ok(match c.protocol {
        Protocol::ZaberAscii => {
            let mut devices: Vec<u8> = axes.iter().map(|(_, a)| a.device.unwrap_or(1)).collect();
            devices.sort_unstable();
            devices.dedup();
            // Checksums on: without them a reply with a flipped digit still parses.
            let opts = ZaberOptions {
                devices,
                checksums: true,
                ..ZaberOptions::default()
            };
            Part::Motion(AnyController::Zaber(Zaber::new(name, io, opts)))
        }
        Protocol::NewportSmc100 => {
            let addresses: Vec<u8> = axes.iter().map(|(_, a)| a.address.unwrap_or(1)).collect();
            Part::Motion(AnyController::Smc100(Smc100::new(
                io,
                name,
                addresses,
                Smc100Options::default(),
            )))
        }
        Protocol::Pr655 => Part::Detector(AnyDetector::Pr655(Pr655::new(io, name))),
        Protocol::OceanObp => Part::Detector(AnyDetector::Ocean(Obp::new(io, name))),
        Protocol::GspAscii => {
            return Err(InstrumentError::Unreachable(format!(
                "controller {name:?} speaks gsp-ascii, which is a whole instrument, not part of a rig"
            )));
        }
    })
}

/// The drivers of `profile`, each on its controller's transport in `ports` (by name).
pub fn open(
    profile: &Profile,
    mut ports: BTreeMap<String, BoxedTransport>,
) -> Result<(BTreeMap<String, AnyController>, AnyDetector), InstrumentError> {
    let mut controllers = BTreeMap::new();
    let mut detector = None;
    for name in profile.controllers.keys() {
        let Some(io) = ports.remove(name) else {
            return Err(InstrumentError::Unreachable(format!(
                "controller {name:?} has no port open"
            )));
        };
        match open_one(profile, name, io)? {
            Part::Motion(m) => {
                controllers.insert(name.clone(), m);
            }
            Part::Detector(d) => detector = Some(d),
        }
    }
    let detector =
        detector.ok_or_else(|| InstrumentError::Unreachable("the profile names no detector controller".into()))?;
    Ok((controllers, detector))
}
