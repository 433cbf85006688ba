//! A rig built from lab hardware, as one [`Instrument`]: motion controllers
//! moving the axes an instrument profile names, and a detector.
//!
//! The profile's roles map a pose onto controller axes (native = (sign ·
//! angle + offset) · native_per_unit); every axis of a move starts before any is
//! waited for, so axes on different controllers move together. A rig has no
//! lamp controller: the lab switches the source on and lets it warm before a
//! session, so the warm-up wait returns at once. Whites go in by the holder
//! axis or, without one, at a [`Prompter`]'s request; darks are taken as the
//! profile's dark policy says (none for a detector that subtracts its own).

use std::collections::{BTreeMap, HashMap};
use std::time::Duration;

use super::profile::{DarkPolicy, Profile, Protocol, role_word};
use super::{Instrument, InstrumentError, Reading, SpectrumUnit};
use crate::hw::{AxisAddr, Detector, DetectorSpectrum, DeviceError, MotionController};
use crate::protocol::command::{HolderSlot, Pose};
use crate::sim::rig::Role;
use crate::transport::tap::WireClock;
use crate::units::AxisScale;

/// Longest a homing may take, per axis.
pub const HOME_LIMIT: Duration = Duration::from_secs(180);
/// Longest a move may take, per axis.
pub const MOVE_LIMIT: Duration = Duration::from_secs(120);
/// A commanded position this close to the last one (native units) is not sent again.
const SAME_TARGET: f64 = 0.5;

/// Something a person must do at the rig before the sweep can go on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// Put the white standard in the sample's place.
    WhiteIn,
    /// Put the sample back.
    SampleIn,
    /// Switch the lamp off (for a dark).
    LampOff,
    /// Switch the lamp on again (it was warm a moment ago).
    LampOn,
    /// Block the beam in front of the detector (for a dark).
    BlockBeam,
    /// Unblock the beam.
    UnblockBeam,
}

impl Request {
    /// The request in words, for a person.
    pub fn words(self) -> &'static str {
        match self {
            Request::WhiteIn => "put the white standard in the sample's place",
            Request::SampleIn => "put the sample back in place",
            Request::LampOff => "switch the lamp off for a dark",
            Request::LampOn => "switch the lamp back on",
            Request::BlockBeam => "block the beam in front of the detector for a dark",
            Request::UnblockBeam => "unblock the beam",
        }
    }
}

/// Who carries out a [`Request`]: a person at a terminal, or a simulated hand on a simulated bench.
pub trait Prompter {
    /// Asks for `request`; returns once it is done, or why it cannot be.
    fn ask(&mut self, request: Request) -> Result<(), String>;
}

/// A part of a rig rebuilt on a reopened port.
pub enum Part<M, D> {
    /// A motion controller.
    Motion(M),
    /// The detector.
    Detector(D),
}

/// Reopens a rig's vanished ports (a USB adapter unplugged, a hub
/// power-cycled): the serial port at the same path for a live rig, the
/// recording's next stretch for a replay.
pub trait Reopen<M, D> {
    /// Controller `name`'s driver on its port again, if the port is back (`None`: not yet).
    fn reopen(&mut self, name: &str) -> Option<Result<Part<M, D>, InstrumentError>>;
    /// Records `text` in the session's transcript (where a port was lost and came back).
    fn note(&mut self, text: &str);
    /// True if controller `name`'s port is no longer the one opened (its path
    /// gone, or another device there): a silent device may have been unplugged.
    fn gone(&mut self, name: &str) -> bool;
}

/// How often a vanished port is looked for.
const REOPEN_POLL: Duration = Duration::from_millis(250);
/// Reconnections one operation may need before it gives up.
const RECONNECTS: u32 = 3;

/// The transcript's mark of a port that vanished.
pub fn lost_mark(name: &str) -> String {
    format!("port {name} lost")
}

/// The transcript's mark of a port that came back.
pub fn back_mark(name: &str) -> String {
    format!("port {name} back")
}

/// One axis of the rig.
#[derive(Debug, Clone, PartialEq)]
pub struct RigAxis {
    /// What it moves.
    pub role: Role,
    /// The controller it is on.
    pub controller: String,
    /// Where it is on the controller.
    pub addr: AxisAddr,
    /// Degrees (mm) ↔ native units.
    pub scale: AxisScale,
    /// Travel allowed, degrees (mm for the holder).
    pub limits: [f64; 2],
}

