//! The async instrument driver, generic over any transport.
//!
//! Layer 3. Sends typed [`Command`]s with message ids, flushes stale input
//! before each, drops replies whose id is not the one awaited, never acts on a
//! line whose checksum fails, retries what may be retried, and turns every
//! failure into a [`DriverError`] naming the command. It cannot tell hardware,
//! the simulator, a scripted mock or a replay apart, and does not try to.

mod error;

use std::collections::VecDeque;
use std::future::Future;
use std::task::Poll;
use std::time::Duration;

use tokio::time::Instant;

pub use error::DriverError;

use crate::protocol::command::{
    AxisState, Command, ErrorWord, FetchScan, GONIO, GetAxisStatus, GetError, GetId, GetLamp, GetPositions,
    GetSpectroStatus, GetTemperature, GetWavelengths, Holder, HolderSlot, Home, Identity, LampOff, LampOn, LampState,
    Motion, MoveAbs, MoveGeometry, Pose, Retry, SPECTRO, Scan, Set, Shutter, SpectroState, StartScan, Stop,
    Wavelengths,
};
use crate::protocol::{
    Alert, DEVICE_STARTS, DeviceMessage, Frame, FramedIo, Info, NoiseKind, Rejection, Reply, Request, Warning,
};
use crate::sweep::plan::{RCV_TRAVEL, TimingModel, move_time};
use crate::transport::Transport;

/// How often a wait that can be stopped (the lamp's warm-up) asks whether it should stop.
pub const STOP_CHECK: Duration = Duration::from_millis(250);

/// Timing and retry policy.
#[derive(Debug, Clone, PartialEq)]
pub struct DriverConfig {
    /// Time allowed for a reply to arrive.
    pub reply_timeout: Duration,
    /// Attempts after the first for a command whose reply was lost.
    ///
    /// Eight: at 5 % of every wire fault an attempt is lost about one time in
    /// five, so nine attempts lose a command about once in a million, where
    /// four lost one in 500 and stopped most 36-point sweeps (about 520
    /// commands each); a silent instrument is still reported within nine
    /// reply time-outs.
    pub retries: u32,
    /// After a garbled line, how long to wait for more before asking again.
    pub garble_grace: Duration,
    /// Poll the status if no completion alert came within this long.
    pub poll_after: Duration,
    /// The instrument's motion timing, from which a motion's expected duration follows.
    pub motion: TimingModel,
    /// Time allowed beyond a motion's expected duration (which counts
    /// half again), for slower axes, settling and the status polls.
    pub motion_margin: Duration,
    /// Extra time allowed beyond a scan's nominal duration.
    pub scan_margin: Duration,
    /// How often to ask the lamp whether it is warm.
    pub lamp_poll: Duration,
}

impl Default for DriverConfig {
    fn default() -> Self {
        DriverConfig {
            reply_timeout: Duration::from_millis(1000),
            retries: 8,
            garble_grace: Duration::from_millis(100),
            poll_after: Duration::from_millis(1000),
            motion: TimingModel::default(),
            motion_margin: Duration::from_secs(5),
            scan_margin: Duration::from_secs(5),
            lamp_poll: Duration::from_secs(5),
        }
    }
}

/// Most unsolicited alerts kept waiting to be claimed; beyond it the oldest
/// goes. A sweep has at most a few outstanding (one per motion or scan).
pub const ALERT_QUEUE: usize = 256;

/// Alerts arriving during one command or one wait that mark the device as
/// flooding the link: a device that sends nothing else would otherwise keep
/// the driver reading for ever, since its time-outs only run out in silence.
pub const ALERT_FLOOD: usize = 1024;

/// Counters of what the link had to cope with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkStats {
    /// Commands completed or failed.
    pub commands: u64,
    /// Commands sent again after a lost or damaged reply.
    pub retries: u64,
    /// Lines whose checksum or form was wrong.
    pub garbled: u64,
    /// Replies dropped because their id was not awaited.
    pub stale: u64,
    /// Pieces of input that were not lines (torn, stray, too long).
    pub noise: u64,
    /// Completion polls made because no alert came.
    pub polls: u64,
}

