//! Driver for a Newport SMC100 / CONEX-CC chain: one port, one rotation
//! stage per controller address (`AxisAddr::device`; the axis is ignored).
//!
//! The controller answers queries only; a setting or a motion is silent, and
//! a refusal is only readable with `TE`, which clears on read. So every silent
//! command is followed by one `TE`, never asked twice: if that answer is lost,
//! garbled or a refusal, the controller's state (`TS`, and `TP` where it
//! matters) says whether the command was taken, and it is sent again only if
//! it was not — a relative move is never made twice. A refusal is reported
//! once two sendings agree on its letter (a flipped bit can turn one letter
//! into another; nothing on this line has a checksum). For the same reason a
//! reading is trusted when it repeats the last one trusted or two readings in
//! a row agree. Queries whose reply is lost are asked again.
//!
//! Motion ends when `TS` reads READY; a positioner error, DISABLE (a
//! following error cuts the motor) or a failed home search is a
//! [`DeviceError::Fault`] in words; NOT REFERENCED after homing is a
//! [`DeviceError::Reset`]. [`MotionController::recover`] sends `RS`, waits for
//! `0A` and leaves the stage to be homed. Configuration mode (`PW1`/`PW0`,
//! whose save blocks for up to 10 s) is never used.

use std::collections::{BTreeMap, VecDeque};
use std::future::Future;
use std::io;
use std::task::Poll;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::time::Instant;

use super::{AxisAddr, DeviceError, MotionController};
use crate::protocol::smc100::{
    Code, Command, DecodeError, ErrorCode, LineBuffer, MAX_ADDRESS, MIN_ADDRESS, Reply, State, Status,
};
use crate::transport::Transport;

/// How the driver times and repeats its exchanges.
#[derive(Debug, Clone, PartialEq)]
pub struct Smc100Options {
    /// How long to wait for one reply.
    pub reply_timeout: Duration,
    /// How many times a query is asked again after a lost or garbled reply
    /// (the default covers a controller's 5 s reboot).
    pub retries: u32,
    /// Time between `TS` polls while waiting for motion.
    pub poll_interval: Duration,
    /// How close to its target a finished move must be, stage units.
    pub in_position: f64,
    /// How long a reset (`RS`) may take before `0A` is read.
    pub reset_limit: Duration,
}

impl Default for Smc100Options {
    fn default() -> Smc100Options {
        Smc100Options {
            reply_timeout: Duration::from_secs(1),
            retries: 6,
            poll_interval: Duration::from_millis(100),
            in_position: 1e-3,
            reset_limit: Duration::from_secs(20),
        }
    }
}

/// What the driver knows of one address.
#[derive(Debug, Clone, Default)]
struct Axis {
    /// Seen READY: the controller holds a reference.
    homed: bool,
    /// A home search was started and has not been seen to end.
    homing: bool,
    /// Where the last move is going, if one was started and not stopped.
    target: Option<f64>,
    /// The last motion command, for errors seen while waiting.
    motion: Option<String>,
    /// The last trusted status and position.
    status: Option<Status>,
    position: Option<f64>,
}

/// Why one exchange gave nothing usable.
enum Miss {
    Lost,
    Garbled { reply: String, why: String },
}

/// An SMC100 / CONEX-CC chain on one port.
pub struct Smc100<T: Transport> {
    io: T,
    name: String,
    opts: Smc100Options,
    rx: LineBuffer,
    lines: VecDeque<String>,
    axes: BTreeMap<u8, Axis>,
}

impl<T: Transport> Smc100<T> {
    /// A driver for the controllers at `addresses` on `io`; `name` is the
    /// controller's name in the profile, used in every error.
    pub fn new(io: T, name: impl Into<String>, addresses: impl IntoIterator<Item = u8>, opts: Smc100Options) -> Self {
        Smc100 {
            io,
            name: name.into(),
            opts,
            rx: LineBuffer::new(),
            lines: VecDeque::new(),
            axes: addresses.into_iter().map(|a| (a, Axis::default())).collect(),
        }
    }

    /// The transport back (the end of a session).
    pub fn into_inner(self) -> T {
        self.io
    }

    fn attempts(&self) -> u32 {
        self.opts.retries + 1
    }

    fn axis(&mut self, addr: u8) -> &mut Axis {
        self.axes.entry(addr).or_default()
    }

    fn address(&mut self, axis: AxisAddr, what: Code) -> Result<u8, DeviceError> {
        let a = axis.device;
        if !(MIN_ADDRESS..=MAX_ADDRESS).contains(&a) {
            return Err(DeviceError::Rejected {
                device: self.name.clone(),
                command: format!("{a}{what}"),
                reason: format!("address {a} is outside 1–31"),
            });
        }
        self.axis(a);
        Ok(a)
    }

    fn io_error(&self, cmd: &Command, source: io::Error) -> DeviceError {
        DeviceError::Io {
            device: self.name.clone(),
            command: cmd.line(),
            source,
        }
    }