/// A composite instrument: the profile's controllers (one type `M` for all,
/// an enum over the protocols) and its detector.
pub struct Rig<M, D> {
    controllers: BTreeMap<String, M>,
    detector: D,
    angles: Vec<RigAxis>,
    holder: Option<(RigAxis, f64, f64)>,
    dark: DarkPolicy,
    unit: SpectrumUnit,
    prompter: Box<dyn Prompter>,
    avg: u32,
    last_target: HashMap<(String, AxisAddr), f64>,
    clock: Option<WireClock>,
    reopen: Option<Box<dyn Reopen<M, D>>>,
    reconnect_wait: Duration,
    /// Whether a detector that can hold a spectrum sends it while the axes move on.
    overlap: bool,
    /// Where the axes were sent last, once they got there (`None` while moving or after homing).
    pose: Option<Pose>,
    /// A move started during a fetch, not yet waited for.
    started: Option<Started>,
    /// A started move whose wait failed: sent again by [`Instrument::finish_move`].
    resend: Option<Pose>,
    /// Where a spectrum being fetched was exposed, while the axes move on.
    exposed_at: Option<Pose>,
    /// A motion was started and not seen to finish (an error cut its wait
    /// short): the axes may still be moving, and homing first stops them.
    unsettled: bool,
    /// The arms pass each other in the plane ([`Profile::passes_source_straight`]):
    /// no move goes round the source.
    passes_straight: bool,
}

/// A move started while a spectrum is fetched.
struct Started {
    pose: Pose,
    axes: Vec<((String, AxisAddr), f64)>,
}

/// Spectra being averaged.
#[derive(Default)]
struct Average {
    sum: Vec<f64>,
    n: u32,
    reading: Option<Reading>,
}

impl Average {
    fn add(&mut self, s: DetectorSpectrum) {
        if self.sum.is_empty() {
            self.sum = vec![0.0; s.values.len()];
        }
        for (a, v) in self.sum.iter_mut().zip(&s.values) {
            *a += v;
        }
        self.n += 1;
        let saturated = self.reading.as_ref().map_or(0, |r| r.saturated).max(s.saturated);
        self.reading = Some(Reading {
            int_ms: s.int_ms.round().clamp(0.0, f64::from(u32::MAX)) as u32,
            avg: 0,
            range: 0,
            temp_c: s.temp_c.unwrap_or(f64::NAN),
            saturated,
            values: Vec::new(),
            warmup: false,
            dark_stale: false,
            unit: s.unit,
        });
    }

    fn reading(self) -> Result<Reading, InstrumentError> {
        let mut r = self
            .reading
            .ok_or_else(|| InstrumentError::Unreachable("no spectrum taken".into()))?;
        r.avg = self.n;
        r.values = self.sum.into_iter().map(|v| v / f64::from(self.n)).collect();
        Ok(r)
    }
}

fn addr(protocol: Protocol, a: &super::profile::Axis) -> AxisAddr {
    match protocol {
        Protocol::NewportSmc100 => AxisAddr {
            device: a.address.unwrap_or(1),
            axis: 0,
        },
        _ => AxisAddr {
            device: a.device.unwrap_or(1),
            axis: a.axis.unwrap_or(1),
        },
    }
}

impl<M: MotionController, D: Detector> Rig<M, D> {
    /// The rig of `profile`, with its controllers opened (by name) and its detector.
    pub fn new(
        profile: &Profile,
        controllers: BTreeMap<String, M>,
        detector: D,
        prompter: Box<dyn Prompter>,
    ) -> Result<Rig<M, D>, InstrumentError> {
        let mut angles = Vec::new();
        let mut holder = None;
        for (role, a) in profile.axes.iter() {
            let Some(c) = profile.controllers.get(&a.controller) else {
                return Err(InstrumentError::Unreachable(format!(
                    "axes.{}: no controller {:?}",
                    role_word(role),
                    a.controller
                )));
            };
            if !controllers.contains_key(&a.controller) {
                return Err(InstrumentError::Unreachable(format!(
                    "axes.{}: controller {:?} is not open",
                    role_word(role),
                    a.controller
                )));
            }
            let axis = RigAxis {
                role,
                controller: a.controller.clone(),
                addr: addr(c.protocol, a),
                scale: a.scale(),
                limits: a.limits(),
            };
            if role == Role::Holder {
                holder = Some((axis, a.sample_mm.unwrap_or(0.0), a.white_mm.unwrap_or(0.0)));
            } else {
                angles.push(axis);
            }
        }
        let unit = profile.spectrum_unit();
        Ok(Rig {
            controllers,
            detector,
            angles,
            holder,
            dark: profile.detector.dark,
            unit,
            prompter,
            avg: 1,
            last_target: HashMap::new(),
            clock: None,
            reopen: None,
            reconnect_wait: Duration::from_secs_f64(profile.instrument.reconnect_s),
            overlap: true,
            pose: None,
            started: None,
            resend: None,
            exposed_at: None,
            unsettled: false,
            passes_straight: profile.passes_source_straight(),
        })
    }

    /// Waits for a vanished port to come back (up to the profile's
    /// `reconnect_s`) through `reopen`, then re-identifies and re-homes its
    /// controller and goes on; without it a vanished port ends the sweep.
    pub fn with_reopen(mut self, reopen: Box<dyn Reopen<M, D>>) -> Self {
        self.reopen = Some(reopen);
        self
    }