/// An accepted command: its parsed response, the raw reply and the id used.
#[derive(Debug, Clone)]
pub struct Completed<R> {
    /// The parsed response.
    pub response: R,
    /// The reply line.
    pub reply: Reply,
    /// The message id it went out with.
    pub id: u8,
}

/// Input that could not be used.
struct Damage {
    /// A line cut short by the start of another.
    torn: bool,
    /// What it was, for error messages.
    text: String,
}

enum WaitError {
    Lost { detail: String },
    Reset,
    Fault(LinkFault),
    Closed,
    Io(std::io::Error),
}

/// The wire line of `cmd` under message id `id`.
fn request_line<C: Command>(cmd: &C, id: u8) -> String {
    Request::new(cmd.device(), cmd.axis(), Some(id), cmd.words()).encode()
}

/// `pose` with wire axis `axis` (1–4) at `deg`.
fn with_axis(pose: Pose, axis: u8, deg: f64) -> Pose {
    let mut a = pose.as_array();
    if let Some(slot) = a.get_mut(usize::from(axis.saturating_sub(1))) {
        *slot = deg;
    }
    Pose::from_array(a)
}

/// What makes the link unusable, seen among unsolicited lines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LinkFault {
    /// This device sent more than [`ALERT_FLOOD`] alerts.
    Flood(u8),
    /// The instrument serves another host (`INUSE` alert) and closes this link.
    InUse,
}

impl LinkFault {
    fn error(self, command: &str) -> DriverError {
        let command = command.to_string();
        match self {
            LinkFault::Flood(device) => DriverError::AlertFlood { command, device },
            LinkFault::InUse => DriverError::InUse { command },
        }
    }
}

/// A driver for one GSP instrument over transport `T`.
pub struct Driver<T> {
    io: FramedIo<T>,
    cfg: DriverConfig,
    next_id: u8,
    alerts: VecDeque<Alert>,
    reset_seen: bool,
    homed: bool,
    /// Where the axes are known to be (after a finished move or a read-back).
    at: Option<Pose>,
    /// The id, time limit and target of a motion started without waiting.
    started: Option<(u8, Duration, Pose)>,
    /// Alerts filed since the current command or wait began.
    alerts_filed: usize,
    /// Set once a line shows the link cannot be used.
    fault: Option<LinkFault>,
    stats: LinkStats,
}

impl<T: Transport> Driver<T> {
    /// A driver with the default policy.
    pub fn new(transport: T) -> Self {
        Self::with_config(transport, DriverConfig::default())
    }

    /// A driver with the given policy.
    pub fn with_config(transport: T, cfg: DriverConfig) -> Self {
        Driver {
            io: FramedIo::new(transport, DEVICE_STARTS),
            cfg,
            next_id: 0,
            alerts: VecDeque::new(),
            reset_seen: false,
            homed: false,
            at: None,
            started: None,
            alerts_filed: 0,
            fault: None,
            stats: LinkStats::default(),
        }
    }

    /// What the link has coped with so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// The policy in force.
    pub fn config(&self) -> &DriverConfig {
        &self.cfg
    }

    /// Unsolicited alerts waiting to be claimed (at most [`ALERT_QUEUE`]).
    pub fn queued_alerts(&self) -> usize {
        self.alerts.len()
    }

    /// Gives back the transport.
    pub fn into_transport(self) -> T {
        self.io.into_inner()
    }

    fn take_id(&mut self) -> u8 {
        self.next_id = self.next_id % 99 + 1;
        self.next_id
    }

    /// Polls the read side once: a frame that has already arrived, or nothing.
    async fn read_now(&mut self) -> Option<std::io::Result<Option<Frame>>> {
        let fut = self.io.read_frame();
        let mut fut = std::pin::pin!(fut);
        std::future::poll_fn(|cx| match fut.as_mut().poll(cx) {
            Poll::Ready(r) => Poll::Ready(Some(r)),
            Poll::Pending => Poll::Ready(None),
        })
        .await
    }

