//! The Zaber ASCII driver: a chain of Zaber devices on one port, as a
//! [`MotionController`].
//!
//! Every command carries a message id (unless switched off) and replies with
//! another id are dropped; with checksums on, commands carry `:CC` and, once
//! a device has been told `set comm.checksum 1` (by [`identify`]), its replies
//! must carry a matching one. A lost or damaged reply is asked for again:
//! queries at once, a move only after reading back status and position (a
//! busy axis, or one already at the target, took it), so a move is never
//! doubled. Completion is polled (`/D A` until `IDLE`) or awaited as an alert
//! with polling as the fallback; the warning flags then decide: faults and
//! `WL` stop the sweep, `WR` on an axis this driver homed means the device
//! reset, `NI` after this driver's own stop is expected. Flags it has dealt
//! with are cleared (`warnings clear`).
//!
//! [`identify`]: MotionController::identify

use std::collections::HashSet;
use std::time::Duration;

use tokio::time::{Instant, sleep, timeout, timeout_at};

use super::{AxisAddr, DeviceError, MotionController};
use crate::protocol::codec::{DEVICE_STARTS, Frame, FramedIo};
use crate::protocol::zaber::{Alert, Command, DeviceLine, Flag, Reply, Status, parse_warning_list};
use crate::transport::Transport;

/// How the driver learns that a motion has finished.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Completion {
    /// Poll `/D A` until `IDLE`.
    Polling,
    /// Switch alerts on (`set comm.alert 1`) and wait for `!DD A IDLE`,
    /// polling when none comes within [`ZaberOptions::alert_wait`].
    Alerts,
}

/// How the driver talks to the chain.
#[derive(Debug, Clone, PartialEq)]
pub struct ZaberOptions {
    /// Send message ids and drop replies with another.
    pub message_ids: bool,
    /// Send checksums, and require them on replies once the device sends them.
    pub checksums: bool,
    /// Polling or alerts.
    pub completion: Completion,
    /// Time allowed for one reply.
    pub reply_timeout: Duration,
    /// Attempts after the first when a reply is lost or damaged.
    pub retries: u32,
    /// Time between status polls of a moving axis.
    pub poll_interval: Duration,
    /// With alerts, how long to wait for one before polling.
    pub alert_wait: Duration,
    /// Time a device needs to reboot after `system reset` before it hears commands.
    pub reboot_wait: Duration,
    /// Device numbers the profile expects, asked for directly if a broadcast misses them.
    pub devices: Vec<u8>,
}

impl Default for ZaberOptions {
    fn default() -> Self {
        ZaberOptions {
            message_ids: true,
            checksums: false,
            completion: Completion::Polling,
            // Zaber devices answer within milliseconds at 115200 baud.
            reply_timeout: Duration::from_millis(300),
            retries: 6,
            poll_interval: Duration::from_millis(50),
            alert_wait: Duration::from_secs(1),
            reboot_wait: Duration::from_millis(500),
            devices: Vec::new(),
        }
    }
}

/// What one attempt at a command brought.
enum Attempt {
    Reply(Reply),
    Lost,
    Damaged { line: String, why: String },
}

/// A Zaber ASCII chain over transport `T`.
pub struct Zaber<T> {
    name: String,
    io: FramedIo<T>,
    opts: ZaberOptions,
    next_id: u8,
    /// Axes homed by this driver since it started or since their device reset (axis 0: every axis).
    homed: HashSet<(u8, u8)>,
    /// Axes whose homing has started and not yet been seen to finish.
    homing: HashSet<(u8, u8)>,
    /// Axes this driver stopped, whose NI is expected.
    stopped: HashSet<(u8, u8)>,
    /// Devices told to send checksums.
    checked: HashSet<u8>,
    alerts: Vec<Alert>,
}

fn key(a: AxisAddr) -> (u8, u8) {
    (a.device, a.axis)
}

fn place(a: AxisAddr) -> String {
    if a.axis == 0 {
        format!("device {} (whole device)", a.device)
    } else {
        format!("device {} axis {}", a.device, a.axis)
    }
}

impl<T: Transport> Zaber<T> {
    /// A driver for the controller the profile calls `name`, over `transport`.
    pub fn new(name: impl Into<String>, transport: T, opts: ZaberOptions) -> Zaber<T> {
        Zaber {
            name: name.into(),
            io: FramedIo::new(transport, DEVICE_STARTS),
            opts,
            next_id: 0,
            homed: HashSet::new(),
            homing: HashSet::new(),
            stopped: HashSet::new(),
            checked: HashSet::new(),
            alerts: Vec::new(),
        }
    }

    /// Gives back the transport.
    pub fn into_transport(self) -> T {
        self.io.into_inner()
    }

    fn take_id(&mut self) -> Option<u8> {
        if !self.opts.message_ids {
            return None;
        }
        self.next_id = self.next_id % 99 + 1;
        Some(self.next_id)
    }

    fn is_homed(&self, a: AxisAddr) -> bool {
        self.homed.contains(&key(a)) || self.homed.contains(&(a.device, 0))
    }

    /// Drops queued alerts `a`'s next motion would be confused by.
    fn drop_alerts(&mut self, a: AxisAddr) {
        self.alerts
            .retain(|al| !(al.device == a.device && (a.axis == 0 || al.axis == a.axis)));
    }

    fn forget_device(&mut self, device: u8) {
        self.homed.retain(|k| k.0 != device);
        self.homing.retain(|k| k.0 != device);
        self.stopped.retain(|k| k.0 != device);
        self.alerts.retain(|a| a.device != device);
    }

    fn io_error(&self, command: &str, source: std::io::Error) -> DeviceError {
        DeviceError::Io {
            device: self.name.clone(),
            command: command.to_string(),
            source,
        }
    }

