//! GSP-SIM: a simulated goniospectrophotometer that speaks GSP ASCII v1.
//!
//! Layer 3. [`Simulator`] is a synchronous state machine driven by time
//! (seconds on its clock) and host lines; [`serve`] runs it over any byte
//! stream on the tokio clock, which is virtual under a paused runtime (the
//! default: a full sweep takes milliseconds) and real otherwise. It never
//! imports the driver: both sides meet only at the wire.
//!
//! Physics follows the instrument's own activity: the physics clock stops
//! while the instrument idles in recovery from a wire fault it injected (from
//! the fault until the host's next fresh command; after a lost completion
//! alert, until its next fresh command other than `get pos`), so retries and
//! time-outs never change what is measured.

pub mod config;
pub mod faults;
pub mod motion;
pub mod optics;
pub mod pty;
pub mod rig;
pub mod serve;

use std::collections::{BTreeSet, HashMap};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::protocol::command::{AxisState, HolderSlot};
use crate::protocol::{Alert, DecodeError, DeviceMessage, Info, Rejection, Reply, Request, Warning};
use config::FaultKind;
pub use config::SimConfig;
use faults::FaultInjector;
use motion::{Goniometer, JobEnd, JobKind, MoveError};
use optics::{CHANNELS, Exposure, FULL_SCALE, Optics, Spectrum, WL_FIRST, WL_STEP};
pub use serve::{refuse, serve, spawn_in_memory};

/// Lamp state on the spectrometer.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Lamp {
    Off,
    /// On since this physics time.
    On(f64),
    Fault,
}

/// A finished (or running) scan.
#[derive(Debug, Clone, PartialEq)]
struct ScanRecord {
    id: u8,
    int_ms: u32,
    avg: u32,
    range: u8,
    temp_c: f64,
    shutter_open: bool,
    spectrum: Spectrum,
    flags: BTreeSet<Warning>,
}

/// The simulated instrument.
pub struct Simulator {
    cfg: SimConfig,
    gonio: Goniometer,
    optics: Optics,
    faults: FaultInjector,
    physics_rng: ChaCha8Rng,
    lamp: Lamp,
    shutter_open: bool,
    holder: HolderSlot,
    int_ms: u32,
    avg: u32,
    range: u8,
    running_scan: Option<(f64, ScanRecord)>,
    last_scan: Option<ScanRecord>,
    darks: HashMap<u32, (f64, f64)>,
    alerts_on: [bool; 2],
    checksum_required: [bool; 2],
    last_command: [Option<(u8, String, Vec<u8>)>; 2],
    gonio_latched: BTreeSet<Warning>,
    job_id: u8,
    phys: f64,
    last_update: f64,
    idle: bool,
    recovering: bool,
    /// When the device's transmitter is next free, on the clock: at the
    /// link's baud rate each line takes ten bit times a byte (8N1).
    link_free: f64,
    /// When the host's last line has arrived whole, on the clock.
    heard_at: f64,
    /// A completion alert of the goniometer (0) or the spectrometer (1) was
    /// lost and the host may still be waiting for it.
    alert_lost: [bool; 2],
    out: Vec<(f64, Vec<u8>)>,
}

fn dev_index(device: u8) -> usize {
    usize::from(device.saturating_sub(1).min(1))
}

impl Simulator {
    /// A powered-on instrument: lamp off, goniometer not homed.
    pub fn new(cfg: SimConfig) -> Self {
        let mut physics_rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        physics_rng.set_stream(0);
        Simulator {
            gonio: Goniometer::new(&cfg.motion, cfg.seed),
            optics: Optics::new(&cfg.lamp, &cfg.detector, &cfg.sample),
            faults: FaultInjector::new(cfg.faults.clone(), cfg.seed),
            physics_rng,
            lamp: Lamp::Off,
            shutter_open: true,
            holder: HolderSlot::Sample,
            int_ms: 100,
            avg: 1,
            range: 0,
            running_scan: None,
            last_scan: None,
            darks: HashMap::new(),
            alerts_on: [true; 2],
            checksum_required: [false; 2],
            last_command: [None, None],
            gonio_latched: BTreeSet::new(),
            job_id: 0,
            phys: 0.0,
            last_update: 0.0,
            idle: true,
            recovering: false,
            link_free: 0.0,
            heard_at: 0.0,
            alert_lost: [false; 2],
            out: Vec::new(),
            cfg,
        }
    }