    /// The controller whose port vanished, if that is what `e` is and the rig
    /// can wait for it: the port failed, or went silent and is no longer there.
    fn vanished(&mut self, e: &InstrumentError) -> Option<String> {
        let reopen = self.reopen.as_mut()?;
        match e {
            InstrumentError::Device(DeviceError::Io { device, .. }) => Some(device.clone()),
            InstrumentError::Device(DeviceError::Timeout { device, .. }) if reopen.gone(device) => Some(device.clone()),
            _ => None,
        }
    }

    /// Waits for controller `name`'s port to come back, then brings it back
    /// into service: identified, and its axes homed.
    async fn reconnect(&mut self, name: String, cause: InstrumentError) -> Result<(), InstrumentError> {
        let wait = self.reconnect_wait;
        let Some(reopen) = self.reopen.as_mut() else {
            return Err(cause);
        };
        tracing::warn!(
            "{cause}: waiting up to {:.0} s for the port to come back",
            wait.as_secs_f64()
        );
        reopen.note(&lost_mark(&name));
        let give_up = tokio::time::Instant::now() + wait;
        let part = loop {
            if let Some(part) = reopen.reopen(&name) {
                break part?;
            }
            if tokio::time::Instant::now() >= give_up {
                return Err(InstrumentError::Vanished(format!(
                    "{cause}; the port did not come back within {:.0} s",
                    wait.as_secs_f64()
                )));
            }
            tokio::time::sleep(REOPEN_POLL).await;
        };
        match part {
            Part::Motion(mut m) => {
                m.identify().await?;
                self.controllers.insert(name.clone(), m);
                self.home_axes(Some(&name)).await?;
            }
            Part::Detector(mut d) => {
                d.identify().await?;
                self.detector = d;
            }
        }
        tracing::info!("{name}: back, identified and homed");
        if let Some(r) = self.reopen.as_mut() {
            r.note(&back_mark(&name));
        }
        Ok(())
    }

    /// Times a spectroradiometer's measurements by `clock`, the time on the
    /// wire: such a device chooses its own exposure and does not report it, so
    /// the time from the request to the spectrum stands for it, and a replay
    /// (whose wire time is the recording's) gives the same.
    pub fn with_clock(mut self, clock: WireClock) -> Self {
        self.clock = Some(clock);
        self
    }

    /// Whether a detector that can hold a spectrum (the PR-655) sends it while
    /// the axes move on to the next point (`[pipeline] rigs`; on by default).
    pub fn with_overlap(mut self, overlap: bool) -> Self {
        self.overlap = overlap;
        self
    }

    /// The controllers, by name (for `gonio identify`).
    pub fn controllers_mut(&mut self) -> &mut BTreeMap<String, M> {
        &mut self.controllers
    }

    /// The detector.
    pub fn detector_mut(&mut self) -> &mut D {
        &mut self.detector
    }

    fn controller(&mut self, name: &str) -> Result<&mut M, InstrumentError> {
        self.controllers
            .get_mut(name)
            .ok_or_else(|| InstrumentError::Unreachable(format!("controller {name:?} is not open")))
    }

    fn ask(&mut self, r: Request) -> Result<(), InstrumentError> {
        self.prompter.ask(r).map_err(InstrumentError::Prompt)
    }

    /// Starts every move of `targets` (axis, native position), then waits for each.
    async fn move_all(&mut self, targets: Vec<(RigAxis, f64)>) -> Result<(), InstrumentError> {
        let started = self.start_all(targets).await?;
        self.wait_all(started).await
    }

    /// Starts every move of `targets` that is not there already; returns those started.
    async fn start_all(
        &mut self,
        targets: Vec<(RigAxis, f64)>,
    ) -> Result<Vec<((String, AxisAddr), f64)>, InstrumentError> {
        let mut started = Vec::new();
        self.unsettled = true;
        for (axis, native) in targets {
            let key = (axis.controller.clone(), axis.addr);
            if self
                .last_target
                .get(&key)
                .is_some_and(|t| (t - native).abs() < SAME_TARGET)
            {
                continue;
            }
            // Forgotten until the move is done: a failed move leaves the position unknown.
            self.last_target.remove(&key);
            self.controller(&axis.controller)?.move_abs(axis.addr, native).await?;
            started.push((key, native));
        }
        Ok(started)
    }

    /// Waits for each started move.
    async fn wait_all(&mut self, started: Vec<((String, AxisAddr), f64)>) -> Result<(), InstrumentError> {
        for ((controller, addr), native) in started {
            self.controller(&controller)?.wait_idle(addr, MOVE_LIMIT).await?;
            self.last_target.insert((controller, addr), native);
        }
        self.unsettled = false;
        Ok(())
    }