    /// Files one device line that is not the awaited reply. Returns true if it
    /// announces a reset.
    fn file_unsolicited(&mut self, msg: DeviceMessage) -> bool {
        match msg {
            DeviceMessage::Alert(a) if a.data == "RESET" => true,
            DeviceMessage::Alert(a) if a.data == "INUSE" => {
                self.fault = Some(LinkFault::InUse);
                false
            }
            DeviceMessage::Alert(a) => {
                self.alerts_filed += 1;
                if self.alerts_filed > ALERT_FLOOD {
                    self.fault = Some(LinkFault::Flood(a.device));
                }
                if self.alerts.len() >= ALERT_QUEUE
                    && let Some(old) = self.alerts.pop_front()
                {
                    let device = old.device;
                    let dropped = DeviceMessage::Alert(old).encode();
                    tracing::warn!(device, dropped = %dropped.trim_end(), "alert queue full; dropped the oldest alert");
                }
                self.alerts.push_back(a);
                false
            }
            DeviceMessage::Info(i) if i.id.is_none() && i.text.starts_with("BOOT") => true,
            DeviceMessage::Info(_) | DeviceMessage::Reply(_) => {
                self.stats.stale += 1;
                false
            }
        }
    }

    /// The error for a [`LinkFault`] seen during `command`, if one was.
    fn link_fault(&mut self, command: &str) -> Option<DriverError> {
        self.fault.take().map(|f| f.error(command))
    }

    /// Decodes a frame; what could not be used is described as [`Damage`].
    fn classify(&mut self, frame: Frame) -> Result<DeviceMessage, Damage> {
        match frame {
            Frame::Noise { kind, bytes } => {
                self.stats.noise += 1;
                Err(Damage {
                    torn: kind == NoiseKind::Torn,
                    text: format!("{kind} input {:?}", String::from_utf8_lossy(&bytes)),
                })
            }
            Frame::Line(line) => match DeviceMessage::decode(&line) {
                Ok(m) => Ok(m),
                Err(e) => {
                    self.stats.garbled += 1;
                    tracing::debug!(%line, error = %e, "discarded a damaged line");
                    Err(Damage {
                        torn: false,
                        text: format!("damaged line {line:?} ({e})"),
                    })
                }
            },
        }
    }

    /// After a reset is seen, takes in what arrived with it (banner and `RESET`
    /// alert come together), so one reset is reported once.
    async fn absorb_reset(&mut self) {
        while self.fault.is_none()
            && let Some(Ok(Some(frame))) = self.read_now().await
        {
            if let Ok(m) = self.classify(frame) {
                let _ = self.file_unsolicited(m);
            }
        }
        self.reset_seen = false;
        self.homed = false;
        self.at = None;
    }

    /// Drops input that arrived before a command is sent (alerts are kept).
    async fn flush_stale(&mut self) {
        while self.fault.is_none()
            && let Some(Ok(Some(frame))) = self.read_now().await
        {
            if let Ok(m) = self.classify(frame)
                && self.file_unsolicited(m)
            {
                self.reset_seen = true;
            }
        }
    }

    async fn await_reply(&mut self, id: u8, device: u8, multi_line: bool) -> Result<(Reply, Vec<Info>), WaitError> {
        let mut deadline = Instant::now() + self.cfg.reply_timeout;
        let mut info = Vec::new();
        let mut damage = String::new();
        loop {
            let frame = match tokio::time::timeout_at(deadline, self.io.read_frame()).await {
                Err(_) => return Err(WaitError::Lost { detail: damage }),
                Ok(Err(e)) => return Err(WaitError::Io(e)),
                Ok(Ok(None)) => return Err(WaitError::Closed),
                Ok(Ok(Some(f))) => f,
            };
            let msg = match self.classify(frame) {
                Ok(m) => m,
                Err(d) if multi_line && info.is_empty() && d.torn => {
                    // The torn end of an earlier message, cut off by our first line: not our damage.
                    tracing::debug!(what = %d.text, "dropped the torn end of an earlier message");
                    continue;
                }
                Err(d) => {
                    damage = d.text;
                    // Our reply may have been the damaged line: do not wait the full time-out.
                    deadline = deadline.min(Instant::now() + self.cfg.garble_grace);
                    continue;
                }
            };
            match msg {
                DeviceMessage::Reply(r) if r.id == Some(id) && r.device == device => {
                    if r.device == GONIO && self.homed && r.warning == Some(Warning::WH) {
                        return Err(WaitError::Reset);
                    }
                    if multi_line && !damage.is_empty() {
                        // Part of the data was lost: the whole fetch is asked again.
                        return Err(WaitError::Lost { detail: damage });
                    }
                    return Ok((r, info));
                }
                DeviceMessage::Info(i) if i.id == Some(id) && i.device == device => info.push(i),
                other => {
                    if self.file_unsolicited(other) {
                        return Err(WaitError::Reset);
                    }
                    if let Some(f) = self.fault.take() {
                        return Err(WaitError::Fault(f));
                    }
                }
            }
        }
    }