    fn eof(&self, command: &str) -> DeviceError {
        self.io_error(
            command,
            std::io::Error::new(std::io::ErrorKind::UnexpectedEof, "the port closed"),
        )
    }

    fn fault(&self, command: &str, fault: String) -> DeviceError {
        DeviceError::Fault {
            device: self.name.clone(),
            command: command.to_string(),
            fault,
        }
    }

    fn reset(&self, command: &str) -> DeviceError {
        DeviceError::Reset {
            device: self.name.clone(),
            command: command.to_string(),
        }
    }

    /// Files an unsolicited line (alerts are kept for waits).
    fn file(&mut self, line: DeviceLine) {
        if let DeviceLine::Alert(a) = line {
            self.alerts.push(a);
        }
    }

    /// Drops input already waiting (keeping alerts), so a late reply cannot pass for the next one.
    async fn flush(&mut self) {
        while let Ok(Ok(Some(frame))) = timeout(Duration::ZERO, self.io.read_frame()).await {
            if let Frame::Line(l) = frame
                && let Ok(line) = DeviceLine::decode(&l)
            {
                self.file(line);
            }
        }
    }

    /// Sends `line` and waits for the reply of `device`/`axis` with `id`.
    async fn attempt(&mut self, cmd: &Command, line: &str) -> Result<Attempt, DeviceError> {
        self.flush().await;
        let shown = line.trim_end();
        self.io
            .write_all(line.as_bytes())
            .await
            .map_err(|e| self.io_error(shown, e))?;
        let deadline = Instant::now() + self.opts.reply_timeout;
        loop {
            let frame = match timeout_at(deadline, self.io.read_frame()).await {
                Err(_) => return Ok(Attempt::Lost),
                Ok(Err(e)) => return Err(self.io_error(shown, e)),
                Ok(Ok(None)) => return Err(self.eof(shown)),
                Ok(Ok(Some(f))) => f,
            };
            let Frame::Line(text) = frame else { continue };
            match DeviceLine::decode(&text) {
                Err(why) => {
                    return Ok(Attempt::Damaged {
                        line: text,
                        why: why.to_string(),
                    });
                }
                Ok(DeviceLine::Reply(r)) => {
                    let ours = (cmd.device == 0 || r.device == cmd.device)
                        && r.axis == cmd.axis_or_device()
                        && (!self.opts.message_ids || r.id == cmd.id);
                    if !ours {
                        continue;
                    }
                    if self.opts.checksums && self.checked.contains(&r.device) && !text.contains(':') {
                        return Ok(Attempt::Damaged {
                            line: text,
                            why: "no checksum, though the device was told to send one".into(),
                        });
                    }
                    return Ok(Attempt::Reply(r));
                }
                Ok(other) => self.file(other),
            }
        }
    }

    /// Sends `text` to `device`/`axis` (axis `None`: the device, without an
    /// axis field) and returns the accepted reply, retrying a lost or damaged
    /// one at once with the same line.
    async fn query(&mut self, device: u8, axis: Option<u8>, text: &str) -> Result<Reply, DeviceError> {
        let cmd = Command {
            device,
            axis,
            id: self.take_id(),
            text: text.to_string(),
        };
        let line = cmd.encode(self.opts.checksums);
        let shown = line.trim_end().to_string();
        let mut damaged = None;
        for _ in 0..=self.opts.retries {
            match self.attempt(&cmd, &line).await? {
                Attempt::Reply(r) => return self.accepted(&shown, r),
                Attempt::Lost => {}
                Attempt::Damaged { line, why } => damaged = Some((line, why)),
            }
        }
        Err(self.no_reply(&shown, damaged))
    }

    fn no_reply(&self, shown: &str, damaged: Option<(String, String)>) -> DeviceError {
        match damaged {
            Some((line, why)) => DeviceError::Malformed {
                device: self.name.clone(),
                command: shown.to_string(),
                reply: line,
                why: format!("{why} (no intact reply in {} attempts)", self.opts.retries + 1),
            },
            None => DeviceError::Timeout {
                device: self.name.clone(),
                command: shown.to_string(),
                per_attempt: self.opts.reply_timeout,
                attempts: self.opts.retries + 1,
            },
        }
    }

    /// `r` if the device accepted the command.
    fn accepted(&self, shown: &str, r: Reply) -> Result<Reply, DeviceError> {
        match r.rejection() {
            Some(why) => Err(DeviceError::Rejected {
                device: self.name.clone(),
                command: shown.to_string(),
                reason: format!("device {} axis {}: {why}", r.device, r.axis),
            }),
            None => Ok(r),
        }
    }

    /// Trusts an idle axis homed before this driver started (by an earlier
    /// `gonio home`, say) if the device lists no WR among its warnings: a
    /// stage keeps its reference until it loses power or resets. True if adopted.
    async fn adopt(&mut self, axis: AxisAddr) -> Result<bool, DeviceError> {
        let r = self.query(axis.device, Some(axis.axis), "warnings").await?;
        let referenced = r.status == Status::Idle && !r.data.split_whitespace().any(|w| w == "WR");
        if referenced {
            self.homed.insert(key(axis));
        }
        Ok(referenced)
    }

    /// A reset shows as WR on an axis this driver homed.
    fn check_reset(&mut self, a: AxisAddr, shown: &str, r: &Reply) -> Result<(), DeviceError> {
        let homed = if a.axis == 0 {
            self.homed.contains(&(a.device, 0))
        } else {
            self.is_homed(a)
        };
        if r.warning == Some(Flag::WR) && homed {
            self.forget_device(a.device);
            return Err(self.reset(shown));
        }
        Ok(())
    }