    /// Input already waiting, without waiting for more.
    async fn read_now(&mut self) -> io::Result<usize> {
        let mut buf = [0u8; 512];
        let n = {
            let fut = self.io.read(&mut buf);
            let mut fut = std::pin::pin!(fut);
            std::future::poll_fn(|cx| match fut.as_mut().poll(cx) {
                Poll::Ready(r) => Poll::Ready(Some(r)),
                Poll::Pending => Poll::Ready(None),
            })
            .await
        };
        match n {
            Some(Ok(n)) => {
                self.lines.extend(self.rx.push(&buf[..n]));
                Ok(n)
            }
            Some(Err(e)) => Err(e),
            None => Ok(0),
        }
    }

    /// Drops whatever arrived before a command (a late reply to an earlier one).
    async fn flush_input(&mut self) {
        while let Ok(n) = self.read_now().await
            && n > 0
        {}
        for line in self.lines.drain(..) {
            tracing::debug!(device = %self.name, line, "dropped a stale line");
        }
        self.rx.clear();
    }

    async fn send(&mut self, cmd: &Command) -> Result<(), DeviceError> {
        self.flush_input().await;
        tracing::trace!(device = %self.name, line = cmd.line(), "send");
        let r = async {
            self.io.write_all(&cmd.encode()).await?;
            self.io.flush().await
        }
        .await;
        r.map_err(|e| self.io_error(cmd, e))
    }

    async fn read_line(&mut self, deadline: Instant) -> io::Result<Option<String>> {
        loop {
            if let Some(l) = self.lines.pop_front() {
                return Ok(Some(l));
            }
            let mut buf = [0u8; 512];
            match tokio::time::timeout_at(deadline, self.io.read(&mut buf)).await {
                Err(_) => return Ok(None),
                Ok(Ok(0)) => return Err(io::Error::new(io::ErrorKind::UnexpectedEof, "the port closed")),
                Ok(Ok(n)) => self.lines.extend(self.rx.push(&buf[..n])),
                Ok(Err(e)) => return Err(e),
            }
        }
    }

    /// Sends `cmd` once and reads its reply, parsed by `parse`.
    async fn ask_once<V>(
        &mut self,
        cmd: &Command,
        parse: fn(&Reply) -> Result<V, DecodeError>,
    ) -> Result<Result<V, Miss>, DeviceError> {
        self.send(cmd).await?;
        let deadline = Instant::now() + self.opts.reply_timeout;
        let line = match self.read_line(deadline).await {
            Ok(Some(l)) => l,
            Ok(None) => return Ok(Err(Miss::Lost)),
            Err(e) => return Err(self.io_error(cmd, e)),
        };
        // One line answers one query: anything else in its place is damage.
        Ok(Reply::decode_for(&line, cmd.addr, cmd.code)
            .and_then(|r| parse(&r))
            .map_err(|e| Miss::Garbled {
                reply: line.clone(),
                why: e.to_string(),
            }))
    }

    /// Asks `cmd` until a reply parses, up to the retries.
    async fn query<V>(&mut self, cmd: &Command, parse: fn(&Reply) -> Result<V, DecodeError>) -> Result<V, DeviceError> {
        let mut last = Miss::Lost;
        for _ in 0..self.attempts() {
            match self.ask_once(cmd, parse).await? {
                Ok(v) => return Ok(v),
                Err(m) => {
                    if let Miss::Garbled { reply, why } = &m {
                        tracing::debug!(device = %self.name, line = cmd.line(), reply, why, "garbled reply");
                    }
                    last = m;
                }
            }
        }
        Err(match last {
            Miss::Lost => DeviceError::Timeout {
                device: self.name.clone(),
                command: cmd.line(),
                per_attempt: self.opts.reply_timeout,
                attempts: self.attempts(),
            },
            Miss::Garbled { reply, why } => DeviceError::Malformed {
                device: self.name.clone(),
                command: cmd.line(),
                reply,
                why,
            },
        })
    }

    /// A reading to trust: equal to `known`, or the same twice in a row.
    async fn read_agreed<V: PartialEq + Clone + std::fmt::Debug>(
        &mut self,
        cmd: &Command,
        parse: fn(&Reply) -> Result<V, DecodeError>,
        known: Option<V>,
    ) -> Result<V, DeviceError> {
        let mut prev: Option<V> = None;
        for _ in 0..=self.attempts() {
            let v = self.query(cmd, parse).await?;
            if known.as_ref() == Some(&v) || prev.as_ref() == Some(&v) {
                return Ok(v);
            }
            prev = Some(v);
        }
        Err(DeviceError::Malformed {
            device: self.name.clone(),
            command: cmd.line(),
            reply: format!("{prev:?}"),
            why: format!("{} readings in a row never agreed", self.attempts() + 1),
        })
    }