    /// Sends `cmd` and returns its parsed response, retrying per its [`Retry`] class.
    pub async fn execute<C: Command>(&mut self, cmd: &C) -> Result<Completed<C::Response>, DriverError> {
        let mut id = self.take_id();
        let mut line = request_line(cmd, id);
        let mut shown = line.trim_end().to_string();
        self.stats.commands += 1;
        self.alerts_filed = 0;
        let mut attempts = 0;
        let mut fresh = true;
        loop {
            attempts += 1;
            self.flush_stale().await;
            if let Some(e) = self.link_fault(&shown) {
                return Err(e);
            }
            if self.reset_seen {
                self.absorb_reset().await;
                return Err(DriverError::DeviceReset { command: shown });
            }
            if fresh {
                // Alerts still queued under this id belong to its previous use (ids cycle).
                let tag = format!("{id:02}");
                self.alerts
                    .retain(|a| !(a.device == cmd.device() && a.data.split_whitespace().next() == Some(tag.as_str())));
                fresh = false;
            }
            if let Err(source) = self.io.write_all(line.as_bytes()).await {
                return Err(DriverError::Io { command: shown, source });
            }
            let lost = match self.await_reply(id, cmd.device(), cmd.multi_line()).await {
                Ok((reply, info)) => {
                    if !reply.accepted {
                        match reply.rejection() {
                            Some(Rejection::BadCrc) if attempts <= self.cfg.retries => {
                                self.stats.retries += 1;
                                continue;
                            }
                            reason => {
                                return Err(DriverError::Rejected {
                                    command: shown,
                                    reason: reason.unwrap_or(Rejection::BadCommand),
                                    reply: DeviceMessage::Reply(reply).encode().trim_end().to_string(),
                                });
                            }
                        }
                    }
                    match cmd.parse(&reply, &info) {
                        Ok(response) => return Ok(Completed { response, reply, id }),
                        // Multi-line data that does not hang together lost a line on the way: ask again.
                        Err(source) if cmd.multi_line() && attempts <= self.cfg.retries => {
                            tracing::debug!(command = %shown, %source, "incomplete multi-line reply; asking again");
                            self.stats.retries += 1;
                            continue;
                        }
                        Err(source) => return Err(DriverError::BadResponse { command: shown, source }),
                    }
                }
                Err(WaitError::Reset) => {
                    self.absorb_reset().await;
                    return Err(DriverError::DeviceReset { command: shown });
                }
                Err(WaitError::Fault(f)) => return Err(f.error(&shown)),
                Err(WaitError::Closed) => return Err(DriverError::Closed { command: shown }),
                Err(WaitError::Io(source)) => {
                    return Err(DriverError::Io { command: shown, source });
                }
                Err(WaitError::Lost { detail }) => detail,
            };
            if attempts > self.cfg.retries {
                return Err(DriverError::Timeout {
                    command: shown,
                    per_attempt: self.cfg.reply_timeout,
                    attempts,
                    detail: lost,
                });
            }
            self.stats.retries += 1;
            tracing::debug!(command = %shown, attempt = attempts, "reply lost; asking again");
            // Queries, settings and actions go out again under the same id (the device
            // answers a repeat from its last reply); a motion is read back first.
            if cmd.retry() == Retry::Motion
                && let Some(motion) = cmd.motion()
            {
                // Never send a move twice blindly: read back first. If the axes
                // are moving or already there, the move was taken.
                let (state, pose) = self.read_back().await?;
                let taken = matches!(state, AxisState::Moving | AxisState::Homing | AxisState::Settling)
                    || (state == AxisState::Ready && (motion == Motion::Home || motion.reached(&pose, 0.05)));
                if taken {
                    if state == AxisState::Ready {
                        // Already finished: its completion alert may be lost, so do not wait for it.
                        self.alerts.push_back(Alert {
                            device: cmd.device(),
                            axis: cmd.axis(),
                            busy: false,
                            warning: None,
                            data: format!("{id:02}"),
                        });
                    }
                    let reply = Reply {
                        device: cmd.device(),
                        axis: cmd.axis(),
                        id: Some(id),
                        accepted: true,
                        busy: state != AxisState::Ready,
                        warning: None,
                        data: "0".into(),
                    };
                    return match cmd.parse(&reply, &[]) {
                        Ok(response) => Ok(Completed { response, reply, id }),
                        Err(source) => Err(DriverError::BadResponse { command: shown, source }),
                    };
                }
                // Not taken: a new attempt under a new id.
                id = self.take_id();
                line = request_line(cmd, id);
                shown = line.trim_end().to_string();
                fresh = true;
            }
        }
    }