    /// Sends an arbitrary command to `axis` and returns the accepted reply
    /// (for settings and tools the role does not cover).
    pub async fn command(&mut self, axis: AxisAddr, text: &str) -> Result<Reply, DeviceError> {
        self.query(axis.device, Some(axis.axis), text).await
    }

    /// Every axis's position on `device` (`get pos` on axis 0), native units.
    pub async fn positions(&mut self, device: u8) -> Result<Vec<f64>, DeviceError> {
        let a = AxisAddr { device, axis: 0 };
        let r = self.query(device, Some(0), "get pos").await?;
        let shown = format!("/{device} 0 get pos");
        self.check_reset(a, &shown, &r)?;
        self.numbers(&shown, &r)
    }

    fn numbers(&self, shown: &str, r: &Reply) -> Result<Vec<f64>, DeviceError> {
        r.numbers()
            .map(|v| v.into_iter().map(|n| n as f64).collect())
            .map_err(|why| DeviceError::Malformed {
                device: self.name.clone(),
                command: shown.to_string(),
                reply: r.data.clone(),
                why: why.to_string(),
            })
    }

    /// Starts a relative move of `axis` by `delta` native units (retried like an absolute one).
    pub async fn move_rel(&mut self, axis: AxisAddr, delta: f64) -> Result<(), DeviceError> {
        let from = self.position(axis).await?;
        let target = (from + delta).round();
        self.start_motion(axis, &format!("move rel {}", delta.round() as i64), Some(target))
            .await
    }

    /// Sends a move to `target` (or, with `None`, a home), and on a lost or
    /// damaged reply reads back before sending it again: a second motion
    /// command would interrupt the first (NI).
    async fn start_motion(&mut self, axis: AxisAddr, text: &str, target: Option<f64>) -> Result<(), DeviceError> {
        self.stopped.remove(&key(axis));
        self.drop_alerts(axis);
        let mut damaged = None;
        let mut shown = String::new();
        for _ in 0..=self.opts.retries {
            let cmd = Command::new(axis.device, axis.axis, text).with_id(self.take_id());
            let line = cmd.encode(self.opts.checksums);
            shown = line.trim_end().to_string();
            match self.attempt(&cmd, &line).await? {
                Attempt::Reply(r) => {
                    let r = self.accepted(&shown, r)?;
                    // WR is what a homing starts from, not news.
                    if target.is_some() {
                        self.check_reset(axis, &shown, &r)?;
                    }
                    return Ok(());
                }
                Attempt::Lost => {}
                Attempt::Damaged { line, why } => damaged = Some((line, why)),
            }
            // Was it taken? A busy axis or one at the target says yes.
            let status = self.query(axis.device, Some(axis.axis), "").await?;
            if target.is_some() {
                self.check_reset(axis, &shown, &status)?;
            }
            if status.status == Status::Busy {
                return Ok(());
            }
            let Some(target) = target else {
                // A homing already over has cleared WR.
                if status.warning != Some(Flag::WR) {
                    return Ok(());
                }
                continue;
            };
            let pos = self.query(axis.device, Some(axis.axis), "get pos").await?;
            if self.numbers(&shown, &pos)?.first() == Some(&target) {
                return Ok(());
            }
        }
        Err(self.no_reply(&shown, damaged))
    }

    /// Waits for an alert from `axis`'s device (and axis) until `until`; true if one came.
    async fn wait_alert(&mut self, axis: AxisAddr, until: Instant) -> Result<bool, DeviceError> {
        let matches = |al: &Alert| al.device == axis.device && (axis.axis == 0 || al.axis == axis.axis);
        loop {
            if let Some(i) = self.alerts.iter().position(matches) {
                self.alerts.remove(i);
                return Ok(true);
            }
            let frame = match timeout_at(until, self.io.read_frame()).await {
                Err(_) => return Ok(false),
                Ok(Err(e)) => return Err(self.io_error("waiting for an alert", e)),
                Ok(Ok(None)) => return Err(self.eof("waiting for an alert")),
                Ok(Ok(Some(f))) => f,
            };
            if let Frame::Line(text) = frame
                && let Ok(line) = DeviceLine::decode(&text)
            {
                self.file(line);
            }
        }
    }

    /// Decides what the flags of a finished motion mean.
    async fn finish(&mut self, axis: AxisAddr, shown: &str, flag: Option<Flag>) -> Result<(), DeviceError> {
        let k = key(axis);
        let flags = match flag {
            None => Vec::new(),
            Some(f) if f.stops_sweep() || f == Flag::WR || f == Flag::NI => vec![f],
            // A lesser warning may hide WR or NI: read the whole list.
            Some(_) => {
                let r = self.query(axis.device, Some(axis.axis), "warnings").await?;
                parse_warning_list(&r.data).map_err(|why| DeviceError::Malformed {
                    device: self.name.clone(),
                    command: format!("/{} {} warnings", axis.device, axis.axis),
                    reply: r.data.clone(),
                    why: why.to_string(),
                })?
            }
        };
        if let Some(f) = flags.iter().find(|f| f.stops_sweep()) {
            self.homing.remove(&k);
            let fault = format!("{}: {f}", place(axis));
            // Reported here, so cleared: it would otherwise stop the next motion too.
            let _ = self.query(axis.device, Some(axis.axis), "warnings clear").await;
            return Err(self.fault(shown, fault));
        }
        if self.stopped.remove(&k) {
            // Its own stop: NI is expected, and an interrupted homing leaves the axis unhomed.
            // The reply shows one flag, and WR (an axis still unreferenced) hides
            // the NI beneath it, which would stop the next motion: cleared too.
            self.homing.remove(&k);
            if flags.contains(&Flag::NI) || flags.contains(&Flag::WR) {
                self.query(axis.device, Some(axis.axis), "warnings clear").await?;
            }
            return Ok(());
        }
        // A homing that ends without its reference was cut short by a reboot.
        if flags.contains(&Flag::WR) && (self.homing.contains(&k) || self.is_homed(axis)) {
            self.forget_device(axis.device);
            return Err(self.reset(shown));
        }
        if flags.contains(&Flag::NI) {
            let _ = self.query(axis.device, Some(axis.axis), "warnings clear").await;
            return Err(self.fault(
                shown,
                format!(
                    "{}: the motion was interrupted (NI) by something other than this driver",
                    place(axis)
                ),
            ));
        }
        if self.homing.remove(&k) {
            self.homed.insert(k);
        }
        Ok(())
    }
}