    /// The controller's trusted status; a reboot after homing is an error.
    async fn status(&mut self, addr: u8, during: &str) -> Result<Status, DeviceError> {
        let known = self.axis(addr).status;
        let st = self
            .read_agreed(&Command::new(addr, Code::TS), Reply::status, known)
            .await?;
        let ax = self.axis(addr);
        ax.status = Some(st);
        let lost_reference = st.state == State::NotReferencedFromReset && (ax.homed || ax.homing)
            || st.state.is_not_referenced() && st.state != State::NotReferencedFromHoming && ax.homed;
        if lost_reference {
            *ax = Axis {
                status: Some(st),
                ..Axis::default()
            };
            return Err(DeviceError::Reset {
                device: self.name.clone(),
                command: during.to_string(),
            });
        }
        if st.state.is_ready() {
            ax.homed = true;
        }
        Ok(st)
    }

    /// The trusted position; while the stage moves, the latest reading.
    async fn read_position(&mut self, addr: u8) -> Result<f64, DeviceError> {
        let cmd = Command::new(addr, Code::TP);
        let known = self.axis(addr).position;
        let first = self.query(&cmd, Reply::number).await?;
        if known == Some(first) {
            return Ok(first);
        }
        let second = self.query(&cmd, Reply::number).await?;
        if second == first {
            self.axis(addr).position = Some(first);
            return Ok(first);
        }
        {
            let st = self.status(addr, &cmd.line()).await?;
            if st.state.in_motion() {
                return Ok(second);
            }
        }
        let p = self.read_agreed(&cmd, Reply::number, Some(second)).await?;
        self.axis(addr).position = Some(p);
        Ok(p)
    }

    fn rejected(&self, cmd: &Command, addr: u8, why: String) -> DeviceError {
        DeviceError::Rejected {
            device: self.name.clone(),
            command: cmd.line(),
            reason: format!("address {addr}: {why}"),
        }
    }

    /// The error for a command the state forbids (what `TE` would say).
    fn not_in_state(&self, cmd: &Command, st: Status) -> DeviceError {
        let e = st.state.not_allowed();
        self.rejected(cmd, cmd.addr, format!("{e}: the controller is {}", st.state))
    }

    /// Sends silent `cmd`, checks it with one `TE`, and settles a lost,
    /// garbled or refusing answer by the state: `taken` says, from the
    /// status and (when READY) the position, whether the command took effect.
    async fn silent(&mut self, cmd: &Command, taken: impl Fn(Status, Option<f64>) -> bool) -> Result<(), DeviceError> {
        let addr = cmd.addr;
        let te = Command::new(addr, Code::TE);
        let mut letters: Vec<ErrorCode> = Vec::new();
        for _ in 0..self.attempts() {
            self.send(cmd).await?;
            let answer = self.ask_once(&te, Reply::error_code).await?;
            if let Ok(ErrorCode::None) = answer {
                return Ok(());
            }
            let st = self.status(addr, &cmd.line()).await?;
            let pos = match st.state.is_ready() {
                true => Some(self.read_position(addr).await?),
                false => None,
            };
            if taken(st, pos) {
                tracing::debug!(device = %self.name, line = cmd.line(), "the check was lost, but the command was taken");
                return Ok(());
            }
            if let Ok(e) = answer {
                if letters.last() == Some(&e) {
                    return Err(self.rejected(cmd, addr, e.to_string()));
                }
                letters.push(e);
            }
            tracing::debug!(device = %self.name, line = cmd.line(), "not taken; sending it again");
        }
        Err(match letters.last() {
            Some(e) => self.rejected(cmd, addr, e.to_string()),
            None => DeviceError::Timeout {
                device: self.name.clone(),
                command: format!("{} then {}", cmd.line(), te.line()),
                per_attempt: self.opts.reply_timeout,
                attempts: self.attempts(),
            },
        })
    }

    /// Checks the controller is READY for a move, in words if not.
    async fn ready_for(&mut self, cmd: &Command) -> Result<(), DeviceError> {
        let st = self.status(cmd.addr, &cmd.line()).await?;
        if !st.state.is_ready() {
            let mut e = self.not_in_state(cmd, st);
            if let DeviceError::Rejected { reason, .. } = &mut e
                && st.state.is_not_referenced()
            {
                reason.push_str("; home it first");
            }
            return Err(e);
        }
        Ok(())
    }

    fn start_move(&mut self, cmd: &Command, target: f64) {
        let ax = self.axis(cmd.addr);
        ax.target = Some(target);
        ax.motion = Some(cmd.line());
        ax.position = None;
    }

    /// Starts a relative move of `axis` by `delta` stage units; never made twice.
    pub async fn move_rel(&mut self, axis: AxisAddr, delta: f64) -> Result<(), DeviceError> {
        let addr = self.address(axis, Code::PR)?;
        let cmd = Command::number(addr, Code::PR, delta);
        self.ready_for(&cmd).await?;
        let from = self.read_position(addr).await?;
        let target = from + delta;
        let tol = self.opts.in_position;
        // Still READY where it was: not taken. Anywhere else: taken (maybe finished).
        self.silent(&cmd, |s, p| match p {
            Some(p) => (p - from).abs() > tol || delta.abs() <= tol,
            None => s.state.in_motion() || s.state == State::DisableFromMoving,
        })
        .await?;
        self.start_move(&cmd, target);
        Ok(())
    }