    async fn read_back(&mut self) -> Result<(AxisState, Pose), DriverError> {
        let state = Box::pin(self.execute(&GetAxisStatus { axis: 0 })).await?.response;
        let pose = Box::pin(self.execute(&GetPositions)).await?.response;
        tracing::debug!(?state, ?pose, "read back before re-issuing a move");
        Ok((state, pose))
    }

    fn take_alert(&mut self, device: u8, id: u8) -> Option<Alert> {
        let want = format!("{id:02}");
        let pos = self
            .alerts
            .iter()
            .position(|a| a.device == device && a.data.split_whitespace().next() == Some(want.as_str()))?;
        self.alerts.remove(pos)
    }

    /// Waits for the completion alert of command `id` on `device`, polling its
    /// status when no alert comes.
    async fn wait_done(&mut self, device: u8, id: u8, what: &str, limit: Duration) -> Result<Alert, DriverError> {
        let give_up = Instant::now() + limit;
        let mut next_poll = Instant::now() + self.cfg.poll_after;
        self.alerts_filed = 0;
        loop {
            if let Some(a) = self.take_alert(device, id) {
                return Ok(a);
            }
            if self.reset_seen {
                self.absorb_reset().await;
                return Err(DriverError::DeviceReset {
                    command: what.to_string(),
                });
            }
            let until = next_poll.min(give_up);
            match tokio::time::timeout_at(until, self.io.read_frame()).await {
                Ok(Ok(Some(frame))) => {
                    if let Ok(m) = self.classify(frame)
                        && self.file_unsolicited(m)
                    {
                        self.reset_seen = true;
                    }
                    if let Some(e) = self.link_fault(what) {
                        return Err(e);
                    }
                }
                Ok(Ok(None)) => {
                    return Err(DriverError::Closed {
                        command: what.to_string(),
                    });
                }
                Ok(Err(source)) => {
                    return Err(DriverError::Io {
                        command: what.to_string(),
                        source,
                    });
                }
                Err(_) if Instant::now() >= give_up => {
                    return Err(DriverError::WaitTimeout {
                        what: what.to_string(),
                        after: limit,
                    });
                }
                Err(_) => {
                    self.stats.polls += 1;
                    let (done, warning) = if device == GONIO {
                        let c = self.execute(&GetAxisStatus { axis: 0 }).await?;
                        (
                            !matches!(c.response, AxisState::Moving | AxisState::Homing | AxisState::Settling),
                            c.reply.warning,
                        )
                    } else {
                        let c = self.execute(&GetSpectroStatus).await?;
                        (c.response == SpectroState::Ready, c.reply.warning)
                    };
                    if done {
                        // The alert was lost; make one up from what the poll saw.
                        return Ok(Alert {
                            device,
                            axis: 0,
                            busy: false,
                            warning,
                            data: format!("{id:02}"),
                        });
                    }
                    next_poll = Instant::now() + self.cfg.poll_after;
                }
            }
        }
    }