impl<T: Transport> MotionController for Zaber<T> {
    /// Asks every device on the chain for its `deviceid` with one broadcast
    /// (`/0 0 get deviceid`, collecting replies for one reply time-out, as the
    /// chain's length is unknown), asks the expected devices the broadcast
    /// missed directly; then sets up each device's checksums (first, so that
    /// the rest is checked) and alerts as the options say, and asks it for its
    /// `deviceid`, `system.serial` and `system.axiscount`.
    async fn identify(&mut self) -> Result<Vec<String>, DeviceError> {
        let cmd = Command::new(0, 0, "get deviceid").with_id(self.take_id());
        let line = cmd.encode(self.opts.checksums);
        let shown = line.trim_end().to_string();
        self.flush().await;
        self.io
            .write_all(line.as_bytes())
            .await
            .map_err(|e| self.io_error(&shown, e))?;
        let mut found: Vec<(u8, String)> = Vec::new();
        let deadline = Instant::now() + self.opts.reply_timeout;
        while let Ok(r) = timeout_at(deadline, self.io.read_frame()).await {
            let Some(frame) = r.map_err(|e| self.io_error(&shown, e))? else {
                return Err(self.eof(&shown));
            };
            let Frame::Line(text) = frame else { continue };
            match DeviceLine::decode(&text) {
                Ok(DeviceLine::Reply(r)) if (!self.opts.message_ids || r.id == cmd.id) && r.rejection().is_none() => {
                    if !found.iter().any(|(d, _)| *d == r.device) {
                        found.push((r.device, r.data));
                    }
                }
                Ok(other) => self.file(other),
                Err(_) => {}
            }
        }
        for d in self.opts.devices.clone() {
            if !found.iter().any(|(n, _)| *n == d) {
                let r = self.query(d, Some(0), "get deviceid").await?;
                found.push((d, r.data));
            }
        }
        if found.is_empty() {
            return Err(DeviceError::Timeout {
                device: self.name.clone(),
                command: shown,
                per_attempt: self.opts.reply_timeout,
                attempts: 1,
            });
        }
        found.sort();
        let mut lines = Vec::new();
        for (d, _) in found {
            // Checksums first, so that what follows is checked.
            if self.opts.checksums {
                self.query(d, Some(0), "set comm.checksum 1").await?;
                self.checked.insert(d);
            }
            let id = self.query(d, Some(0), "get deviceid").await?.data;
            let serial = self.query(d, Some(0), "get system.serial").await?.data;
            let axes = self.query(d, Some(0), "get system.axiscount").await?.data;
            if self.opts.completion == Completion::Alerts {
                self.query(d, Some(0), "set comm.alert 1").await?;
            }
            let noun = if axes == "1" { "axis" } else { "axes" };
            lines.push(format!("device {d:02}: deviceid {id}, serial {serial}, {axes} {noun}"));
        }
        Ok(lines)
    }

    async fn home(&mut self, axis: AxisAddr) -> Result<(), DeviceError> {
        let k = key(axis);
        if axis.axis == 0 {
            self.homed.retain(|h| h.0 != axis.device);
        } else {
            self.homed.remove(&k);
        }
        self.stopped.remove(&k);
        self.drop_alerts(axis);
        self.homing.insert(k);
        self.start_motion(axis, "home", None).await
    }

    async fn move_abs(&mut self, axis: AxisAddr, native: f64) -> Result<(), DeviceError> {
        // (A stage keeps its reference across hosts: see `adopt`.)
        let target = native.round();
        let text = format!("move abs {}", target as i64);
        if !self.is_homed(axis) && !self.adopt(axis).await? {
            return Err(self.fault(
                &text,
                format!(
                    "{} has not been homed since the driver started or the device reset: its positions mean nothing until it is",
                    place(axis)
                ),
            ));
        }
        self.start_motion(axis, &text, Some(target)).await
    }

    async fn wait_idle(&mut self, axis: AxisAddr, limit: Duration) -> Result<(), DeviceError> {
        let start = Instant::now();
        let deadline = start + limit;
        let shown = format!("/{} {}", axis.device, axis.axis);
        loop {
            if self.opts.completion == Completion::Alerts {
                let until = deadline.min(Instant::now() + self.opts.alert_wait);
                self.wait_alert(axis, until).await?;
            }
            let r = self.query(axis.device, Some(axis.axis), "").await?;
            if r.status == Status::Idle {
                return self.finish(axis, &shown, r.warning).await;
            }
            self.check_reset(axis, &shown, &r)?;
            if Instant::now() >= deadline {
                return Err(DeviceError::WaitTimeout {
                    device: self.name.clone(),
                    what: format!("{} to stop moving", place(axis)),
                    after: limit,
                });
            }
            if self.opts.completion == Completion::Polling {
                sleep(self.opts.poll_interval.min(deadline - Instant::now())).await;
            }
        }
    }