    /// Where the axes physically stand at `now`: the reported positions less
    /// each axis's home error (`motion.zero_error_deg`).
    fn physical_pose(&self, now: f64) -> [f64; 4] {
        let p = self.gonio.positions(now);
        std::array::from_fn(|i| p[i] - self.cfg.motion.zero_error_deg[i])
    }

    /// Seconds of instrument activity so far (the clock lamp drift and warm-up follow).
    pub fn physics_time(&self) -> f64 {
        self.phys
    }

    fn tick_physics(&mut self, now: f64) {
        let dt = (now - self.last_update).max(0.0);
        if !self.paused() {
            self.phys += dt;
        }
        self.last_update = self.last_update.max(now);
    }

    /// True while the physics clock stands still: the instrument idles and the
    /// host is still recovering from a message the simulator damaged or dropped.
    fn paused(&self) -> bool {
        self.idle && (self.recovering || self.alert_lost.contains(&true))
    }

    fn update_idle(&mut self) {
        self.idle = !self.gonio.busy() && self.running_scan.is_none();
    }

    /// Seconds of warm-up left for a lamp switched on at physics time `since`;
    /// below a microsecond counts as none, so clock rounding cannot keep it warming.
    fn warmup_left(&self, since: f64) -> f64 {
        let left = since + self.cfg.lamp.warmup_s - self.phys;
        if left < 1e-6 { 0.0 } else { left }
    }

    /// When the warming lamp becomes ready, on the clock (while physics runs).
    fn lamp_ready_at(&self) -> Option<f64> {
        match self.lamp {
            Lamp::On(since) if !self.paused() => {
                let left = self.warmup_left(since);
                (left > 0.0).then_some(self.last_update + left)
            }
            _ => None,
        }
    }

    /// Earliest motion, scan or pending write, whichever comes first.
    fn next_activity(&self) -> Option<f64> {
        [
            self.gonio.next_event(),
            self.running_scan.as_ref().map(|(t, _)| *t),
            self.out.iter().map(|(t, _)| *t).reduce(f64::min),
        ]
        .into_iter()
        .flatten()
        .reduce(f64::min)
    }

    /// Earliest time something will happen on its own (an event or a pending write).
    ///
    /// The lamp becoming ready counts as an event, so on a virtual clock a
    /// host that waits for the warm-up sees it end at once.
    pub fn next_wake(&self) -> Option<f64> {
        [self.next_activity(), self.lamp_ready_at()]
            .into_iter()
            .flatten()
            .reduce(f64::min)
    }