    /// The software limits `SL` and `SR`, stage units.
    pub async fn limits(&mut self, axis: AxisAddr) -> Result<(f64, f64), DeviceError> {
        let addr = self.address(axis, Code::SL)?;
        let sl = self
            .read_agreed(&Command::query(addr, Code::SL), Reply::number, None)
            .await?;
        let sr = self
            .read_agreed(&Command::query(addr, Code::SR), Reply::number, None)
            .await?;
        Ok((sl, sr))
    }

    fn fault(&self, addr: u8, command: Option<String>, fault: String) -> DeviceError {
        DeviceError::Fault {
            device: self.name.clone(),
            command: command.unwrap_or_else(|| Command::new(addr, Code::TS).line()),
            fault: format!("address {addr}: {fault}"),
        }
    }
}

impl<T: Transport> MotionController for Smc100<T> {
    async fn identify(&mut self) -> Result<Vec<String>, DeviceError> {
        let addrs: Vec<u8> = self.axes.keys().copied().collect();
        let mut out = Vec::new();
        for a in addrs {
            let text = |r: &Reply| Ok(r.text().to_string());
            let ve = self.read_agreed(&Command::new(a, Code::VE), text, None).await?;
            let id = self.read_agreed(&Command::query(a, Code::ID), text, None).await?;
            out.push(format!("address {a}: {ve}, stage {id}"));
        }
        Ok(out)
    }

    async fn home(&mut self, axis: AxisAddr) -> Result<(), DeviceError> {
        let addr = self.address(axis, Code::OR)?;
        let or = Command::new(addr, Code::OR);
        let st = self.status(addr, &or.line()).await?;
        match st.state {
            s if s.is_not_referenced() && s != State::NotReferencedNoParameters => {
                self.silent(&or, |s, _| matches!(s.state, State::Homing | State::ReadyFromHoming))
                    .await?;
                let ax = self.axis(addr);
                ax.homing = true;
                ax.homed = false;
                ax.target = None;
                ax.motion = Some(or.line());
                ax.position = None;
                Ok(())
            }
            s if s.is_ready() || s.is_disabled() => {
                // Referenced already: going home is a move to zero (enabling the motor first).
                if s.is_disabled() {
                    let mm = Command::text(addr, Code::MM, "1");
                    self.silent(&mm, |s, _| s.state.is_ready()).await?;
                }
                self.move_abs(axis, 0.0).await
            }
            _ => Err(self.not_in_state(&or, st)),
        }
    }

    async fn move_abs(&mut self, axis: AxisAddr, native: f64) -> Result<(), DeviceError> {
        let addr = self.address(axis, Code::PA)?;
        let cmd = Command::number(addr, Code::PA, native);
        self.ready_for(&cmd).await?;
        let tol = self.opts.in_position;
        // Moving, stalled on the way, or already there: taken. READY elsewhere: not (resending is harmless).
        self.silent(&cmd, |s, p| match p {
            Some(p) => (p - native).abs() <= tol,
            None => s.state.in_motion() || s.state == State::DisableFromMoving,
        })
        .await?;
        self.start_move(&cmd, native);
        Ok(())
    }

    async fn wait_idle(&mut self, axis: AxisAddr, limit: Duration) -> Result<(), DeviceError> {
        let addr = self.address(axis, Code::TS)?;
        let deadline = Instant::now() + limit;
        loop {
            let during = self.axis(addr).motion.clone();
            let st = self
                .status(addr, during.as_deref().unwrap_or(&format!("{addr}TS")))
                .await?;
            if !st.errors.is_empty() {
                let what = format!("{}; the controller is {}", st.errors.describe(), st.state);
                return Err(self.fault(addr, during, what));
            }
            match st.state {
                s if s.in_motion() => {
                    if Instant::now() >= deadline {
                        return Err(DeviceError::WaitTimeout {
                            device: self.name.clone(),
                            what: format!("address {addr}: {}", during.unwrap_or_else(|| "motion".into())),
                            after: limit,
                        });
                    }
                    tokio::time::sleep(self.opts.poll_interval).await;
                }
                s if s.is_ready() => {
                    let ax = self.axis(addr);
                    ax.homing = false;
                    ax.motion = None;
                    if let Some(target) = ax.target.take() {
                        let p = self.read_position(addr).await?;
                        if (p - target).abs() > self.opts.in_position {
                            let what = format!("stopped at {p} short of {target} with no error reported");
                            return Err(self.fault(addr, during, what));
                        }
                    }
                    return Ok(());
                }
                State::NotReferencedFromHoming if self.axis(addr).homing => {
                    self.axis(addr).homing = false;
                    return Err(self.fault(addr, during, format!("the home search did not finish ({})", st.state)));
                }
                s if s.is_disabled() => {
                    return Err(self.fault(addr, during, format!("the motor is off ({})", st.state)));
                }
                s if s.is_not_referenced() && self.axis(addr).target.is_none() => return Ok(()),
                s => return Err(self.fault(addr, during, format!("the controller is {s}"))),
            }
        }
    }