    async fn position(&mut self, axis: AxisAddr) -> Result<f64, DeviceError> {
        let shown = format!("/{} {} get pos", axis.device, axis.axis);
        let r = self.query(axis.device, Some(axis.axis), "get pos").await?;
        self.check_reset(axis, &shown, &r)?;
        if !self.is_homed(axis) && !self.adopt(axis).await? {
            return Err(self.fault(
                &shown,
                format!(
                    "{} has no reference position: home it before trusting its position",
                    place(axis)
                ),
            ));
        }
        match self.numbers(&shown, &r)?.as_slice() {
            [p] => Ok(*p),
            many => Err(DeviceError::Malformed {
                device: self.name.clone(),
                command: shown,
                reply: r.data.clone(),
                why: format!("{} positions, one per axis: address one axis", many.len()),
            }),
        }
    }

    async fn stop(&mut self, axis: AxisAddr) -> Result<(), DeviceError> {
        self.stopped.insert(key(axis));
        self.query(axis.device, Some(axis.axis), "stop").await?;
        Ok(())
    }

    /// `system reset` (a reboot), then a pause while the device restarts;
    /// every axis of the device is left to be homed.
    async fn recover(&mut self, axis: AxisAddr) -> Result<(), DeviceError> {
        self.query(axis.device, None, "system reset").await?;
        self.forget_device(axis.device);
        sleep(self.opts.reboot_wait).await;
        self.flush().await;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::mock::Script;

    const AX: AxisAddr = AxisAddr { device: 1, axis: 0 };
    const AX1: AxisAddr = AxisAddr { device: 1, axis: 1 };

    /// A driver over `t` that has homed device 1 axis 1.
    fn homed(
        t: crate::transport::mock::ScriptedTransport,
        opts: ZaberOptions,
    ) -> Zaber<crate::transport::mock::ScriptedTransport> {
        let mut z = Zaber::new("stages", t, opts);
        z.homed.insert((1, 1));
        z
    }

    fn plain() -> ZaberOptions {
        ZaberOptions {
            message_ids: false,
            ..ZaberOptions::default()
        }
    }

    #[tokio::test(start_paused = true)]
    async fn the_quoted_exchanges_byte_for_byte() {
        let (t, h) = Script::new()
            .expect("/1 0 home\n")
            .send("@01 0 OK BUSY WR 0\r\n")
            .expect("/1 0\n")
            .send("@01 0 OK BUSY WR 0\r\n")
            .expect("/1 0\n")
            .send("@01 0 OK IDLE -- 0\r\n")
            .expect("/1 0 move abs 1000\n")
            .send("@01 0 OK BUSY -- 0\r\n")
            .expect("/1 0 stop\n")
            .send("@01 0 OK BUSY NI 0\r\n")
            .expect("/1 0\n")
            .send("@01 0 OK IDLE NI 0\r\n")
            .expect("/1 0 warnings clear\n")
            .send("@01 0 OK IDLE NI 01 NI\r\n")
            .expect("/1 1 get pos\n")
            .send("@01 1 OK IDLE -- 0\r\n")
            .expect("/1 1 move rel -1000\n")
            .send("@01 1 OK BUSY -- 0\r\n")
            .expect("/1 0 get pos\n")
            .send("@01 0 OK BUSY -- 10000\r\n")
            .expect("/1 0 tools setcomm 9600 1\n")
            .send("@01 0 OK IDLE NU 0\r\n")
            .expect("/1 system reset\n")
            .send("@01 0 OK IDLE -- 0\r\n")
            // After the reset the device lists WR: nothing is trusted until homed again.
            .expect("/1 0 warnings\n")
            .send("@01 0 OK IDLE WR 01 WR\r\n")
            .build();
        let mut z = Zaber::new("stages", t, plain());
        z.home(AX).await.unwrap();
        z.wait_idle(AX, Duration::from_secs(10)).await.unwrap();
        z.move_abs(AX, 1000.0).await.unwrap();
        z.stop(AX).await.unwrap();
        z.wait_idle(AX, Duration::from_secs(10)).await.unwrap();
        z.move_rel(AX1, -1000.0).await.unwrap();
        assert_eq!(z.position(AX).await.unwrap(), 10000.0);
        let r = z.command(AX, "tools setcomm 9600 1").await.unwrap();
        assert_eq!(r.warning, Some(Flag::NU));
        z.recover(AX).await.unwrap();
        let e = z.move_abs(AX, 5.0).await.unwrap_err();
        assert!(e.to_string().contains("has not been homed"), "{e}");
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn a_homing_this_driver_stopped_clears_the_ni_its_wr_hides_and_homes_again_cleanly() {
        let (t, h) = Script::new()
            .expect("/1 0 home\n")
            .send("@01 0 OK BUSY WR 0\r\n")
            .expect("/1 0 stop\n")
            .send("@01 0 OK BUSY WR 0\r\n")
            // Still unreferenced: WR shows, and the stop's NI lies beneath it.
            .expect("/1 0\n")
            .send("@01 0 OK IDLE WR 0\r\n")
            .expect("/1 0 warnings clear\n")
            .send("@01 0 OK IDLE WR 02 WR NI\r\n")
            .expect("/1 0 home\n")
            .send("@01 0 OK BUSY WR 0\r\n")
            .expect("/1 0\n")
            .send("@01 0 OK IDLE -- 0\r\n")
            .build();
        let mut z = Zaber::new("stages", t, plain());
        z.home(AX).await.unwrap();
        z.stop(AX).await.unwrap();
        z.wait_idle(AX, Duration::from_secs(10)).await.unwrap();
        z.home(AX).await.unwrap();
        z.wait_idle(AX, Duration::from_secs(10)).await.unwrap();
        assert!(z.is_homed(AX));
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn a_two_axis_device_gives_every_position_and_refuses_an_axis_0_move() {
        let (t, h) = Script::new()
            .expect("/1 0 home\n")
            .send("@01 0 OK BUSY WR 0\r\n")
            .expect("/1 0\n")
            .send("@01 0 OK IDLE -- 0\r\n")
            .expect("/1 0 get pos\n")
            .send("@01 0 OK BUSY -- 10000 10001\r\n")
            .expect("/1 0 get pos\n")
            .send("@01 0 OK BUSY -- 10000 10001\r\n")
            .expect("/1 0 move abs 10000\n")
            .send("@01 0 RJ BUSY -- BADCOMMAND\r\n")
            .build();
        let mut z = Zaber::new("stages", t, plain());
        z.home(AX).await.unwrap();
        z.wait_idle(AX, Duration::from_secs(10)).await.unwrap();
        assert_eq!(z.positions(1).await.unwrap(), vec![10000.0, 10001.0]);
        let e = z.position(AX).await.unwrap_err();
        assert!(e.to_string().contains("2 positions, one per axis"), "{e}");
        let e = z.move_abs(AX, 10000.0).await.unwrap_err();
        assert_eq!(
            e.to_string(),
            "stages: `/1 0 move abs 10000` refused: device 1 axis 0: not a command this device or axis accepts (BADCOMMAND)"
        );
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn ids_and_checksums_go_out_and_stale_or_damaged_replies_are_not_used() {
        let opts = ZaberOptions {
            checksums: true,
            ..ZaberOptions::default()
        };
        let (t, h) = Script::new()
            .expect("/1 1 1 get pos:5B\n")
            // A late reply to something else, then the reply with a bad checksum.
            .send("@01 1 99 OK IDLE -- 5\r\n@01 1 1 OK IDLE -- 7:00\r\n")
            .expect("/1 1 1 get pos:5B\n")
            .send("@01 1 1 OK IDLE -- 7\r\n")
            .build();
        let mut z = Zaber::new("stages", t, opts);
        let r = z.command(AX1, "get pos").await.unwrap();
        assert_eq!(r.data, "7");
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn a_lost_move_reply_is_read_back_before_the_move_goes_again() {
        let (t, h) = Script::new()
            .expect("/1 1 1 move abs 500\n")
            .expect("/1 1 2\n")
            .send("@01 1 2 OK IDLE -- 0\r\n")
            .expect("/1 1 3 get pos\n")
            .send("@01 1 3 OK IDLE -- 0\r\n")
            .expect("/1 1 4 move abs 500\n")
            .expect("/1 1 5\n")
            .send("@01 1 5 OK BUSY -- 0\r\n")
            .build();
        let mut z = homed(t, ZaberOptions::default());
        z.move_abs(AX1, 500.0).await.unwrap();
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn a_stall_is_a_fault_naming_the_axis_and_the_flag() {
        let (t, h) = Script::new()
            .expect("/1 1 1 move abs 64000\n")
            .send("@01 1 1 OK BUSY -- 0\r\n")
            .expect("/1 1 2\n")
            .send("@01 1 2 OK IDLE FS 0\r\n")
            .expect("/1 1 3 warnings clear\n")
            .send("@01 1 3 OK IDLE FS 01 FS\r\n")
            .build();
        let mut z = homed(t, ZaberOptions::default());
        z.move_abs(AX1, 64000.0).await.unwrap();
        let e = z.wait_idle(AX1, Duration::from_secs(10)).await.unwrap_err();
        assert_eq!(
            e.to_string(),
            "stages: `/1 1`: device 1 axis 1: FS (stalled and stopped)"
        );
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn a_reset_mid_sweep_is_reported_then_recover_and_home_bring_it_back() {
        let (t, h) = Script::new()
            .expect("/1 1 1 move abs 1000\n")
            .send("@01 1 1 OK BUSY -- 0\r\n")
            .expect("/1 1 2\n")
            .send("@01 1 2 OK IDLE WR 0\r\n")
            .expect("/1 1 3 warnings\n")
            .send("@01 1 3 OK IDLE WR 01 WR\r\n")
            .expect("/1 0 4 system reset\n")
            .send("@01 0 4 OK IDLE WR 0\r\n")
            .expect("/1 1 5 home\n")
            .send("@01 1 5 OK BUSY WR 0\r\n")
            .expect("/1 1 6\n")
            .send("@01 1 6 OK IDLE -- 0\r\n")
            .expect("/1 1 7 move abs 1000\n")
            .send("@01 1 7 OK BUSY -- 0\r\n")
            .build();
        let mut z = homed(t, ZaberOptions::default());
        z.move_abs(AX1, 1000.0).await.unwrap();
        let e = z.wait_idle(AX1, Duration::from_secs(10)).await.unwrap_err();
        assert!(e.is_reset(), "{e}");
        // The device lists WR: the axis is not adopted as referenced.
        assert!(z.move_abs(AX1, 1000.0).await.is_err(), "not homed any more");
        z.recover(AX1).await.unwrap();
        z.home(AX1).await.unwrap();
        z.wait_idle(AX1, Duration::from_secs(10)).await.unwrap();
        z.move_abs(AX1, 1000.0).await.unwrap();
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn an_axis_homed_before_the_driver_started_is_adopted_when_the_device_lists_no_wr() {
        let (t, h) = Script::new()
            .expect("/1 1 1 warnings\n")
            .send("@01 1 1 OK IDLE -- 00\r\n")
            .expect("/1 1 2 move abs 1000\n")
            .send("@01 1 2 OK BUSY -- 0\r\n")
            .build();
        let mut z = Zaber::new("stages", t, ZaberOptions::default());
        z.move_abs(AX1, 1000.0).await.unwrap();
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn completion_by_alert_then_one_poll_for_the_flags() {
        let opts = ZaberOptions {
            completion: Completion::Alerts,
            ..ZaberOptions::default()
        };
        let (t, h) = Script::new()
            .expect("/1 1 1 move abs 1000\n")
            .send("@01 1 1 OK BUSY -- 0\r\n")
            .send("!01 2 IDLE --\r\n!01 1 IDLE --\r\n")
            .expect("/1 1 2\n")
            .send("@01 1 2 OK IDLE -- 0\r\n")
            .build();
        let mut z = homed(t, opts);
        z.move_abs(AX1, 1000.0).await.unwrap();
        z.wait_idle(AX1, Duration::from_secs(10)).await.unwrap();
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn a_silent_chain_times_out_naming_the_command_and_attempts() {
        let (t, _h) = Script::new()
            .expect("/1 1 1 get pos\n")
            .expect("/1 1 1 get pos\n")
            .expect("/1 1 1 get pos\n")
            .build();
        let opts = ZaberOptions {
            retries: 2,
            ..ZaberOptions::default()
        };
        let mut z = Zaber::new("stages", t, opts);
        let e = z.command(AX1, "get pos").await.unwrap_err();
        assert_eq!(
            e.to_string(),
            "stages: `/1 1 1 get pos`: no reply within 0.3 s after 3 attempts"
        );
        assert!(e.is_link_lost());
    }
}

/// The driver against the simulator, meeting only at the wire (an in-memory
/// pair served on the paused tokio clock). Test code only: the library's
/// `hw` never imports `sim`.
#[cfg(test)]
mod end_to_end {
    use super::*;
    use crate::sim::SimConfig;
    use crate::sim::rig::zaber::{ZaberAxis, ZaberChain, ZaberDevice};
    use crate::sim::rig::{AxisBinding, Bench, DeviceFaults, Role, SharedBench, lock, serve_device};
    use crate::transport::memory;
    use crate::units::AxisScale;
    use tokio::io::DuplexStream;

    const PER_DEG: f64 = 12800.0;
    const PER_MM: f64 = 20997.0;
    const INC: AxisAddr = AxisAddr { device: 1, axis: 1 };
    const VIEW: AxisAddr = AxisAddr { device: 1, axis: 2 };
    const HOLDER: AxisAddr = AxisAddr { device: 2, axis: 1 };
    const AXES: [AxisAddr; 3] = [INC, VIEW, HOLDER];
    const LIMIT: Duration = Duration::from_secs(30);

    fn angle(role: Role) -> ZaberAxis {
        ZaberAxis {
            binding: Some(AxisBinding {
                role,
                scale: AxisScale::new(PER_DEG),
                holder_mm: (0.0, 0.0),
            }),
            limits: (-(90.0 * PER_DEG) as i64, (90.0 * PER_DEG) as i64),
        }
    }

    /// An X-MCC2 with the two arms and a linear sample changer, served in memory.
    fn rig(faults: DeviceFaults, seed: u64) -> (DuplexStream, SharedBench) {
        let bench = Bench::new(&SimConfig::default()).shared();
        let holder = ZaberAxis {
            binding: Some(AxisBinding {
                role: Role::Holder,
                scale: AxisScale::new(PER_MM),
                holder_mm: (0.0, 50.0),
            }),
            limits: (0, (60.0 * PER_MM) as i64),
        };
        let devices = vec![
            ZaberDevice::new(1, 30222, "X-MCC2", vec![angle(Role::Incidence), angle(Role::View)]),
            ZaberDevice::new(2, 50419, "X-LSM050A", vec![holder]),
        ];
        let mut chain = ZaberChain::new(devices, bench.clone(), faults, seed, 1);
        let (host, device) = memory::pair();
        let origin = Instant::now();
        tokio::spawn(async move { serve_device(&mut chain, origin, device).await });
        (host, bench)
    }

    fn options() -> ZaberOptions {
        ZaberOptions {
            checksums: true,
            devices: vec![1, 2],
            ..ZaberOptions::default()
        }
    }

    /// The points of a small sweep: incidence, view (degrees) and holder (mm).
    fn points() -> Vec<[f64; 3]> {
        vec![
            [0.0, 30.0, 0.0],
            [15.0, -45.0, 0.0],
            [30.0, 60.0, 50.0],
            [-20.0, 10.0, 50.0],
            [45.0, -30.0, 0.0],
        ]
    }

    fn natives(p: [f64; 3]) -> [f64; 3] {
        [
            (p[0] * PER_DEG).round(),
            (p[1] * PER_DEG).round(),
            (p[2] * PER_MM).round(),
        ]
    }

    async fn home_all<T: Transport>(z: &mut Zaber<T>) -> Result<(), DeviceError> {
        for a in AXES {
            z.home(a).await?;
        }
        for a in AXES {
            z.wait_idle(a, LIMIT).await?;
        }
        Ok(())
    }

    async fn go_to<T: Transport>(z: &mut Zaber<T>, p: [f64; 3]) -> Result<(), DeviceError> {
        for (a, n) in AXES.into_iter().zip(natives(p)) {
            z.move_abs(a, n).await?;
        }
        for a in AXES {
            z.wait_idle(a, LIMIT).await?;
        }
        Ok(())
    }

    /// Runs `op` again after recovering and re-homing whenever a device resets.
    async fn resetting<T: Transport>(z: &mut Zaber<T>, p: Option<[f64; 3]>, resets: &mut u32) {
        for _ in 0..20 {
            let r = match p {
                Some(p) => go_to(z, p).await,
                None => home_all(z).await,
            };
            match r {
                Ok(()) => return,
                Err(e) if e.is_reset() => loop {
                    // Every device is reset and re-homed: the others may still be moving.
                    *resets += 1;
                    z.recover(INC).await.unwrap();
                    z.recover(HOLDER).await.unwrap();
                    match home_all(z).await {
                        Ok(()) => break,
                        Err(e) => assert!(e.is_reset(), "{e}"),
                    }
                },
                Err(e) => panic!("{e}"),
            }
        }
        panic!("still resetting after 20 recoveries");
    }

    /// Identifies, homes, runs the sweep, and returns where the axes read back at the end.
    async fn sweep(faults: DeviceFaults, seed: u64) -> (Vec<f64>, [f64; 4], u32) {
        let (host, bench) = rig(faults, seed);
        let mut z = Zaber::new("stages", host, options());
        let ids = z.identify().await.unwrap();
        assert_eq!(ids.len(), 2, "{ids:?}");
        let mut resets = 0;
        resetting(&mut z, None, &mut resets).await;
        for p in points() {
            resetting(&mut z, Some(p), &mut resets).await;
        }
        let mut at = Vec::new();
        for a in AXES {
            at.push(z.position(a).await.unwrap());
        }
        let pose = lock(&bench).pose();
        (at, pose, resets)
    }

    #[tokio::test(start_paused = true)]
    async fn identify_broadcasts_and_names_every_device_on_the_chain() {
        let (host, _) = rig(DeviceFaults::default(), 1);
        let mut z = Zaber::new("stages", host, ZaberOptions::default());
        assert_eq!(
            z.identify().await.unwrap(),
            vec![
                "device 01: deviceid 30222, serial 40001, 2 axes",
                "device 02: deviceid 50419, serial 40002, 1 axis",
            ]
        );
    }

    #[tokio::test(start_paused = true)]
    async fn a_clean_sweep_ends_where_it_was_sent_and_the_bench_follows() {
        let (at, pose, resets) = sweep(DeviceFaults::default(), 1).await;
        let last = natives(points()[4]);
        assert_eq!(at, last.to_vec());
        assert_eq!(resets, 0);
        assert!(
            (pose[0] - 45.0).abs() < 1e-9 && (pose[1] + 30.0).abs() < 1e-9,
            "{pose:?}"
        );
    }

    #[tokio::test(start_paused = true)]
    async fn lost_and_garbled_replies_at_20_percent_change_nothing() {
        let clean = sweep(DeviceFaults::default(), 3).await;
        let faults = DeviceFaults {
            lose: 0.1,
            garble: 0.1,
            ..DeviceFaults::default()
        };
        for seed in [3, 4] {
            let noisy = sweep(faults.clone(), seed).await;
            assert_eq!(noisy.0, clean.0, "seed {seed}");
            assert_eq!(noisy.1, clean.1, "seed {seed}");
        }
    }

    #[tokio::test(start_paused = true)]
    async fn completion_by_alerts_ends_at_the_same_positions() {
        let (host, _) = rig(DeviceFaults::default(), 1);
        let opts = ZaberOptions {
            completion: Completion::Alerts,
            ..options()
        };
        let mut z = Zaber::new("stages", host, opts);
        z.identify().await.unwrap();
        let t0 = Instant::now();
        home_all(&mut z).await.unwrap();
        go_to(&mut z, points()[2]).await.unwrap();
        // 60° at 20°/s is about 3.2 s; alerts end the wait without a second of polling.
        assert!(t0.elapsed() < Duration::from_secs(5), "{:?}", t0.elapsed());
        for (a, n) in AXES.into_iter().zip(natives(points()[2])) {
            assert_eq!(z.position(a).await.unwrap(), n);
        }
    }

    #[tokio::test(start_paused = true)]
    async fn resets_mid_sweep_are_reported_and_recover_and_home_bring_the_sweep_home() {
        let faults = DeviceFaults {
            reset: 0.003,
            ..DeviceFaults::default()
        };
        let (at, pose, resets) = sweep(faults, 5).await;
        assert!(resets > 0, "the seed gave no reset");
        assert_eq!(at, natives(points()[4]).to_vec());
        assert!((pose[0] - 45.0).abs() < 1e-9, "{pose:?}");
    }

    #[tokio::test(start_paused = true)]
    async fn a_stall_in_the_simulator_is_a_fault_and_its_flag_is_cleared() {
        let (host, _) = rig(
            DeviceFaults {
                stall: 1.0,
                ..DeviceFaults::default()
            },
            2,
        );
        let mut z = Zaber::new("stages", host, options());
        z.identify().await.unwrap();
        home_all(&mut z).await.unwrap();
        z.move_abs(INC, 40.0 * PER_DEG).await.unwrap();
        let e = z.wait_idle(INC, LIMIT).await.unwrap_err();
        let text = e.to_string();
        assert!(matches!(e, DeviceError::Fault { .. }), "{text}");
        assert!(
            text.contains("device 1 axis 1: FS (stalled and stopped)")
                || text.contains("device 1 axis 1: WL (unexpected limit trigger)"),
            "{text}"
        );
        // The flag was cleared: the axis answers without it.
        let r = z.command(INC, "").await.unwrap();
        assert_eq!(r.warning, None);
    }

    #[tokio::test(start_paused = true)]
    async fn moves_outside_the_travel_limits_are_refused_in_words() {
        let (host, _) = rig(DeviceFaults::default(), 1);
        let mut z = Zaber::new("stages", host, options());
        z.identify().await.unwrap();
        home_all(&mut z).await.unwrap();
        let e = z.move_abs(VIEW, 91.0 * PER_DEG).await.unwrap_err();
        assert!(matches!(e, DeviceError::Rejected { .. }), "{e}");
        assert!(
            e.to_string()
                .ends_with("refused: device 1 axis 2: an argument is out of range or malformed (BADDATA)"),
            "{e}"
        );
        assert_eq!(z.position(VIEW).await.unwrap(), 0.0);
    }
}