    /// Runs every pending motion and scan to its end (skipping the lamp's
    /// warm-up) and returns everything still to be written.
    pub fn drain(&mut self) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        let mut now = self.last_update;
        while let Some(t) = self.next_activity() {
            now = now.max(t);
            self.advance(now);
            out.extend(self.take_due(now));
        }
        out
    }

    /// Bytes due for writing at `now`, in order.
    pub fn take_due(&mut self, now: f64) -> Vec<Vec<u8>> {
        let mut due: Vec<(f64, Vec<u8>)> = Vec::new();
        let mut keep = Vec::new();
        for (t, b) in self.out.drain(..) {
            if t <= now + 1e-12 {
                due.push((t, b));
            } else {
                keep.push((t, b));
            }
        }
        self.out = keep;
        due.sort_by(|a, b| a.0.total_cmp(&b.0));
        due.into_iter().map(|(_, b)| b).collect()
    }

    /// Processes every event due by `now`.
    pub fn advance(&mut self, now: f64) {
        loop {
            let t_gonio = self.gonio.next_event().filter(|t| *t <= now);
            let t_scan = self.running_scan.as_ref().map(|(t, _)| *t).filter(|t| *t <= now);
            let t = match (t_gonio, t_scan) {
                (Some(a), Some(b)) => a.min(b),
                (Some(a), None) => a,
                (None, Some(b)) => b,
                (None, None) => break,
            };
            self.tick_physics(t);
            if t_gonio == Some(t) {
                if let Some(end) = self.gonio.poll(t) {
                    self.finish_job(t, end);
                }
            } else if let Some((_, scan)) = self.running_scan.take() {
                self.finish_scan(t, scan);
            }
            self.update_idle();
        }
        self.tick_physics(now);
    }

    fn finish_job(&mut self, now: f64, end: JobEnd) {
        let (kind, alert_warning, data) = match end {
            JobEnd::Done(kind) => {
                if kind == JobKind::Home {
                    self.gonio_latched.remove(&Warning::WL);
                }
                (kind, self.gonio_warning(&[]), format!("{:02}", self.job_id))
            }
            JobEnd::Limit(kind, axis) => {
                self.gonio_latched.insert(Warning::WL);
                (kind, Some(Warning::WL), format!("{:02} {}", self.job_id, axis + 1))
            }
        };
        if self.alerts_on[0] {
            let axis = match kind {
                JobKind::Home => 0,
                JobKind::Move(a) => a,
            };
            let alert = Alert {
                device: 1,
                axis,
                busy: false,
                warning: alert_warning,
                data,
            };
            self.emit_alert(now, alert);
        }
    }

    fn finish_scan(&mut self, now: f64, scan: ScanRecord) {
        let warning = Warning::highest(scan.flags.iter().copied().chain(self.spectro_flags()));
        let id = scan.id;
        self.last_scan = Some(scan);
        if self.alerts_on[1] {
            let alert = Alert {
                device: 2,
                axis: 0,
                busy: false,
                warning,
                data: format!("{id:02}"),
            };
            self.emit_alert(now, alert);
        }
    }

    /// Encodes `lines` as one message, passes it through the fault injector and queues it.
    fn emit(&mut self, now: f64, lines: &[DeviceMessage]) -> Vec<u8> {
        let bytes: Vec<u8> = lines.iter().flat_map(|l| l.encode().into_bytes()).collect();
        self.send_bytes(now, bytes.clone());
        bytes
    }

    /// Sends a completion alert. If the fault injector keeps it from arriving
    /// in time, the host waits for it, which a clean run never does: until the
    /// host shows it has moved on, that wait is not instrument time.
    fn emit_alert(&mut self, now: f64, alert: Alert) {
        let slot = dev_index(alert.device);
        let bytes = DeviceMessage::Alert(alert).encode().into_bytes();
        let fault = self.send_bytes(now, bytes);
        if matches!(
            fault,
            Some(FaultKind::Timeout | FaultKind::Garble | FaultKind::Truncate | FaultKind::Late)
        ) {
            self.alert_lost[slot] = true;
        }
    }

    fn send_bytes(&mut self, now: f64, bytes: Vec<u8>) -> Option<FaultKind> {
        let fault = self.faults.on_message();
        if fault.is_some() {
            self.recovering = true;
        }
        let byte_s = match self.cfg.link.baud {
            0 => 0.0,
            b => 10.0 / f64::from(b),
        };
        for w in self.faults.apply(fault, bytes) {
            let wire = w.bytes.len() as f64 * byte_s;
            let at = if w.delay > 0.0 {
                // A late copy comes out of its own delay, not in the line's turn.
                now + w.delay + wire
            } else {
                let end = now.max(self.heard_at).max(self.link_free) + wire;
                self.link_free = end;
                end
            };
            self.out.push((at, w.bytes));
        }
        fault
    }

    /// Handles one complete line from the host at `now`.
    pub fn receive(&mut self, now: f64, line: &str) {
        self.advance(now);
        // The line arrived whole only after its bytes crossed the link; its reply waits for that.
        if self.cfg.link.baud > 0 {
            self.heard_at = now + (line.len() + 1) as f64 * 10.0 / f64::from(self.cfg.link.baud);
        }
        let to_gonio = line.get(1..3) == Some("01");
        let line = match self.faults.on_command(to_gonio) {
            Some(FaultKind::Reset) => {
                self.reset(now);
                return;
            }
            Some(FaultKind::GarbleIn) => {
                self.recovering = true;
                self.faults.corrupt(line)
            }
            _ => line.to_string(),
        };
        let req = match Request::decode(&line) {
            Ok(r) => r,
            Err(DecodeError::BadChecksum { .. }) => {
                // Answer with what the damaged line seems to say, so the host can match the id.
                let stripped = line.rsplit_once(':').map_or(line.as_str(), |(b, _)| b);
                if let Ok(r) = Request::decode(stripped) {
                    let reply = self.reject(&r, Rejection::BadCrc);
                    self.emit(now, &[reply]);
                }
                return;
            }
            Err(_) => return,
        };
        if req.checksum.is_none() && req.device != 0 && self.checksum_required[dev_index(req.device)] {
            let reply = self.reject(&req, Rejection::BadCrc);
            self.emit(now, &[reply]);
            return;
        }
        let devices: Vec<u8> = match req.device {
            0 => vec![1, 2],
            1 | 2 => vec![req.device],
            _ => return,
        };
        for device in devices {
            let slot = dev_index(device);
            if let (Some(id), Some((last_id, words, bytes))) = (req.id, &self.last_command[slot])
                && id == *last_id
                && req.words == *words
            {
                // A repeat of the last command: answer again, do not act again.
                let bytes = bytes.clone();
                self.send_bytes(now, bytes);
                continue;
            }
            self.recovering = false;
            if req.words != "get pos" {
                // Reading positions is how a host checks a motion it is unsure
                // of, so it may still await the alert; anything else to the same
                // device moves on. A command to the other one does not: a host
                // fetching a spectrum while the axes move still awaits their alert.
                self.alert_lost[slot] = false;
            }
            let req = Request { device, ..req.clone() };
            let lines = self.execute(now, &req);
            let bytes = self.emit(now, &lines);
            if let Some(id) = req.id {
                self.last_command[slot] = Some((id, req.words.clone(), bytes));
            }
        }
        self.update_idle();
    }

    fn reset(&mut self, now: f64) {
        // A new, unreferenced controller with the axes where they physically are.
        let motion = self.cfg.motion.clone();
        let keep_pos = self.gonio.positions(now);
        self.gonio = Goniometer::new(
            &config::MotionConfig {
                power_on: keep_pos,
                ..motion
            },
            self.cfg.seed,
        );
        self.gonio_latched.clear();
        self.last_command[0] = None;
        self.alerts_on[0] = true;
        self.checksum_required[0] = false;
        self.recovering = true;
        let id = &self.cfg.identity;
        let banner = DeviceMessage::Info(Info {
            device: 1,
            axis: 0,
            id: None,
            text: format!("BOOT {} {} {}", id.model, id.version, id.serial),
        });
        let alert = DeviceMessage::Alert(Alert {
            device: 1,
            axis: 0,
            busy: false,
            warning: Some(Warning::WH),
            data: "RESET".into(),
        });
        self.emit(now, &[banner, alert]);
        self.update_idle();
    }

    fn gonio_flags(&self) -> BTreeSet<Warning> {
        let mut f = self.gonio_latched.clone();
        if !self.gonio.homed() {
            f.insert(Warning::WH);
        }
        f
    }

    fn gonio_warning(&self, extra: &[Warning]) -> Option<Warning> {
        Warning::highest(self.gonio_flags().into_iter().chain(extra.iter().copied()))
    }

    fn spectro_flags(&self) -> BTreeSet<Warning> {
        let mut f = BTreeSet::new();
        match self.lamp {
            Lamp::Fault => {
                f.insert(Warning::FL);
            }
            Lamp::On(since) if self.warmup_left(since) > 0.0 => {
                f.insert(Warning::WW);
            }
            _ => {}
        }
        f
    }

    fn reply(&self, req: &Request, accepted: bool, extra: &[Warning], data: String) -> DeviceMessage {
        let (busy, warning) = if req.device == 1 {
            (self.gonio.busy(), self.gonio_warning(extra))
        } else {
            (
                self.running_scan.is_some(),
                Warning::highest(self.spectro_flags().into_iter().chain(extra.iter().copied())),
            )
        };
        DeviceMessage::Reply(Reply {
            device: req.device,
            axis: req.axis,
            id: req.id,
            accepted,
            busy,
            warning,
            data,
        })
    }

    fn reject(&self, req: &Request, why: Rejection) -> DeviceMessage {
        self.reply(req, false, &[], why.word().to_string())
    }

    fn info(&self, req: &Request, text: String) -> DeviceMessage {
        DeviceMessage::Info(Info {
            device: req.device,
            axis: req.axis,
            id: req.id,
            text,
        })
    }

    /// The lines the device answers one parsed command with.
    fn execute(&mut self, now: f64, req: &Request) -> Vec<DeviceMessage> {
        let words: Vec<&str> = req.words.split_whitespace().collect();
        let result = if let Some(r) = self.shared_command(req, &words) {
            r
        } else if req.device == 1 {
            self.goniometer_command(now, req, &words)
        } else {
            self.spectrometer_command(now, req, &words)
        };
        result.unwrap_or_else(|why| vec![self.reject(req, why)])
    }

    fn ok(&self, req: &Request, data: impl Into<String>) -> Result<Vec<DeviceMessage>, Rejection> {
        Ok(vec![self.reply(req, true, &[], data.into())])
    }

    fn help(&self, req: &Request) -> Result<Vec<DeviceMessage>, Rejection> {
        // At most 66 characters a topic: with a message id and the checksum,
        // an info line then just fits the protocol's 80 bytes.
        let topics: &[&str] = if req.device == 1 {
            &[
                "help home | stop | move abs <mdeg> | move geom <i> <v> <t> <r>",
                "help holder sample|white | get pos|status|error|warnings|holder",
                "help get|set maxspeed|accel|limit.min|limit.max|settle.ms",
                "help get|set occlusion.min|comm.alert|comm.checksum",
                "help clear warnings",
            ]
        } else {
            &[
                "help lamp on|off | shutter open|close | scan | get scan",
                "help get|set int|avg|range | get lamp|shutter|wl|temp|status",
                "help get|set comm.alert|comm.checksum | get warnings",
                "help clear warnings",
            ]
        };
        let mut lines: Vec<DeviceMessage> = topics.iter().map(|t| self.info(req, (*t).to_string())).collect();
        lines.push(self.reply(req, true, &[], topics.len().to_string()));
        Ok(lines)
    }

    /// Commands both devices understand: identity, help, warnings, serial-interface settings.
    fn shared_command(&mut self, req: &Request, words: &[&str]) -> Option<Result<Vec<DeviceMessage>, Rejection>> {
        let slot = dev_index(req.device);
        let known = matches!(
            words,
            ["get", "id"]
                | ["help"]
                | ["get", "warnings"]
                | ["clear", "warnings"]
                | ["get", "comm.alert" | "comm.checksum"]
                | ["set", "comm.alert" | "comm.checksum", _]
        );
        if !known {
            return None;
        }
        if req.axis != 0 {
            return Some(Err(Rejection::BadAxis));
        }
        let r = match words {
            ["get", "id"] => {
                let id = &self.cfg.identity;
                let text = format!("{} {} {}", id.model, id.version, id.serial);
                self.ok(req, text)
            }
            ["help"] => self.help(req),
            ["get", "warnings"] => {
                let flags = if req.device == 1 {
                    self.gonio_flags()
                } else {
                    self.spectro_flags()
                };
                let codes: Vec<&str> = flags.iter().map(|w| w.code()).collect();
                self.ok(
                    req,
                    format!("{} {}", codes.len(), codes.join(" ")).trim_end().to_string(),
                )
            }
            ["clear", "warnings"] => {
                if req.device == 1 {
                    self.gonio_latched.clear();
                }
                self.ok(req, "0")
            }
            ["get", "comm.alert"] => self.ok(req, u8::from(self.alerts_on[slot]).to_string()),
            ["get", _] => self.ok(req, u8::from(self.checksum_required[slot]).to_string()),
            ["set", name, v] => match *v {
                "0" | "1" => {
                    let on = *v == "1";
                    if *name == "comm.alert" {
                        self.alerts_on[slot] = on;
                    } else {
                        self.checksum_required[slot] = on;
                    }
                    self.ok(req, "0")
                }
                _ => Err(Rejection::BadData),
            },
            _ => return None,
        };
        Some(r)
    }

    fn goniometer_command(&mut self, now: f64, req: &Request, words: &[&str]) -> Result<Vec<DeviceMessage>, Rejection> {
        if req.axis > 4 {
            return Err(Rejection::BadAxis);
        }
        let whole = req.axis == 0;
        match words {
            ["home"] => {
                if !whole {
                    return Err(Rejection::BadAxis);
                }
                self.gonio.home(now).map_err(|_| Rejection::StatusBusy)?;
                self.gonio_latched.remove(&Warning::NI);
                self.job_id = req.id.unwrap_or(0);
                self.ok(req, "0")
            }
            ["move", "abs", v] => {
                if whole {
                    return Err(Rejection::BadAxis);
                }
                let mdeg: i64 = v.parse().map_err(|_| Rejection::BadData)?;
                let i = usize::from(req.axis - 1);
                let mut target = self.gonio.positions(now);
                target[i] = mdeg as f64 / 1000.0;
                if i == motion::ROT {
                    target[i] = target[i].rem_euclid(360.0);
                }
                self.start_move(now, req, JobKind::Move(req.axis), target)
            }
            ["move", "geom", a, b, c, d] => {
                if !whole {
                    return Err(Rejection::BadAxis);
                }
                let mut t = [0.0; 4];
                for (slot, v) in t.iter_mut().zip([a, b, c, d]) {
                    *slot = v.parse::<i64>().map_err(|_| Rejection::BadData)? as f64 / 1000.0;
                }
                t[motion::ROT] = t[motion::ROT].rem_euclid(360.0);
                self.start_move(now, req, JobKind::Move(0), t)
            }
            ["stop"] => {
                let stopped = self.gonio.stop(now);
                if stopped.is_some() {
                    self.gonio_latched.insert(Warning::NI);
                }
                let mut lines = vec![self.reply(req, true, &[], "0".into())];
                if let Some(kind) = stopped
                    && self.alerts_on[0]
                {
                    let axis = match kind {
                        JobKind::Home => 0,
                        JobKind::Move(a) => a,
                    };
                    // The interrupted job's completion, so a waiting host wakes.
                    lines.push(DeviceMessage::Alert(Alert {
                        device: 1,
                        axis,
                        busy: false,
                        warning: self.gonio_warning(&[]),
                        data: format!("{:02}", self.job_id),
                    }));
                }
                Ok(lines)
            }
            ["get", "pos"] => {
                let p = self.gonio.positions(now);
                let mdeg = |v: f64| ((v * 1000.0).round() as i64).to_string();
                if whole {
                    self.ok(req, p.map(mdeg).join(" "))
                } else {
                    self.ok(req, mdeg(p[usize::from(req.axis - 1)]))
                }
            }
            ["get", "status"] => {
                let s: AxisState = self.gonio.state(req.axis, now);
                self.ok(req, s.word())
            }
            ["get", "error"] => {
                let e = if whole {
                    self.gonio.errors.iter().fold(0, |a, b| a | b)
                } else {
                    self.gonio.errors[usize::from(req.axis - 1)]
                };
                self.ok(req, format!("{e:04X}"))
            }
            ["holder", slot] => {
                let slot = match *slot {
                    "sample" => HolderSlot::Sample,
                    "white" => HolderSlot::White,
                    _ => return Err(Rejection::BadData),
                };
                if self.gonio.busy() {
                    return Err(Rejection::StatusBusy);
                }
                self.holder = slot;
                self.ok(req, "0")
            }
            ["get", "holder"] => self.ok(
                req,
                match self.holder {
                    HolderSlot::Sample => "SAMPLE",
                    HolderSlot::White => "WHITE",
                },
            ),
            ["get", "occlusion.min"] if whole => self.ok(req, format!("{:.0}", self.gonio.occlusion_min * 1000.0)),
            ["set", "occlusion.min", v] if whole => {
                let mdeg: i64 = v.parse().map_err(|_| Rejection::BadData)?;
                if !(3000..=10000).contains(&mdeg) {
                    return Err(Rejection::BadData);
                }
                self.gonio.occlusion_min = mdeg as f64 / 1000.0;
                self.ok(req, "0")
            }
            ["get", name] if is_axis_setting(name) => {
                if whole {
                    return Err(Rejection::BadAxis);
                }
                let s = &self.gonio.settings[usize::from(req.axis - 1)];
                let v = match *name {
                    "maxspeed" => s.speed * 1000.0,
                    "accel" => s.accel * 1000.0,
                    "limit.min" => s.min * 1000.0,
                    "limit.max" => s.max * 1000.0,
                    _ => s.settle * 1000.0,
                };
                self.ok(
                    req,
                    if v.is_finite() {
                        format!("{v:.0}")
                    } else {
                        "NONE".into()
                    },
                )
            }
            ["set", name, v] if is_axis_setting(name) => {
                if whole {
                    return Err(Rejection::BadAxis);
                }
                if self.gonio.busy() {
                    return Err(Rejection::StatusBusy);
                }
                let x: i64 = v.parse().map_err(|_| Rejection::BadData)?;
                let i = usize::from(req.axis - 1);
                let s = &mut self.gonio.settings[i];
                let x = x as f64 / 1000.0;
                let (lo, hi) = motion::TRAVEL[i];
                match *name {
                    "maxspeed" if x > 0.0 && x <= 60.0 => s.speed = x,
                    "accel" if x > 0.0 && x <= 200.0 => s.accel = x,
                    "limit.min" if i != motion::ROT && x >= lo && x < s.max => s.min = x,
                    "limit.max" if i != motion::ROT && x <= hi && x > s.min => s.max = x,
                    "settle.ms" if (0.0..=5.0).contains(&x) => s.settle = x,
                    _ => return Err(Rejection::BadData),
                }
                self.ok(req, "0")
            }
            _ => Err(Rejection::BadCommand),
        }
    }

    fn start_move(
        &mut self,
        now: f64,
        req: &Request,
        kind: JobKind,
        target: [f64; 4],
    ) -> Result<Vec<DeviceMessage>, Rejection> {
        self.gonio.move_to(kind, now, target).map_err(|e| match e {
            MoveError::NoRef => Rejection::NoRef,
            MoveError::Limit => Rejection::Limit,
            MoveError::Occluded => Rejection::Occluded,
            MoveError::Busy => Rejection::StatusBusy,
        })?;
        self.gonio_latched.remove(&Warning::NI);
        self.job_id = req.id.unwrap_or(0);
        if let Some(fraction) = self.faults.on_move() {
            self.gonio.arm_limit_trip(fraction);
        }
        self.ok(req, "0")
    }

    fn spectrometer_command(
        &mut self,
        now: f64,
        req: &Request,
        words: &[&str],
    ) -> Result<Vec<DeviceMessage>, Rejection> {
        if req.axis != 0 {
            return Err(Rejection::BadAxis);
        }
        match words {
            ["get", "status"] => self.ok(
                req,
                if self.running_scan.is_some() {
                    "SCANNING"
                } else {
                    "READY"
                },
            ),
            ["lamp", "on"] => {
                match self.lamp {
                    Lamp::Fault => return Err(Rejection::Fault),
                    Lamp::Off => self.lamp = Lamp::On(self.phys),
                    Lamp::On(_) => {}
                }
                self.ok(req, "0")
            }
            ["lamp", "off"] => {
                self.lamp = Lamp::Off;
                self.ok(req, "0")
            }
            ["get", "lamp"] => {
                let s = match self.lamp {
                    Lamp::Off => "OFF".to_string(),
                    Lamp::Fault => "FAULT".to_string(),
                    Lamp::On(since) => {
                        let left = self.warmup_left(since);
                        if left > 0.0 {
                            format!("WARMUP {left:.1}")
                        } else {
                            "READY".to_string()
                        }
                    }
                };
                self.ok(req, s)
            }
            ["shutter", s @ ("open" | "close")] => {
                if self.running_scan.is_some() {
                    return Err(Rejection::StatusBusy);
                }
                self.shutter_open = *s == "open";
                self.ok(req, "0")
            }
            ["get", "shutter"] => self.ok(req, if self.shutter_open { "OPEN" } else { "CLOSED" }),
            ["get", "int"] => self.ok(req, self.int_ms.to_string()),
            ["get", "avg"] => self.ok(req, self.avg.to_string()),
            ["get", "range"] => self.ok(req, self.range.to_string()),
            ["set", "int", v] => {
                let ms: f64 = v.parse().map_err(|_| Rejection::BadData)?;
                if !(3.0..=30_000.0).contains(&ms) {
                    return Err(Rejection::BadData);
                }
                self.int_ms = ms.round() as u32;
                let rounded = f64::from(self.int_ms) != ms;
                Ok(vec![self.reply(
                    req,
                    true,
                    if rounded { &[Warning::NR] } else { &[] },
                    "0".into(),
                )])
            }
            ["set", "avg", v] => {
                let n: u32 = v.parse().map_err(|_| Rejection::BadData)?;
                if !(1..=100).contains(&n) {
                    return Err(Rejection::BadData);
                }
                self.avg = n;
                self.ok(req, "0")
            }
            ["set", "range", v] => {
                let r: u8 = v.parse().map_err(|_| Rejection::BadData)?;
                if r > 2 {
                    return Err(Rejection::BadData);
                }
                self.range = r;
                self.ok(req, "0")
            }
            ["scan"] => self.start_scan(now, req),
            ["get", "scan"] => self.fetch_scan(req),
            ["get", "wl"] => self.ok(req, format!("{WL_FIRST:.0} {WL_STEP:.0} {CHANNELS}")),
            ["get", "temp"] => self.ok(req, format!("{:.2}", self.optics.temperature(self.phys))),
            _ => Err(Rejection::BadCommand),
        }
    }

    fn start_scan(&mut self, now: f64, req: &Request) -> Result<Vec<DeviceMessage>, Rejection> {
        if self.running_scan.is_some() {
            return Err(Rejection::StatusBusy);
        }
        if self.lamp == Lamp::Off && self.shutter_open {
            return Err(Rejection::LampOff);
        }
        let fault = self.faults.on_scan();
        if fault == Some(FaultKind::Lamp) && matches!(self.lamp, Lamp::On(_)) {
            self.lamp = Lamp::Fault;
        }
        let temp_c = self.optics.temperature(self.phys);
        let lamp = match self.lamp {
            Lamp::On(since) => self.optics.lamp_level(self.phys - since),
            _ => 0.0,
        };
        let exposure = Exposure {
            int_ms: f64::from(self.int_ms),
            avg: self.avg,
            range: self.range,
            shutter_open: self.shutter_open,
            holder: self.holder,
            lamp,
            temp_c,
            pose: self.physical_pose(now),
        };
        let mut spectrum = self.optics.scan(&exposure, &mut self.physics_rng);
        if fault == Some(FaultKind::Saturation) {
            // A stray flash: the brightest five channels clip.
            let peak = (0..CHANNELS).max_by_key(|&i| spectrum.counts[i]).unwrap_or(0);
            let lo = peak.saturating_sub(2).min(CHANNELS - 5);
            for c in &mut spectrum.counts[lo..lo + 5] {
                *c = FULL_SCALE;
            }
            spectrum.saturated = spectrum.counts.iter().filter(|&&c| c == FULL_SCALE).count() as u32;
        }
        let mut flags = BTreeSet::new();
        if spectrum.saturated > 0 {
            flags.insert(Warning::WS);
        }
        if self.shutter_open {
            let fresh = self.darks.get(&self.int_ms).is_some_and(|(t, temp)| {
                self.phys - t <= self.cfg.detector.dark_max_age_s && (temp - temp_c).abs() <= 1.0
            });
            if !fresh {
                flags.insert(Warning::WD);
            }
        } else {
            self.darks.insert(self.int_ms, (self.phys, temp_c));
        }
        let duration = f64::from(self.avg) * (f64::from(self.int_ms) + self.cfg.detector.readout_ms) / 1000.0;
        let record = ScanRecord {
            id: req.id.unwrap_or(0),
            int_ms: self.int_ms,
            avg: self.avg,
            range: self.range,
            temp_c,
            shutter_open: self.shutter_open,
            spectrum,
            flags,
        };
        self.running_scan = Some((motion::ceil_ms(now + duration), record));
        self.ok(req, "0")
    }

    fn fetch_scan(&self, req: &Request) -> Result<Vec<DeviceMessage>, Rejection> {
        if self.running_scan.is_some() {
            return Err(Rejection::Again);
        }
        let s = self.last_scan.as_ref().ok_or(Rejection::Again)?;
        let mut lines = vec![self.info(
            req,
            format!(
                "meta scan={:02} t={} avg={} rng={} T={:.2} sat={} shutter={}",
                s.id,
                s.int_ms,
                s.avg,
                s.range,
                s.temp_c,
                s.spectrum.saturated,
                if s.shutter_open { "open" } else { "closed" }
            ),
        )];
        for (k, chunk) in s.spectrum.counts.chunks(10).enumerate() {
            let values: Vec<String> = chunk.iter().map(u32::to_string).collect();
            lines.push(self.info(req, format!("d {} {}", k * 10, values.join(" "))));
        }
        let flags: Vec<Warning> = s.flags.iter().copied().collect();
        lines.push(self.reply(req, true, &flags, s.spectrum.counts.len().to_string()));
        Ok(lines)
    }
}

fn is_axis_setting(name: &str) -> bool {
    matches!(name, "maxspeed" | "accel" | "limit.min" | "limit.max" | "settle.ms")
}

#[cfg(test)]
mod tests;