    fn target(axis: &RigAxis, value: f64, unit: &str) -> Result<f64, InstrumentError> {
        let [lo, hi] = axis.limits;
        if !(lo - 1e-9..=hi + 1e-9).contains(&value) {
            return Err(InstrumentError::Unreachable(format!(
                "axes.{} cannot reach {value}{unit}: its travel is [{lo}, {hi}]{unit}",
                role_word(axis.role)
            )));
        }
        Ok(axis.scale.to_native(value))
    }

    /// One spectrum; a spectroradiometer's exposure timed by the wire's clock.
    async fn measure_one(&mut self) -> Result<DetectorSpectrum, InstrumentError> {
        let before = self.clock.as_ref().map(WireClock::now);
        let mut s = self.detector.measure().await?;
        if let Some(ms) = self.wire_ms(s.unit, before) {
            s.int_ms = ms;
        }
        Ok(s)
    }

    /// A spectroradiometer chooses its own exposure and does not report it:
    /// the time on the wire since `before` stands for it.
    fn wire_ms(&self, unit: SpectrumUnit, before: Option<f64>) -> Option<f64> {
        match (unit, before, &self.clock) {
            (SpectrumUnit::Radiance, Some(t0), Some(c)) => Some((c.now() - t0) * 1000.0),
            _ => None,
        }
    }

    async fn measure_avg(&mut self) -> Result<Reading, InstrumentError> {
        let mut avg = Average::default();
        for _ in 0..self.avg.max(1) {
            avg.add(self.measure_one().await?);
        }
        avg.reading()
    }

    /// Averages spectra as [`Rig::measure_avg`] does, the last exposed and then
    /// fetched while the axes start for `next` (if it ended cleanly, and the
    /// detector can hold a spectrum). Returns the reading and whether the move started.
    async fn scan_then_start_once(&mut self, next: Pose) -> Result<(Reading, bool), InstrumentError> {
        if let Some(here) = self.exposed_at.take() {
            // Tried again after a port came back mid-fetch: the axes may be on
            // their way to `next`, and the spectrum is taken again where it belongs.
            self.back_to(here).await?;
        }
        let here = match self.pose {
            Some(p) if self.overlap && self.detector.holds_spectrum() => p,
            _ => return Ok((self.measure_avg().await?, false)),
        };
        let mut avg = Average::default();
        for _ in 1..self.avg.max(1) {
            avg.add(self.measure_one().await?);
        }
        let before = self.clock.as_ref().map(WireClock::now);
        let clean = self.detector.expose().await?;
        let exposed_ms = self.wire_ms(self.unit, before);
        let mut moving = false;
        if clean {
            self.exposed_at = Some(here);
            self.start_move_once(next).await?;
            moving = true;
        }
        let s = match self.detector.fetch().await? {
            Some(mut s) => {
                if let Some(ms) = exposed_ms {
                    s.int_ms = ms;
                }
                s
            }
            None => {
                // The detector lost it (it reset): back where it was, and measured again.
                tracing::warn!("the detector lost the spectrum it held; measuring again");
                if moving {
                    self.back_to(here).await?;
                    moving = false;
                }
                self.measure_one().await?
            }
        };
        self.exposed_at = None;
        avg.add(s);
        Ok((avg.reading()?, moving))
    }

    /// Finishes a move started during a fetch, then goes back to `here`, where
    /// the spectrum was exposed.
    async fn back_to(&mut self, here: Pose) -> Result<(), InstrumentError> {
        self.finish_once().await?;
        self.move_once(here).await
    }

    /// Starts the axes for `pose`, to be waited for by [`Rig::finish_once`].
    async fn start_move_once(&mut self, pose: Pose) -> Result<(), InstrumentError> {
        let targets = self.targets(pose)?;
        self.pose = None;
        let axes = self.start_all(targets).await?;
        self.started = Some(Started { pose, axes });
        Ok(())
    }

    /// Waits for the move [`Rig::start_move_once`] started, or sends again one whose wait failed.
    async fn finish_once(&mut self) -> Result<(), InstrumentError> {
        if let Some(s) = self.started.take() {
            self.resend = Some(s.pose);
            self.wait_all(s.axes).await?;
            self.pose = Some(s.pose);
        } else if let Some(p) = self.resend {
            self.move_once(p).await?;
        }
        self.resend = None;
        Ok(())
    }
}

/// Runs `$op` on the rig, waiting out a vanished port and trying again.
macro_rules! surviving {
    ($self:ident, $op:expr) => {{
        let mut reconnects = 0;
        loop {
            match $op {
                Err(e) if reconnects < RECONNECTS && $self.vanished(&e).is_some() => {
                    reconnects += 1;
                    let name = $self.vanished(&e).unwrap_or_default();
                    $self.reconnect(name, e).await?;
                }
                other => break other,
            }
        }
    }};
}

impl<M: MotionController, D: Detector> Instrument for Rig<M, D> {
    async fn home(&mut self) -> Result<(), InstrumentError> {
        surviving!(self, self.home_once().await)
    }