    /// How long `motion` may take before it is given up: its expected duration
    /// at the instrument's timing from where the axes are known to be (from
    /// anywhere in the travel if that is unknown, and always for homing, whose
    /// end pose is the device's business), half again, plus the margin.
    pub fn motion_limit(&self, motion: Motion) -> Duration {
        let t = &self.cfg.motion;
        // The longest arm travel and half a turn of the sample.
        let anywhere = move_time(t, &[0.0; 4], &[0.0, RCV_TRAVEL.1 - RCV_TRAVEL.0, 0.0, 180.0]);
        let expected = match (self.at, motion) {
            (Some(from), Motion::Geometry(to)) => move_time(t, &from.as_array(), &to.as_array()),
            (Some(from), Motion::Axis(axis, deg)) => {
                move_time(t, &from.as_array(), &with_axis(from, axis, deg).as_array())
            }
            _ => anywhere,
        };
        Duration::from_secs_f64(expected * 1.5) + self.cfg.motion_margin
    }

    async fn finish_motion(&mut self, what: String, id: u8, limit: Duration) -> Result<(), DriverError> {
        // Until it ends well, where the axes stop is not known.
        self.at = None;
        let alert = self.wait_done(GONIO, id, &what, limit).await?;
        if alert.warning == Some(Warning::WL) {
            let axis = alert
                .data
                .split_whitespace()
                .nth(1)
                .and_then(|a| a.parse().ok())
                .unwrap_or(0);
            return Err(DriverError::LimitHit { command: what, axis });
        }
        if alert.warning == Some(Warning::NI) {
            return Err(DriverError::Interrupted { command: what });
        }
        Ok(())
    }

    /// `get id` of a device.
    pub async fn identify(&mut self, device: u8) -> Result<Identity, DriverError> {
        Ok(self.execute(&GetId { device }).await?.response)
    }

    /// Homes every axis and waits until it is done.
    pub async fn home(&mut self) -> Result<(), DriverError> {
        let limit = self.motion_limit(Motion::Home);
        let c = self.execute(&Home).await?;
        self.finish_motion("home".into(), c.id, limit).await?;
        self.homed = true;
        Ok(())
    }

    /// Moves one axis (1–4) to `deg` and waits until it has settled.
    pub async fn move_axis(&mut self, axis: u8, deg: f64) -> Result<(), DriverError> {
        let cmd = MoveAbs { axis, deg };
        let limit = self.motion_limit(Motion::Axis(axis, deg));
        let from = self.at;
        let c = self.execute(&cmd).await?;
        self.finish_motion(format!("move axis {axis} to {deg}°"), c.id, limit)
            .await?;
        self.at = from.map(|p| with_axis(p, axis, deg));
        Ok(())
    }

    /// Moves all four axes together to `pose` and waits until they have settled.
    pub async fn move_to(&mut self, pose: Pose) -> Result<(), DriverError> {
        let limit = self.motion_limit(Motion::Geometry(pose));
        let c = self.execute(&MoveGeometry(pose)).await?;
        self.finish_motion(format!("move to {pose}"), c.id, limit).await?;
        self.at = Some(pose);
        Ok(())
    }

    /// Starts a move to `pose` without waiting; returns the id whose alert ends it.
    pub async fn start_move(&mut self, pose: Pose) -> Result<u8, DriverError> {
        let limit = self.motion_limit(Motion::Geometry(pose));
        let id = self.execute(&MoveGeometry(pose)).await?.id;
        self.started = Some((id, limit, pose));
        Ok(id)
    }

    /// Waits for the motion started by command `id`.
    pub async fn wait_motion(&mut self, id: u8) -> Result<(), DriverError> {
        let (limit, target) = match self.started.take() {
            Some((started, limit, pose)) if started == id => (limit, Some(pose)),
            // Not started here: a motion from anywhere, which homing's limit is.
            _ => (self.motion_limit(Motion::Home), None),
        };
        self.finish_motion(format!("motion of command {id:02}"), id, limit)
            .await?;
        self.at = target;
        Ok(())
    }