    async fn position(&mut self, axis: AxisAddr) -> Result<f64, DeviceError> {
        let addr = self.address(axis, Code::TP)?;
        self.read_position(addr).await
    }

    async fn stop(&mut self, axis: AxisAddr) -> Result<(), DeviceError> {
        let addr = self.address(axis, Code::ST)?;
        let st = Command::new(addr, Code::ST);
        self.send(&st).await?;
        // A stop is allowed in every state; its check only keeps TE clear.
        let _ = self.ask_once(&Command::new(addr, Code::TE), Reply::error_code).await?;
        // A stopped homing leaves the axis unreferenced, which is no fault of the search.
        let ax = self.axis(addr);
        ax.target = None;
        ax.position = None;
        ax.homing = false;
        Ok(())
    }

    async fn recover(&mut self, axis: AxisAddr) -> Result<(), DeviceError> {
        let addr = self.address(axis, Code::RS)?;
        let rs = Command::new(addr, Code::RS);
        let ts = Command::new(addr, Code::TS);
        for _ in 0..self.attempts() {
            self.send(&rs).await?;
            let deadline = Instant::now() + self.opts.reset_limit;
            let mut answered = None;
            while Instant::now() < deadline {
                tokio::time::sleep(self.opts.poll_interval).await;
                // Silence while it reboots is expected: only an answer counts.
                if let Ok(st) = self.ask_once(&ts, Reply::status).await? {
                    answered = Some(st);
                    break;
                }
            }
            match answered {
                Some(st) if st.state == State::NotReferencedFromReset => {
                    let confirmed = self.read_agreed(&ts, Reply::status, Some(st)).await?;
                    if confirmed.state == State::NotReferencedFromReset {
                        *self.axis(addr) = Axis {
                            status: Some(confirmed),
                            ..Axis::default()
                        };
                        return Ok(());
                    }
                }
                Some(st) => tracing::debug!(device = %self.name, state = %st.state, "the reset did not take; again"),
                None => {
                    return Err(DeviceError::WaitTimeout {
                        device: self.name.clone(),
                        what: format!("address {addr}: `{}` (reboot to NOT REFERENCED)", rs.line()),
                        after: self.opts.reset_limit,
                    });
                }
            }
        }
        Err(self.fault(addr, Some(rs.line()), "the controller does not reset".into()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::mock::{Script, ScriptHandle, ScriptedTransport};

    const A1: AxisAddr = AxisAddr { device: 1, axis: 0 };

    fn driver(s: Script) -> (Smc100<ScriptedTransport>, ScriptHandle) {
        let (t, h) = s.build();
        (Smc100::new(t, "turntable", [1], Smc100Options::default()), h)
    }

    /// The host asks `q`; the controller answers `a` (both lines without CRLF).
    fn ask(s: Script, q: &str, a: &str) -> Script {
        s.expect(format!("{q}\r\n")).send(format!("{a}\r\n"))
    }

    /// A reading the driver has not seen before: asked twice.
    fn ask2(s: Script, q: &str, a: &str) -> Script {
        ask(ask(s, q, a), q, a)
    }

    #[tokio::test(start_paused = true)]
    async fn identify_reads_the_quoted_version_and_the_stage() {
        let s = ask2(Script::new(), "1VE", "1VE CONEX-CC 2.0.1");
        let (mut d, h) = driver(ask2(s, "1ID?", "1IDURS100BCC"));
        assert_eq!(
            d.identify().await.unwrap(),
            vec!["address 1: CONEX-CC 2.0.1, stage URS100BCC"]
        );
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn quoted_position_and_limit_replies() {
        let s = ask2(Script::new(), "1TP", "1TP-0.123");
        let s = ask2(ask2(s, "1SL?", "1SL-5.0"), "1SR?", "1SR25.0");
        let (mut d, h) = driver(s);
        assert_eq!(d.position(A1).await.unwrap(), -0.123);
        assert_eq!(d.limits(A1).await.unwrap(), (-5.0, 25.0));
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn a_homing_this_driver_stopped_ends_unreferenced_without_a_fault() {
        let s = ask2(Script::new(), "1TS", "1TS00000A");
        let s = ask(s.expect("1OR\r\n"), "1TE", "1TE@");
        let s = ask(s.expect("1ST\r\n"), "1TE", "1TE@");
        let (mut d, h) = driver(ask2(s, "1TS", "1TS00000B"));
        d.home(A1).await.unwrap();
        d.stop(A1).await.unwrap();
        d.wait_idle(A1, Duration::from_secs(60)).await.unwrap();
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn home_and_move_follow_the_documented_states() {
        let s = ask2(Script::new(), "1TS", "1TS00000A");
        let s = ask(s.expect("1OR\r\n"), "1TE", "1TE@");
        let s = ask2(s, "1TS", "1TS00001E");
        let s = ask(s, "1TS", "1TS00001E");
        let s = ask2(s, "1TS", "1TS000032");
        // The move: READY is known, so one TS; then MOVING, READY and the position read back.
        let s = ask(s, "1TS", "1TS000032");
        let s = ask(s.expect("1PA45.0\r\n"), "1TE", "1TE@");
        let s = ask2(s, "1TS", "1TS000028");
        let s = ask2(s, "1TS", "1TS000033");
        let (mut d, h) = driver(ask2(s, "1TP", "1TP45.0"));
        d.home(A1).await.unwrap();
        d.wait_idle(A1, Duration::from_secs(60)).await.unwrap();
        d.move_abs(A1, 45.0).await.unwrap();
        d.wait_idle(A1, Duration::from_secs(60)).await.unwrap();
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn a_move_beyond_sr_is_refused_with_g_once_two_checks_agree() {
        let s = ask2(Script::new(), "1TS", "1TS000032");
        let s = ask(s.expect("1PA30.0\r\n"), "1TE", "1TEG");
        let s = ask2(ask(s, "1TS", "1TS000032"), "1TP", "1TP0.0");
        let s = ask(s.expect("1PA30.0\r\n"), "1TE", "1TEG");
        let s = ask(ask(s, "1TS", "1TS000032"), "1TP", "1TP0.0");
        let (mut d, h) = driver(s);
        let e = d.move_abs(A1, 30.0).await.unwrap_err();
        assert!(matches!(e, DeviceError::Rejected { .. }), "{e}");
        assert_eq!(
            e.to_string(),
            "turntable: `1PA30.0` refused: address 1: displacement out of limits (G)"
        );
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn a_move_before_homing_is_refused_as_the_controller_would_with_h() {
        let (mut d, h) = driver(ask2(Script::new(), "1TS", "1TS00000A"));
        let e = d.move_abs(A1, 10.0).await.unwrap_err().to_string();
        assert_eq!(
            e,
            "turntable: `1PA10.0` refused: address 1: command not allowed in NOT REFERENCED state (H): \
             the controller is NOT REFERENCED from reset (0A); home it first"
        );
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn a_lost_check_of_a_relative_move_is_settled_by_the_state_not_by_sending_it_again() {
        let s = ask2(Script::new(), "1TS", "1TS000033");
        let s = ask2(s, "1TP", "1TP10.0");
        // The TE answer is lost: the host owes the next write, TS shows MOVING.
        let s = s.expect("1PR5.0\r\n").expect("1TE\r\n");
        let s = ask2(s, "1TS", "1TS000028");
        let (mut d, h) = driver(s);
        let t0 = Instant::now();
        d.move_rel(A1, 5.0).await.unwrap();
        assert_eq!(t0.elapsed(), Duration::from_secs(1));
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn a_relative_move_whose_check_was_lost_and_that_was_not_taken_goes_again() {
        let s = ask2(Script::new(), "1TS", "1TS000033");
        let s = ask2(s, "1TP", "1TP10.0");
        let s = s.expect("1PR5.0\r\n").expect("1TE\r\n");
        // Garbled TS (unused bits), then READY where it was: not taken.
        let s = ask(s, "1TS", "1TS100033");
        let s = ask(ask(s, "1TS", "1TS000033"), "1TP", "1TP10.0");
        let s = ask(s.expect("1PR5.0\r\n"), "1TE", "1TE@");
        let (mut d, h) = driver(s);
        d.move_rel(A1, 5.0).await.unwrap();
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn a_lost_reply_to_a_query_is_asked_again_and_a_wrong_echo_is_damage() {
        let s = Script::new().expect("1TP\r\n");
        let s = ask(s, "1TP", "1TQ45.0");
        let s = ask2(s, "1TP", "1TP45.0");
        let (mut d, h) = driver(s);
        assert_eq!(d.position(A1).await.unwrap(), 45.0);
        h.finish().unwrap();
        let mut s = Script::new();
        for _ in 0..7 {
            s = s.expect("1TP\r\n");
        }
        let (mut d, h) = driver(s);
        let e = d.position(A1).await.unwrap_err();
        assert!(e.is_link_lost());
        assert_eq!(
            e.to_string(),
            "turntable: `1TP`: no reply within 1.0 s after 7 attempts"
        );
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn limit_and_following_errors_are_faults_in_words() {
        let (mut d, h) = driver(ask2(Script::new(), "1TS", "1TS001328"));
        let e = d.wait_idle(A1, Duration::from_secs(5)).await.unwrap_err();
        assert!(matches!(e, DeviceError::Fault { .. }));
        let e = e.to_string();
        assert!(e.contains("negative end of run and positive end of run"), "{e}");
        h.finish().unwrap();
        let s = ask2(Script::new(), "1TS", "1TS000033");
        let s = ask(s.expect("1PA20.0\r\n"), "1TE", "1TE@");
        let (mut d, h) = driver(ask2(s, "1TS", "1TS00203D"));
        d.move_abs(A1, 20.0).await.unwrap();
        let e = d.wait_idle(A1, Duration::from_secs(5)).await.unwrap_err().to_string();
        assert_eq!(
            e,
            "turntable: `1PA20.0`: address 1: following error; the controller is DISABLE from MOVING (3D)"
        );
        h.finish().unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn not_referenced_after_homing_is_a_reset_then_recover_waits_for_0a() {
        let s = ask2(Script::new(), "1TS", "1TS000032");
        let s = ask2(s, "1TS", "1TS00000A");
        // RS: silent while it reboots, then 0A (known, so trusted at once).
        let s = s.expect("1RS\r\n").expect("1TS\r\n");
        let s = ask(ask(s, "1TS", "1TS00000A"), "1TS", "1TS00000A");
        // Homing reads the state it starts from.
        let s = ask(s, "1TS", "1TS00000A");
        let s = ask(s.expect("1OR\r\n"), "1TE", "1TE@");
        let (mut d, h) = driver(s);
        d.wait_idle(A1, Duration::from_secs(5)).await.unwrap();
        let e = d.wait_idle(A1, Duration::from_secs(5)).await.unwrap_err();
        assert!(e.is_reset(), "{e}");
        assert!(e.to_string().starts_with("turntable: `1TS`: the device reset"), "{e}");
        d.recover(A1).await.unwrap();
        d.home(A1).await.unwrap();
        h.finish().unwrap();
    }
}

/// The driver against the simulated chain over an in-memory pipe, as against
/// a real one: these tests use the simulator only as a device on the wire.
#[cfg(test)]
mod end_to_end {
    use super::*;
    use crate::sim::SimConfig;
    use crate::sim::rig::smc100::{Smc100Chain, Smc100Unit};
    use crate::sim::rig::{AxisBinding, Bench, DeviceFaults, Role, SharedBench, lock, serve_device};
    use crate::transport::memory;
    use crate::units::AxisScale;
    use tokio::io::DuplexStream;
    use tokio::task::JoinHandle;

    const LIMIT: Duration = Duration::from_secs(60);
    const A1: AxisAddr = AxisAddr { device: 1, axis: 0 };
    const A2: AxisAddr = AxisAddr { device: 2, axis: 0 };

    type Driver = Smc100<DuplexStream>;

    fn unit(address: u8, role: Role) -> Smc100Unit {
        let binding = AxisBinding {
            role,
            scale: AxisScale::new(1.0),
            holder_mm: (0.0, 0.0),
        };
        Smc100Unit::new(address, "CONEX-CC 2.0.1", Some(binding), (-170.0, 170.0))
    }

    fn rig(faults: DeviceFaults, seed: u64) -> (Driver, JoinHandle<Smc100Chain>, SharedBench) {
        let bench = Bench::new(&SimConfig::default()).shared();
        let units = vec![unit(1, Role::Rotation), unit(2, Role::Incidence)];
        let mut chain = Smc100Chain::new(units, bench.clone(), faults, seed, 1);
        let (host, dev) = memory::pair();
        let origin = Instant::now();
        let task = tokio::spawn(async move {
            serve_device(&mut chain, origin, dev).await.unwrap();
            chain
        });
        (
            Smc100::new(host, "turntable", [1, 2], Smc100Options::default()),
            task,
            bench,
        )
    }

    async fn finish(d: Driver, task: JoinHandle<Smc100Chain>) -> Smc100Chain {
        drop(d.into_inner());
        task.await.unwrap()
    }

    /// Homes `a`, recovering from resets and from stalls of the search.
    async fn home(d: &mut Driver, a: AxisAddr, resets: &mut u32) {
        for _ in 0..20 {
            let r = async {
                d.home(a).await?;
                d.wait_idle(a, LIMIT).await
            }
            .await;
            match r {
                Ok(()) => return,
                Err(e) if e.is_reset() => {
                    *resets += 1;
                    d.recover(a).await.unwrap();
                }
                Err(e @ DeviceError::Fault { .. }) if e.to_string().contains("following error") => {}
                Err(e) => panic!("{e}"),
            }
        }
        panic!("never homed");
    }

    /// Moves `a` to `target`, recovering and re-homing after a reset.
    async fn go(d: &mut Driver, a: AxisAddr, target: f64, resets: &mut u32) {
        loop {
            let r = async {
                d.move_abs(a, target).await?;
                d.wait_idle(a, LIMIT).await
            }
            .await;
            match r {
                Ok(()) => return,
                Err(e) if e.is_reset() => {
                    *resets += 1;
                    d.recover(a).await.unwrap();
                    home(d, a, resets).await;
                }
                Err(e) => panic!("{e}"),
            }
        }
    }

    async fn rel(d: &mut Driver, a: AxisAddr, delta: f64) {
        d.move_rel(a, delta).await.unwrap();
        d.wait_idle(a, LIMIT).await.unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn two_controllers_home_move_and_refuse_as_documented() {
        let (mut d, task, bench) = rig(DeviceFaults::default(), 1);
        assert_eq!(
            d.identify().await.unwrap(),
            vec![
                "address 1: CONEX-CC 2.0.1, stage URS100BCC",
                "address 2: CONEX-CC 2.0.1, stage URS100BCC"
            ]
        );
        let mut resets = 0;
        home(&mut d, A1, &mut resets).await;
        home(&mut d, A2, &mut resets).await;
        d.move_abs(A1, 30.0).await.unwrap();
        d.move_abs(A2, -10.0).await.unwrap();
        d.wait_idle(A1, LIMIT).await.unwrap();
        d.wait_idle(A2, LIMIT).await.unwrap();
        assert_eq!(d.position(A1).await.unwrap(), 30.0);
        assert_eq!(d.position(A2).await.unwrap(), -10.0);
        let pose = lock(&bench).pose();
        assert_eq!((pose[0], pose[3]), (-10.0, 30.0));
        let e = d.move_abs(A1, 171.0).await.unwrap_err().to_string();
        assert_eq!(
            e,
            "turntable: `1PA171.0` refused: address 1: displacement out of limits (G)"
        );
        assert_eq!(d.limits(A2).await.unwrap(), (-170.0, 170.0));
        let e = d.position(AxisAddr { device: 3, axis: 0 }).await.unwrap_err();
        assert!(e.is_link_lost(), "{e}");
        let chain = finish(d, task).await;
        assert_eq!(chain.stage_position(1), Some(30.0));
    }

    #[tokio::test(start_paused = true)]
    async fn a_lossy_link_ends_at_the_same_positions_and_never_doubles_a_relative_move() {
        for seed in 1..=4 {
            let faults = DeviceFaults {
                lose: 0.1,
                garble: 0.1,
                ..DeviceFaults::default()
            };
            let (mut d, task, bench) = rig(faults, seed);
            let mut resets = 0;
            home(&mut d, A1, &mut resets).await;
            home(&mut d, A2, &mut resets).await;
            go(&mut d, A1, 30.0, &mut resets).await;
            go(&mut d, A2, -10.0, &mut resets).await;
            for _ in 0..3 {
                rel(&mut d, A1, 5.0).await;
            }
            for _ in 0..2 {
                rel(&mut d, A2, -2.5).await;
            }
            assert_eq!(d.position(A1).await.unwrap(), 45.0, "seed {seed}");
            assert_eq!(d.position(A2).await.unwrap(), -15.0, "seed {seed}");
            assert_eq!(resets, 0);
            let pose = lock(&bench).pose();
            assert_eq!((pose[0], pose[3]), (-15.0, 45.0), "seed {seed}");
            let chain = finish(d, task).await;
            assert_eq!(chain.stage_position(1), Some(45.0));
            assert_eq!(chain.stage_position(2), Some(-15.0));
        }
    }

    #[tokio::test(start_paused = true)]
    async fn a_stall_is_a_following_error_fault_and_homing_brings_the_stage_back() {
        let faults = DeviceFaults {
            stall: 0.3,
            ..DeviceFaults::default()
        };
        let (mut d, task, _) = rig(faults, 5);
        let mut resets = 0;
        home(&mut d, A1, &mut resets).await;
        let mut fault = None;
        for i in 0..50 {
            let target = if i % 2 == 0 { 20.0 } else { -20.0 };
            d.move_abs(A1, target).await.unwrap();
            if let Err(e) = d.wait_idle(A1, LIMIT).await {
                fault = Some(e);
                break;
            }
        }
        let e = fault.expect("no stall in 50 moves");
        assert!(matches!(e, DeviceError::Fault { .. }), "{e}");
        let text = e.to_string();
        assert!(
            text.contains("following error; the controller is DISABLE from MOVING (3D)"),
            "{text}"
        );
        // Still referenced: homing enables the motor and goes to zero.
        home(&mut d, A1, &mut resets).await;
        assert_eq!(d.position(A1).await.unwrap(), 0.0);
        let chain = finish(d, task).await;
        assert_eq!(chain.stage_position(1), Some(0.0));
    }

    #[tokio::test(start_paused = true)]
    async fn a_reset_is_reported_and_recover_then_home_brings_the_reference_back() {
        let faults = DeviceFaults {
            reset: 0.01,
            ..DeviceFaults::default()
        };
        let (mut d, task, bench) = rig(faults, 3);
        let mut resets = 0;
        home(&mut d, A1, &mut resets).await;
        let targets = [40.0, -30.0, 60.0, 10.0, -50.0, 25.0, 80.0, -5.0];
        for _ in 0..3 {
            for t in targets {
                go(&mut d, A1, t, &mut resets).await;
            }
        }
        assert!(resets > 0, "no reset in {} moves", 3 * targets.len());
        assert_eq!(d.position(A1).await.unwrap(), -5.0);
        assert_eq!(lock(&bench).pose()[3], -5.0);
        let chain = finish(d, task).await;
        assert_eq!(chain.stage_position(1), Some(-5.0));
    }
}