    async fn move_to(&mut self, pose: Pose) -> Result<(), InstrumentError> {
        surviving!(self, self.move_once(pose).await)
    }

    async fn positions(&mut self) -> Result<Pose, InstrumentError> {
        surviving!(self, self.positions_once().await)
    }

    async fn lamp_on(&mut self) -> Result<(), InstrumentError> {
        Ok(())
    }

    async fn wait_lamp_ready_or(
        &mut self,
        _limit: Duration,
        _each: impl FnMut(f64),
        _stop: impl Fn() -> bool,
    ) -> Result<bool, InstrumentError> {
        Ok(true)
    }

    async fn set_exposure(&mut self, int_ms: u32, avg: u32, _range: u8) -> Result<(), InstrumentError> {
        self.avg = avg.max(1);
        surviving!(
            self,
            self.detector
                .set_integration(f64::from(int_ms))
                .await
                .map_err(InstrumentError::from)
        )
    }

    async fn scan(&mut self, _nominal: Duration) -> Result<Reading, InstrumentError> {
        surviving!(self, self.measure_avg().await)
    }

    async fn scan_then_start_move(
        &mut self,
        _nominal: Duration,
        next: Pose,
    ) -> Result<(Reading, bool), InstrumentError> {
        surviving!(self, self.scan_then_start_once(next).await)
    }

    async fn finish_move(&mut self) -> Result<(), InstrumentError> {
        surviving!(self, self.finish_once().await)
    }

    async fn dark(&mut self, _nominal: Duration) -> Result<Option<Reading>, InstrumentError> {
        surviving!(self, self.dark_once().await)
    }

    fn spectrum_unit(&self) -> SpectrumUnit {
        self.unit
    }

    fn goes_round_the_source(&self) -> bool {
        !self.passes_straight
    }

    async fn holder(&mut self, slot: HolderSlot) -> Result<(), InstrumentError> {
        surviving!(self, self.holder_once(slot).await)
    }
}

impl<M: MotionController, D: Detector> Rig<M, D> {
    async fn home_once(&mut self) -> Result<(), InstrumentError> {
        // Homing supersedes a move started during a fetch, and a spectrum being fetched.
        self.started = None;
        self.resend = None;
        self.exposed_at = None;
        self.home_axes(None).await
    }

    /// Homes every axis, or only those of controller `only`: all start before
    /// any is waited for, and their last targets are forgotten.
    async fn home_axes(&mut self, only: Option<&str>) -> Result<(), InstrumentError> {
        let axes: Vec<RigAxis> = self
            .angles
            .iter()
            .chain(self.holder.iter().map(|h| &h.0))
            .filter(|a| only.is_none_or(|c| a.controller == c))
            .cloned()
            .collect();
        self.last_target.retain(|(c, _), _| only.is_some_and(|o| o != c));
        self.pose = None;
        if self.unsettled {
            // A homing sent to a moving axis would interrupt its motion (a Zaber's
            // NI) or be refused (an SMC100 moving): every axis is stopped first.
            for a in &axes {
                self.controller(&a.controller)?.stop(a.addr).await?;
            }
            for a in &axes {
                match self.controller(&a.controller)?.wait_idle(a.addr, HOME_LIMIT).await {
                    // A device that reset is homed next anyway.
                    Err(e) if e.is_reset() => {}
                    other => other?,
                }
            }
        }
        self.unsettled = true;
        for a in &axes {
            self.controller(&a.controller)?.home(a.addr).await?;
        }
        for a in &axes {
            self.controller(&a.controller)?.wait_idle(a.addr, HOME_LIMIT).await?;
        }
        self.unsettled = false;
        Ok(())
    }

    async fn move_once(&mut self, pose: Pose) -> Result<(), InstrumentError> {
        let targets = self.targets(pose)?;
        self.pose = None;
        self.move_all(targets).await?;
        self.pose = Some(pose);
        Ok(())
    }

    /// Each angle axis's native target for `pose`, refusing what the rig cannot reach.
    fn targets(&self, pose: Pose) -> Result<Vec<(RigAxis, f64)>, InstrumentError> {
        let values = [pose.inc, pose.rcv, pose.tilt, pose.rot];
        let mut targets = Vec::new();
        for axis in &self.angles {
            let Some(i) = axis.role.pose_index() else { continue };
            targets.push((axis.clone(), Self::target(axis, values[i], "°")?));
        }
        for role in [Role::Incidence, Role::View, Role::Tilt, Role::Rotation] {
            let Some(i) = role.pose_index() else { continue };
            if values[i].abs() > 1e-9 && !self.angles.iter().any(|a| a.role == role) {
                return Err(InstrumentError::Unreachable(format!(
                    "the rig has no axes.{} to reach {}°",
                    role_word(role),
                    values[i]
                )));
            }
        }
        Ok(targets)
    }