    /// Stops all axes.
    pub async fn stop(&mut self) -> Result<(), DriverError> {
        self.execute(&Stop { axis: 0 }).await.map(|_| ())
    }

    /// Read-back positions of all axes.
    pub async fn positions(&mut self) -> Result<Pose, DriverError> {
        let pose = self.execute(&GetPositions).await?.response;
        self.at = Some(pose);
        Ok(pose)
    }

    /// State of one goniometer axis (0 = all).
    pub async fn status(&mut self, axis: u8) -> Result<AxisState, DriverError> {
        Ok(self.execute(&GetAxisStatus { axis }).await?.response)
    }

    /// Error word of one axis (0 = all ORed).
    pub async fn error_word(&mut self, axis: u8) -> Result<ErrorWord, DriverError> {
        Ok(self.execute(&GetError { axis }).await?.response)
    }

    /// Switches the lamp on (or off).
    pub async fn lamp(&mut self, on: bool) -> Result<(), DriverError> {
        if on {
            self.execute(&LampOn).await.map(|_| ())
        } else {
            self.execute(&LampOff).await.map(|_| ())
        }
    }

    /// The lamp's state.
    pub async fn lamp_state(&mut self) -> Result<LampState, DriverError> {
        Ok(self.execute(&GetLamp).await?.response)
    }

    /// Waits until the lamp is warm, asking every `lamp_poll`; fails on a lamp fault.
    pub async fn wait_lamp_ready(&mut self, limit: Duration) -> Result<(), DriverError> {
        self.wait_lamp_ready_or(limit, |_| {}, || false).await.map(|_| ())
    }

    /// [`Driver::wait_lamp_ready`], telling `each` the seconds of warm-up left at
    /// every answer, and ending the wait early, with `Ok(false)`, as soon as `stop`
    /// says so (it is asked every [`STOP_CHECK`] between polls). `Ok(true)`: warm.
    pub async fn wait_lamp_ready_or(
        &mut self,
        limit: Duration,
        mut each: impl FnMut(f64),
        stop: impl Fn() -> bool,
    ) -> Result<bool, DriverError> {
        let give_up = Instant::now() + limit;
        loop {
            match self.lamp_state().await? {
                LampState::Ready => return Ok(true),
                LampState::Fault => {
                    return Err(DriverError::LampFault {
                        command: "get lamp".into(),
                    });
                }
                LampState::Off => {
                    return Err(DriverError::Rejected {
                        command: "get lamp".into(),
                        reason: Rejection::LampOff,
                        reply: "OFF".into(),
                    });
                }
                LampState::Warmup(left) => {
                    each(left);
                    if stop() {
                        return Ok(false);
                    }
                    if Instant::now() >= give_up {
                        return Err(DriverError::WaitTimeout {
                            what: "lamp warm-up".into(),
                            after: limit,
                        });
                    }
                    let step = self.cfg.lamp_poll.min(Duration::from_secs_f64(left.max(0.001)));
                    let next = Instant::now() + step.min(give_up.saturating_duration_since(Instant::now()));
                    while Instant::now() < next {
                        tokio::time::sleep_until(next.min(Instant::now() + STOP_CHECK)).await;
                        if stop() {
                            return Ok(false);
                        }
                    }
                }
            }
        }
    }

    /// Opens or closes the shutter.
    pub async fn shutter(&mut self, open: bool) -> Result<(), DriverError> {
        self.execute(&Shutter { open }).await.map(|_| ())
    }

    /// Slides the sample or the white standard into the beam.
    pub async fn holder(&mut self, slot: HolderSlot) -> Result<(), DriverError> {
        self.execute(&Holder(slot)).await.map(|_| ())
    }

    /// Sets a device setting.
    pub async fn set(&mut self, device: u8, axis: u8, name: &str, value: impl ToString) -> Result<(), DriverError> {
        let cmd = Set {
            device,
            axis,
            name: name.to_string(),
            value: value.to_string(),
        };
        self.execute(&cmd).await.map(|_| ())
    }

    /// Reads a device setting (raw data field).
    pub async fn get(&mut self, device: u8, axis: u8, name: &str) -> Result<String, DriverError> {
        let cmd = crate::protocol::command::Get {
            device,
            axis,
            name: name.to_string(),
        };
        Ok(self.execute(&cmd).await?.response)
    }

    /// Sets integration time (ms), averages and gain range.
    pub async fn set_exposure(&mut self, int_ms: u32, avg: u32, range: u8) -> Result<(), DriverError> {
        self.set(SPECTRO, 0, "int", int_ms).await?;
        self.set(SPECTRO, 0, "avg", avg).await?;
        self.set(SPECTRO, 0, "range", range).await
    }

    /// Starts a scan; returns its id.
    pub async fn start_scan(&mut self) -> Result<u8, DriverError> {
        Ok(self.execute(&StartScan).await?.id)
    }

    /// Waits for scan `id` to finish; `nominal` is its expected duration.
    pub async fn wait_scan(&mut self, id: u8, nominal: Duration) -> Result<Option<Warning>, DriverError> {
        let limit = nominal + self.cfg.scan_margin;
        Ok(self
            .wait_done(SPECTRO, id, &format!("scan {id:02}"), limit)
            .await?
            .warning)
    }

    /// Fetches the last completed scan.
    pub async fn fetch_scan(&mut self) -> Result<Scan, DriverError> {
        Ok(self.execute(&FetchScan).await?.response)
    }

    /// Takes one scan with the current exposure and returns it: scan, wait, fetch.
    pub async fn scan(&mut self, nominal: Duration) -> Result<Scan, DriverError> {
        let id = self.start_scan().await?;
        self.wait_scan(id, nominal).await?;
        self.fetch_scan_of(id).await
    }

    /// Takes one scan and, once its exposure has ended unsaturated and without
    /// a lamp fault, starts the move to `next` before fetching it, so the axes
    /// travel while the spectrum crosses the link. Returns the scan and
    /// whether the move was started ([`Driver::wait_started_move`] waits for it).
    pub async fn scan_then_start_move(&mut self, nominal: Duration, next: Pose) -> Result<(Scan, bool), DriverError> {
        let id = self.start_scan().await?;
        let warning = self.wait_scan(id, nominal).await?;
        let clean = !matches!(warning, Some(Warning::WS | Warning::FL));
        if clean {
            self.start_move(next).await?;
        }
        Ok((self.fetch_scan_of(id).await?, clean))
    }

    /// Waits for the move [`Driver::start_move`] started, if one is under way.
    pub async fn wait_started_move(&mut self) -> Result<(), DriverError> {
        match self.started {
            Some((id, _, _)) => self.wait_motion(id).await,
            None => Ok(()),
        }
    }

    /// Fetches scan `id`, the one just taken, refusing another's and a lamp fault.
    async fn fetch_scan_of(&mut self, id: u8) -> Result<Scan, DriverError> {
        let scan = self.fetch_scan().await?;
        if scan.scan_id != id {
            return Err(DriverError::BadResponse {
                command: "get scan".into(),
                source: crate::protocol::command::ResponseError {
                    data: format!("scan={:02}", scan.scan_id),
                    reason: "the scan just taken",
                },
            });
        }
        if scan.warning == Some(Warning::FL) {
            return Err(DriverError::LampFault {
                command: "get scan".into(),
            });
        }
        Ok(scan)
    }

    /// The spectrometer's wavelength grid.
    pub async fn wavelengths(&mut self) -> Result<Wavelengths, DriverError> {
        Ok(self.execute(&GetWavelengths).await?.response)
    }

    /// Detector temperature, °C.
    pub async fn temperature(&mut self) -> Result<f64, DriverError> {
        Ok(self.execute(&GetTemperature).await?.response)
    }

    /// True once homed through this driver (and no reset seen since).
    pub fn is_homed(&self) -> bool {
        self.homed
    }
}

#[cfg(test)]
mod tests;