    async fn positions_once(&mut self) -> Result<Pose, InstrumentError> {
        let mut v = [0.0; 4];
        for axis in self.angles.clone() {
            let native = self.controller(&axis.controller)?.position(axis.addr).await?;
            if let Some(i) = axis.role.pose_index() {
                v[i] = axis.scale.to_unit(native);
            }
        }
        Ok(Pose::from_array(v))
    }

    async fn dark_once(&mut self) -> Result<Option<Reading>, InstrumentError> {
        let (before, after) = match self.dark {
            DarkPolicy::None => return Ok(None),
            DarkPolicy::LampOff => (Request::LampOff, Request::LampOn),
            DarkPolicy::Prompt | DarkPolicy::Shutter => (Request::BlockBeam, Request::UnblockBeam),
        };
        self.ask(before)?;
        let r = self.measure_avg().await;
        self.ask(after)?;
        r.map(Some)
    }

    async fn holder_once(&mut self, slot: HolderSlot) -> Result<(), InstrumentError> {
        match self.holder.clone() {
            Some((axis, sample_mm, white_mm)) => {
                let mm = if slot == HolderSlot::White { white_mm } else { sample_mm };
                let native = axis.scale.to_native(mm);
                self.move_all(vec![(axis, native)]).await
            }
            None => self.ask(if slot == HolderSlot::White {
                Request::WhiteIn
            } else {
                Request::SampleIn
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hw::{DetectorSpectrum, DeviceError, GRID_POINTS};
    use std::path::Path;
    use std::sync::{Arc, Mutex};

    /// A controller that logs what it is asked and is wherever it was sent.
    #[derive(Clone, Default)]
    struct Fake {
        log: Arc<Mutex<Vec<String>>>,
        at: Arc<Mutex<HashMap<AxisAddr, f64>>>,
    }

    impl Fake {
        fn said(&self, s: String) {
            self.log.lock().unwrap().push(s);
        }
    }

    impl MotionController for Fake {
        async fn identify(&mut self) -> Result<Vec<String>, DeviceError> {
            Ok(vec!["fake".into()])
        }
        async fn home(&mut self, a: AxisAddr) -> Result<(), DeviceError> {
            self.said(format!("home {}.{}", a.device, a.axis));
            self.at.lock().unwrap().insert(a, 0.0);
            Ok(())
        }
        async fn move_abs(&mut self, a: AxisAddr, native: f64) -> Result<(), DeviceError> {
            self.said(format!("move {}.{} {native}", a.device, a.axis));
            self.at.lock().unwrap().insert(a, native);
            Ok(())
        }
        async fn wait_idle(&mut self, a: AxisAddr, _limit: Duration) -> Result<(), DeviceError> {
            self.said(format!("wait {}.{}", a.device, a.axis));
            Ok(())
        }
        async fn position(&mut self, a: AxisAddr) -> Result<f64, DeviceError> {
            Ok(self.at.lock().unwrap().get(&a).copied().unwrap_or(0.0))
        }
        async fn stop(&mut self, _a: AxisAddr) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn recover(&mut self, _a: AxisAddr) -> Result<(), DeviceError> {
            Ok(())
        }
    }

    struct Spectro(Fake, f64);

    impl Detector for Spectro {
        async fn identify(&mut self) -> Result<String, DeviceError> {
            Ok("spectro".into())
        }
        async fn set_integration(&mut self, int_ms: f64) -> Result<(), DeviceError> {
            self.0.said(format!("int {int_ms}"));
            Ok(())
        }
        async fn measure(&mut self) -> Result<DetectorSpectrum, DeviceError> {
            self.1 += 1.0;
            self.0.said("measure".into());
            Ok(DetectorSpectrum {
                values: vec![self.1; GRID_POINTS],
                unit: SpectrumUnit::Counts,
                int_ms: 100.0,
                saturated: 0,
                temp_c: None,
            })
        }
        fn self_darkening(&self) -> bool {
            false
        }
    }

    struct Hand(Fake);

    impl Prompter for Hand {
        fn ask(&mut self, r: Request) -> Result<(), String> {
            self.0.said(format!("ask {r:?}"));
            Ok(())
        }
    }

    /// Where the overlap tests measure.
    const HERE: Pose = Pose {
        inc: 30.0,
        rcv: -20.0,
        tilt: 0.0,
        rot: 0.0,
    };

    /// A spectroradiometer that holds its spectrum for a later fetch, loses
    /// the next `lose` it holds (a reset between exposure and fetch), and its
    /// port vanishes during the next `vanish` fetches.
    struct Holding(Fake, f64, usize, usize);

    impl Detector for Holding {
        async fn identify(&mut self) -> Result<String, DeviceError> {
            Ok("holding".into())
        }
        async fn set_integration(&mut self, _int_ms: f64) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn measure(&mut self) -> Result<DetectorSpectrum, DeviceError> {
            self.1 += 1.0;
            self.0.said("measure".into());
            Ok(self.spectrum())
        }
        fn holds_spectrum(&self) -> bool {
            true
        }
        async fn expose(&mut self) -> Result<bool, DeviceError> {
            self.1 += 1.0;
            self.0.said("expose".into());
            Ok(true)
        }
        async fn fetch(&mut self) -> Result<Option<DetectorSpectrum>, DeviceError> {
            self.0.said("fetch".into());
            if self.3 > 0 {
                self.3 -= 1;
                return Err(DeviceError::Io {
                    device: "radiometer".into(),
                    command: "D5".into(),
                    source: std::io::ErrorKind::UnexpectedEof.into(),
                });
            }
            if self.2 > 0 {
                self.2 -= 1;
                return Ok(None);
            }
            Ok(Some(self.spectrum()))
        }
        fn self_darkening(&self) -> bool {
            true
        }
    }

    impl Holding {
        fn spectrum(&self) -> DetectorSpectrum {
            DetectorSpectrum {
                values: vec![self.1; GRID_POINTS],
                unit: SpectrumUnit::Radiance,
                int_ms: 500.0,
                saturated: 0,
                temp_c: None,
            }
        }
    }

    fn open(profile: &str) -> (Rig<Fake, Spectro>, Fake) {
        open_with(profile, |f| Spectro(f, 0.0))
    }

    fn open_with<D: Detector>(profile: &str, detector: impl FnOnce(Fake) -> D) -> (Rig<Fake, D>, Fake) {
        let p: Profile = crate::config::load(
            &Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("config/instrument")
                .join(profile),
        )
        .unwrap();
        let fake = Fake::default();
        let controllers = p
            .axes
            .iter()
            .map(|(_, a)| (a.controller.clone(), fake.clone()))
            .collect();
        let rig = Rig::new(&p, controllers, detector(fake.clone()), Box::new(Hand(fake.clone()))).unwrap();
        (rig, fake)
    }

    fn take(f: &Fake) -> Vec<String> {
        std::mem::take(&mut *f.log.lock().unwrap())
    }

    #[tokio::test(start_paused = true)]
    async fn a_pose_starts_every_axis_before_waiting_and_reads_back_in_degrees() {
        let (mut rig, fake) = open("lab-goniometer.toml");
        let pose = Pose {
            inc: 30.0,
            rcv: -20.0,
            tilt: 0.0,
            rot: 45.0,
        };
        rig.move_to(pose).await.unwrap();
        assert_eq!(
            take(&fake),
            [
                "move 1.1 384000",
                "move 1.2 -256000",
                "move 1.0 45",
                "wait 1.1",
                "wait 1.2",
                "wait 1.0"
            ]
        );
        assert_eq!(rig.positions().await.unwrap(), pose);
        // Axes already there are not sent again.
        rig.move_to(Pose { rot: 90.0, ..pose }).await.unwrap();
        assert_eq!(take(&fake), ["move 1.0 90", "wait 1.0"]);
        let e = rig.move_to(Pose { rot: 175.0, ..pose }).await.unwrap_err();
        assert!(e.to_string().contains("axes.rotation cannot reach 175°"), "{e}");
        let e = rig.move_to(Pose { tilt: 10.0, ..pose }).await.unwrap_err();
        assert!(e.to_string().contains("no axes.tilt"), "{e}");
    }

    #[tokio::test(start_paused = true)]
    async fn whites_go_in_by_the_holder_axis_or_at_a_prompt_and_darks_follow_the_policy() {
        let (mut rig, fake) = open("lab-goniometer.toml");
        rig.holder(HolderSlot::White).await.unwrap();
        assert_eq!(take(&fake), ["move 2.1 1049850", "wait 2.1"]);
        assert_eq!(rig.dark(Duration::ZERO).await.unwrap(), None);
        assert_eq!(rig.spectrum_unit(), SpectrumUnit::Radiance);

        let (mut rig, fake) = open("zaber-smc100-ocean.toml");
        rig.holder(HolderSlot::White).await.unwrap();
        assert_eq!(take(&fake), ["ask WhiteIn"]);
        rig.set_exposure(50, 2, 0).await.unwrap();
        let dark = rig.dark(Duration::ZERO).await.unwrap().unwrap();
        assert_eq!(
            take(&fake),
            ["int 50", "ask LampOff", "measure", "measure", "ask LampOn"]
        );
        // Two spectra (1 and 2) averaged.
        assert_eq!(dark.values[0], 1.5);
        assert_eq!(dark.avg, 2);
        assert!(dark.temp_c.is_nan());
    }

    #[tokio::test(start_paused = true)]
    async fn a_held_spectrum_is_fetched_while_the_axes_start_for_the_next_point() {
        let here = HERE;
        let next = Pose { rcv: -10.0, ..here };
        let (mut rig, fake) = open_with("lab-goniometer.toml", |f| Holding(f, 0.0, 0, 0));
        // Before the axes are known to be anywhere, nothing overlaps.
        let (_, moving) = rig.scan_then_start_move(Duration::ZERO, next).await.unwrap();
        assert!(!moving);
        assert_eq!(take(&fake), ["measure"]);
        rig.move_to(here).await.unwrap();
        take(&fake);
        let (r, moving) = rig.scan_then_start_move(Duration::ZERO, next).await.unwrap();
        assert!(moving);
        assert_eq!(r.values[0], 2.0);
        rig.finish_move().await.unwrap();
        assert_eq!(take(&fake), ["expose", "move 1.2 -128000", "fetch", "wait 1.2"]);
        assert_eq!(rig.positions().await.unwrap(), next);
        // Two averages: the first measured whole, the last held.
        rig.set_exposure(0, 2, 0).await.unwrap();
        let (r, moving) = rig.scan_then_start_move(Duration::ZERO, here).await.unwrap();
        assert!(moving);
        assert_eq!((r.avg, r.values[0]), (2, 3.5));
        rig.finish_move().await.unwrap();
        assert_eq!(
            take(&fake),
            ["measure", "expose", "move 1.2 -256000", "fetch", "wait 1.2"]
        );
        // Homing supersedes a started move: nothing is waited for or sent after it.
        rig.set_exposure(0, 1, 0).await.unwrap();
        let (_, moving) = rig.scan_then_start_move(Duration::ZERO, next).await.unwrap();
        assert!(moving);
        rig.home().await.unwrap();
        take(&fake);
        rig.finish_move().await.unwrap();
        assert!(take(&fake).is_empty());
        // Off, the rig measures and moves in turn.
        let (rig, fake) = open_with("lab-goniometer.toml", |f| Holding(f, 0.0, 0, 0));
        let mut rig = rig.with_overlap(false);
        rig.move_to(here).await.unwrap();
        take(&fake);
        let (_, moving) = rig.scan_then_start_move(Duration::ZERO, next).await.unwrap();
        assert!(!moving);
        assert_eq!(take(&fake), ["measure"]);
    }

    #[tokio::test(start_paused = true)]
    async fn a_spectrum_the_detector_lost_is_measured_again_where_it_was_exposed() {
        let here = HERE;
        let (mut rig, fake) = open_with("lab-goniometer.toml", |f| Holding(f, 0.0, 1, 0));
        rig.move_to(here).await.unwrap();
        take(&fake);
        let (r, moving) = rig
            .scan_then_start_move(Duration::ZERO, Pose { rcv: -10.0, ..here })
            .await
            .unwrap();
        assert!(!moving, "back where it was exposed, the move is the caller's again");
        assert_eq!(r.values[0], 2.0);
        assert_eq!(
            take(&fake),
            [
                "expose",
                "move 1.2 -128000",
                "fetch",
                "wait 1.2",
                "move 1.2 -256000",
                "wait 1.2",
                "measure"
            ]
        );
        assert_eq!(rig.positions().await.unwrap(), here);
    }

    /// The radiometer's port, plugged back at once.
    struct Replug(Fake);

    impl Reopen<Fake, Holding> for Replug {
        fn reopen(&mut self, name: &str) -> Option<Result<Part<Fake, Holding>, InstrumentError>> {
            assert_eq!(name, "radiometer");
            Some(Ok(Part::Detector(Holding(self.0.clone(), 10.0, 0, 0))))
        }
        fn note(&mut self, text: &str) {
            self.0.said(text.into());
        }
        fn gone(&mut self, _name: &str) -> bool {
            false
        }
    }

    #[tokio::test(start_paused = true)]
    async fn a_detector_port_lost_mid_fetch_is_waited_for_and_the_spectrum_taken_again_where_it_belongs() {
        let here = HERE;
        let next = Pose { rcv: -10.0, ..here };
        let (rig, fake) = open_with("lab-goniometer.toml", |f| Holding(f, 0.0, 0, 1));
        let mut rig = rig.with_reopen(Box::new(Replug(fake.clone())));
        rig.move_to(here).await.unwrap();
        take(&fake);
        let (r, moving) = rig.scan_then_start_move(Duration::ZERO, next).await.unwrap();
        assert!(moving);
        // The spectrum of the replugged detector, exposed back where it belongs.
        assert_eq!(r.values[0], 11.0);
        rig.finish_move().await.unwrap();
        assert_eq!(
            take(&fake),
            [
                "expose",
                "move 1.2 -128000",
                "fetch",
                "port radiometer lost",
                "port radiometer back",
                "wait 1.2",
                "move 1.2 -256000",
                "wait 1.2",
                "expose",
                "move 1.2 -128000",
                "fetch",
                "wait 1.2"
            ]
        );
        assert_eq!(rig.positions().await.unwrap(), next);
    }
}
