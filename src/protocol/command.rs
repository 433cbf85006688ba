//! Typed GSP commands, each a small struct with the response type it parses.
//!
//! The driver sends any [`Command`] the same way; what differs per command is
//! its address, its words, how a lost reply may be retried ([`Retry`]) and how
//! its reply is read. Angles cross the wire as integer millidegrees.

use super::message::{Info, Reply, Warning};

/// Goniometer (motion controller) address.
pub const GONIO: u8 = 1;
/// Spectrometer and lamp address.
pub const SPECTRO: u8 = 2;

/// How a command whose reply was lost may be sent again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Retry {
    /// Reads or sets state: repeating it changes nothing.
    Idempotent,
    /// Starts motion: re-issued only after reading back where the axes are.
    Motion,
    /// Starts an action (scan, lamp): repeated with the same message id, which
    /// the device answers from its last reply without acting again.
    SameId,
}

/// Where a motion command sends the axes, for reading back after a lost reply.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    /// Homing (its end pose is the device's business).
    Home,
    /// One axis (1–4) to an angle, degrees.
    Axis(u8, f64),
    /// All axes to a pose.
    Geometry(Pose),
}

impl Motion {
    /// True if `pose` (read back) is where this motion ends, within `tol` degrees.
    pub fn reached(&self, pose: &Pose, tol: f64) -> bool {
        let near = |i: usize, a: f64, b: f64| {
            let d = if i == 3 {
                ((a - b + 180.0).rem_euclid(360.0) - 180.0).abs()
            } else {
                (a - b).abs()
            };
            d <= tol
        };
        let now = pose.as_array();
        match self {
            Motion::Home => false,
            Motion::Axis(axis, deg) => {
                let i = usize::from(axis.saturating_sub(1)).min(3);
                near(i, now[i], *deg)
            }
            Motion::Geometry(p) => (0..4).all(|i| near(i, now[i], p.as_array()[i])),
        }
    }
}

/// A reply that did not have the form its command promises.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unexpected reply data {data:?}: {reason}")]
pub struct ResponseError {
    /// The data field (or info text) that was read.
    pub data: String,
    /// What was expected.
    pub reason: &'static str,
}

fn bad(data: &str, reason: &'static str) -> ResponseError {
    ResponseError {
        data: data.to_string(),
        reason,
    }
}

/// One command of the protocol.
pub trait Command {
    /// What an accepted reply means.
    type Response;
    /// Device address.
    fn device(&self) -> u8;
    /// Axis (0 for the whole device).
    fn axis(&self) -> u8 {
        0
    }
    /// Command words and arguments.
    fn words(&self) -> String;
    /// How the command may be retried.
    fn retry(&self) -> Retry {
        Retry::Idempotent
    }
    /// Where the command moves the axes, for motion commands.
    fn motion(&self) -> Option<Motion> {
        None
    }
    /// True if the reply is preceded by `#` info lines with the same id.
    fn multi_line(&self) -> bool {
        false
    }
    /// Reads an accepted reply (and its info lines).
    fn parse(&self, reply: &Reply, info: &[Info]) -> Result<Self::Response, ResponseError>;
}

/// Degrees to the wire's integer millidegrees.
pub fn to_mdeg(deg: f64) -> i64 {
    (deg * 1000.0).round() as i64
}

/// Wire millidegrees to degrees.
pub fn from_mdeg(mdeg: i64) -> f64 {
    mdeg as f64 / 1000.0
}

fn ack(reply: &Reply) -> Result<(), ResponseError> {
    let _ = reply;
    Ok(())
}

fn parse_num<T: std::str::FromStr>(text: &str, reason: &'static str) -> Result<T, ResponseError> {
    text.trim().parse().map_err(|_| bad(text, reason))
}

macro_rules! simple_command {
    ($(#[$doc:meta])* $name:ident, $device:expr, $words:expr, $retry:expr) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub struct $name;
        impl Command for $name {
            type Response = ();
            fn device(&self) -> u8 {
                $device
            }
            fn words(&self) -> String {
                $words.to_string()
            }
            fn retry(&self) -> Retry {
                $retry
            }
            fn parse(&self, reply: &Reply, _: &[Info]) -> Result<(), ResponseError> {
                ack(reply)
            }
        }
    };
}

/// `home`: find every axis's reference; completion is the alert `!01 0 IDLE -- <id>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Home;
impl Command for Home {
    type Response = ();
    fn device(&self) -> u8 {
        GONIO
    }
    fn words(&self) -> String {
        "home".into()
    }
    fn retry(&self) -> Retry {
        Retry::Motion
    }
    fn motion(&self) -> Option<Motion> {
        Some(Motion::Home)
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<(), ResponseError> {
        ack(reply)
    }
}
simple_command!(
    /// `lamp on`: start the lamp; it warms up before it is ready.
    LampOn, SPECTRO, "lamp on", Retry::Idempotent
);
simple_command!(
    /// `lamp off`.
    LampOff, SPECTRO, "lamp off", Retry::Idempotent
);

/// Identity of a device.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    /// Model name, e.g. `GSP-SIM`.
    pub model: String,
    /// Firmware version.
    pub version: String,
    /// Serial number.
    pub serial: String,
}

/// `get id`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GetId {
    /// Device to ask.
    pub device: u8,
}
impl Command for GetId {
    type Response = Identity;
    fn device(&self) -> u8 {
        self.device
    }
    fn words(&self) -> String {
        "get id".into()
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<Identity, ResponseError> {
        let mut t = reply.data.split_whitespace();
        match (t.next(), t.next(), t.next()) {
            (Some(model), Some(version), Some(serial)) => Ok(Identity {
                model: model.into(),
                version: version.into(),
                serial: serial.into(),
            }),
            _ => Err(bad(&reply.data, "model, version and serial number")),
        }
    }
}

/// `move abs <mdeg>` on one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveAbs {
    /// Axis 1–4.
    pub axis: u8,
    /// Target in degrees.
    pub deg: f64,
}
impl Command for MoveAbs {
    type Response = ();
    fn device(&self) -> u8 {
        GONIO
    }
    fn axis(&self) -> u8 {
        self.axis
    }
    fn words(&self) -> String {
        format!("move abs {}", to_mdeg(self.deg))
    }
    fn retry(&self) -> Retry {
        Retry::Motion
    }
    fn motion(&self) -> Option<Motion> {
        Some(Motion::Axis(self.axis, self.deg))
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<(), ResponseError> {
        ack(reply)
    }
}

/// The four axis positions, in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// Incidence θi (axis 1).
    pub inc: f64,
    /// Signed viewing angle θv (axis 2).
    pub rcv: f64,
    /// Receiver tilt (axis 3).
    pub tilt: f64,
    /// Sample rotation ψ (axis 4), 0–360°.
    pub rot: f64,
}

/// In words, as the user reads it: `θi 12°, θv −30°, tilt 0°, ψ 45°`.
impl std::fmt::Display for Pose {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let deg = |v: f64| format!("{v}°").replace('-', "−");
        write!(
            f,
            "θi {}, θv {}, tilt {}, ψ {}",
            deg(self.inc),
            deg(self.rcv),
            deg(self.tilt),
            deg(self.rot)
        )
    }
}

impl Pose {
    /// The pose as an array in axis order.
    pub fn as_array(&self) -> [f64; 4] {
        [self.inc, self.rcv, self.tilt, self.rot]
    }

    /// The pose from axis-ordered values.
    pub fn from_array(a: [f64; 4]) -> Pose {
        Pose {
            inc: a[0],
            rcv: a[1],
            tilt: a[2],
            rot: a[3],
        }
    }
}

/// `move geom <inc> <rcv> <tilt> <rot>`: coordinated move of all four axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveGeometry(pub Pose);
impl Command for MoveGeometry {
    type Response = ();
    fn device(&self) -> u8 {
        GONIO
    }
    fn words(&self) -> String {
        let p = self.0;
        format!(
            "move geom {} {} {} {}",
            to_mdeg(p.inc),
            to_mdeg(p.rcv),
            to_mdeg(p.tilt),
            to_mdeg(p.rot)
        )
    }
    fn retry(&self) -> Retry {
        Retry::Motion
    }
    fn motion(&self) -> Option<Motion> {
        Some(Motion::Geometry(self.0))
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<(), ResponseError> {
        ack(reply)
    }
}

/// `stop`: decelerate to a halt.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stop {
    /// Axis, 0 for all.
    pub axis: u8,
}
impl Command for Stop {
    type Response = ();
    fn device(&self) -> u8 {
        GONIO
    }
    fn axis(&self) -> u8 {
        self.axis
    }
    fn words(&self) -> String {
        "stop".into()
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<(), ResponseError> {
        ack(reply)
    }
}

/// `get pos` of all axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GetPositions;
impl Command for GetPositions {
    type Response = Pose;
    fn device(&self) -> u8 {
        GONIO
    }
    fn words(&self) -> String {
        "get pos".into()
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<Pose, ResponseError> {
        let v: Vec<i64> = reply
            .data
            .split_whitespace()
            .map(|t| parse_num(t, "four integer millidegree positions"))
            .collect::<Result<_, _>>()?;
        match v.as_slice() {
            [a, b, c, d] => Ok(Pose::from_array([
                from_mdeg(*a),
                from_mdeg(*b),
                from_mdeg(*c),
                from_mdeg(*d),
            ])),
            _ => Err(bad(&reply.data, "four integer millidegree positions")),
        }
    }
}

/// State of a goniometer axis (or of the whole goniometer: its least ready axis).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AxisState {
    /// Not referenced since power-on or reset.
    NotRef,
    /// Homing.
    Homing,
    /// Moving.
    Moving,
    /// Settling after a move.
    Settling,
    /// Ready for a command.
    Ready,
    /// Stopped by a fault.
    Fault,
}

impl AxisState {
    /// The word on the wire.
    pub fn word(self) -> &'static str {
        match self {
            AxisState::NotRef => "NOTREF",
            AxisState::Homing => "HOMING",
            AxisState::Moving => "MOVING",
            AxisState::Settling => "SETTLING",
            AxisState::Ready => "READY",
            AxisState::Fault => "FAULT",
        }
    }
}

/// State of the spectrometer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpectroState {
    /// Ready for a scan.
    Ready,
    /// Integrating or reading out.
    Scanning,
}

/// `get status` of the goniometer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GetAxisStatus {
    /// Axis, 0 for all.
    pub axis: u8,
}
impl Command for GetAxisStatus {
    type Response = AxisState;
    fn device(&self) -> u8 {
        GONIO
    }
    fn axis(&self) -> u8 {
        self.axis
    }
    fn words(&self) -> String {
        "get status".into()
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<AxisState, ResponseError> {
        [
            AxisState::NotRef,
            AxisState::Homing,
            AxisState::Moving,
            AxisState::Settling,
            AxisState::Ready,
            AxisState::Fault,
        ]
        .into_iter()
        .find(|s| s.word() == reply.data)
        .ok_or_else(|| bad(&reply.data, "an axis state word"))
    }
}

/// `get status` of the spectrometer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GetSpectroStatus;
impl Command for GetSpectroStatus {
    type Response = SpectroState;
    fn device(&self) -> u8 {
        SPECTRO
    }
    fn words(&self) -> String {
        "get status".into()
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<SpectroState, ResponseError> {
        match reply.data.as_str() {
            "READY" => Ok(SpectroState::Ready),
            "SCANNING" => Ok(SpectroState::Scanning),
            _ => Err(bad(&reply.data, "READY or SCANNING")),
        }
    }
}

/// The 16-bit error word of an axis; bits as named by the methods.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ErrorWord(pub u16);

impl ErrorWord {
    /// Bit 0: positive limit switch.
    pub const POS_LIMIT: u16 = 1 << 0;
    /// Bit 1: negative limit switch.
    pub const NEG_LIMIT: u16 = 1 << 1;
    /// Bit 2: following error.
    pub const FOLLOWING: u16 = 1 << 2;
    /// Bit 3: homing time-out.
    pub const HOMING_TIMEOUT: u16 = 1 << 3;
    /// Bit 4: stall.
    pub const STALL: u16 = 1 << 4;
    /// Bit 5: collision.
    pub const COLLISION: u16 = 1 << 5;

    /// Names of the set bits.
    pub fn names(self) -> Vec<&'static str> {
        [
            (Self::POS_LIMIT, "+limit"),
            (Self::NEG_LIMIT, "-limit"),
            (Self::FOLLOWING, "following error"),
            (Self::HOMING_TIMEOUT, "homing timeout"),
            (Self::STALL, "stall"),
            (Self::COLLISION, "collision"),
        ]
        .into_iter()
        .filter(|(bit, _)| self.0 & bit != 0)
        .map(|(_, n)| n)
        .collect()
    }
}

/// `get error`: the axis error word, four hex digits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GetError {
    /// Axis, 0 for all (bits ORed).
    pub axis: u8,
}
impl Command for GetError {
    type Response = ErrorWord;
    fn device(&self) -> u8 {
        GONIO
    }
    fn axis(&self) -> u8 {
        self.axis
    }
    fn words(&self) -> String {
        "get error".into()
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<ErrorWord, ResponseError> {
        let d = reply.data.as_str();
        if d.len() != 4 {
            return Err(bad(d, "four hex digits"));
        }
        u16::from_str_radix(d, 16)
            .map(ErrorWord)
            .map_err(|_| bad(d, "four hex digits"))
    }
}

/// `get warnings`: every active flag (`count flag...`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GetWarnings {
    /// Device.
    pub device: u8,
    /// Axis.
    pub axis: u8,
}
impl Command for GetWarnings {
    type Response = Vec<Warning>;
    fn device(&self) -> u8 {
        self.device
    }
    fn axis(&self) -> u8 {
        self.axis
    }
    fn words(&self) -> String {
        "get warnings".into()
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<Vec<Warning>, ResponseError> {
        let mut t = reply.data.split_whitespace();
        let n: usize = parse_num(t.next().unwrap_or(""), "a count of flags")?;
        let flags: Vec<Warning> = t
            .map(|c| Warning::from_code(c).ok_or_else(|| bad(c, "a warning flag")))
            .collect::<Result<_, _>>()?;
        if flags.len() != n {
            return Err(bad(&reply.data, "as many flags as the count says"));
        }
        Ok(flags)
    }
}

/// `clear warnings`: clear latched warnings and notices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClearWarnings {
    /// Device.
    pub device: u8,
}
impl Command for ClearWarnings {
    type Response = ();
    fn device(&self) -> u8 {
        self.device
    }
    fn words(&self) -> String {
        "clear warnings".into()
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<(), ResponseError> {
        ack(reply)
    }
}

/// Lamp state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LampState {
    /// Off.
    Off,
    /// Warming up; seconds left until ready.
    Warmup(f64),
    /// Stable.
    Ready,
    /// Failed.
    Fault,
}

/// In words: `off`, `warming up (42 s left)`, `ready`, `fault`.
impl std::fmt::Display for LampState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LampState::Off => f.write_str("off"),
            LampState::Warmup(left) => write!(f, "warming up ({left:.0} s left)"),
            LampState::Ready => f.write_str("ready"),
            LampState::Fault => f.write_str("fault"),
        }
    }
}

/// `get lamp`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GetLamp;
impl Command for GetLamp {
    type Response = LampState;
    fn device(&self) -> u8 {
        SPECTRO
    }
    fn words(&self) -> String {
        "get lamp".into()
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<LampState, ResponseError> {
        let mut t = reply.data.split_whitespace();
        match (t.next(), t.next()) {
            (Some("OFF"), None) => Ok(LampState::Off),
            (Some("READY"), None) => Ok(LampState::Ready),
            (Some("FAULT"), None) => Ok(LampState::Fault),
            (Some("WARMUP"), Some(s)) => Ok(LampState::Warmup(parse_num(s, "seconds left")?)),
            _ => Err(bad(&reply.data, "OFF, WARMUP <s>, READY or FAULT")),
        }
    }
}

/// `shutter open` / `shutter close`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shutter {
    /// Open (true) or close.
    pub open: bool,
}
impl Command for Shutter {
    type Response = ();
    fn device(&self) -> u8 {
        SPECTRO
    }
    fn words(&self) -> String {
        if self.open { "shutter open" } else { "shutter close" }.into()
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<(), ResponseError> {
        ack(reply)
    }
}

/// What sits in the sample holder's beam position.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HolderSlot {
    /// The sample under test.
    Sample,
    /// The white reference standard.
    White,
}

/// `holder sample` / `holder white`: slide the sample or the white standard into the beam.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Holder(pub HolderSlot);
impl Command for Holder {
    type Response = ();
    fn device(&self) -> u8 {
        GONIO
    }
    fn words(&self) -> String {
        match self.0 {
            HolderSlot::Sample => "holder sample",
            HolderSlot::White => "holder white",
        }
        .into()
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<(), ResponseError> {
        ack(reply)
    }
}

/// `set <name> <value>` on any device.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Set {
    /// Device.
    pub device: u8,
    /// Axis (0 for device-wide settings).
    pub axis: u8,
    /// Setting name (`int`, `avg`, `range`, `maxspeed`, `comm.alert`, ...).
    pub name: String,
    /// Value as written on the wire.
    pub value: String,
}
impl Command for Set {
    type Response = ();
    fn device(&self) -> u8 {
        self.device
    }
    fn axis(&self) -> u8 {
        self.axis
    }
    fn words(&self) -> String {
        format!("set {} {}", self.name, self.value)
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<(), ResponseError> {
        ack(reply)
    }
}

/// `get <name>` of any setting; the raw data field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Get {
    /// Device.
    pub device: u8,
    /// Axis.
    pub axis: u8,
    /// Setting name.
    pub name: String,
}
impl Command for Get {
    type Response = String;
    fn device(&self) -> u8 {
        self.device
    }
    fn axis(&self) -> u8 {
        self.axis
    }
    fn words(&self) -> String {
        format!("get {}", self.name)
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<String, ResponseError> {
        Ok(reply.data.clone())
    }
}

/// `scan`: start an exposure; completion is the alert `!02 0 IDLE -- <id>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StartScan;
impl Command for StartScan {
    type Response = ();
    fn device(&self) -> u8 {
        SPECTRO
    }
    fn words(&self) -> String {
        "scan".into()
    }
    fn retry(&self) -> Retry {
        Retry::SameId
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<(), ResponseError> {
        ack(reply)
    }
}

/// A fetched spectrum of raw counts.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Message id of the `scan` command that took it.
    pub scan_id: u8,
    /// Integration time, ms.
    pub int_ms: u32,
    /// Number of averaged exposures.
    pub avg: u32,
    /// Gain range (0 ×1, 1 ×1/10, 2 ×1/100).
    pub range: u8,
    /// Detector temperature, °C.
    pub temp_c: f64,
    /// Channels at or above full scale.
    pub saturated: u32,
    /// Shutter was closed (a dark).
    pub dark: bool,
    /// Counts per channel, 380–780 nm.
    pub counts: Vec<u32>,
    /// Highest warning of the fetch reply.
    pub warning: Option<Warning>,
}

/// `get scan`: fetch the last completed scan as `#` lines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FetchScan;
impl Command for FetchScan {
    type Response = Scan;
    fn device(&self) -> u8 {
        SPECTRO
    }
    fn words(&self) -> String {
        "get scan".into()
    }
    fn multi_line(&self) -> bool {
        true
    }
    fn parse(&self, reply: &Reply, info: &[Info]) -> Result<Scan, ResponseError> {
        let n: usize = parse_num(&reply.data, "a channel count")?;
        let meta = info
            .first()
            .and_then(|i| i.text.strip_prefix("meta "))
            .ok_or_else(|| bad("", "a meta line first"))?;
        let mut scan = Scan {
            scan_id: 0,
            int_ms: 0,
            avg: 0,
            range: 0,
            temp_c: f64::NAN,
            saturated: 0,
            dark: false,
            counts: Vec::with_capacity(n),
            warning: reply.warning,
        };
        for kv in meta.split_whitespace() {
            let (k, v) = kv.split_once('=').ok_or_else(|| bad(kv, "key=value"))?;
            match k {
                "scan" => scan.scan_id = parse_num(v, "scan id")?,
                "t" => scan.int_ms = parse_num(v, "integration ms")?,
                "avg" => scan.avg = parse_num(v, "averages")?,
                "rng" => scan.range = parse_num(v, "range")?,
                "T" => scan.temp_c = parse_num(v, "temperature")?,
                "sat" => scan.saturated = parse_num(v, "saturated count")?,
                "shutter" => scan.dark = v == "closed",
                _ => {}
            }
        }
        for line in &info[1..] {
            let mut t = line.text.split_whitespace();
            if t.next() != Some("d") {
                return Err(bad(&line.text, "a data line `d <first> <counts...>`"));
            }
            let first: usize = parse_num(t.next().unwrap_or(""), "first channel index")?;
            if first != scan.counts.len() {
                return Err(bad(&line.text, "data lines in channel order"));
            }
            for c in t {
                scan.counts.push(parse_num(c, "integer counts")?);
            }
        }
        if scan.counts.len() != n {
            return Err(bad(&reply.data, "as many counts as the reply says"));
        }
        Ok(scan)
    }
}

/// The spectrometer's wavelength grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wavelengths {
    /// First channel, nm.
    pub first_nm: f64,
    /// Channel spacing, nm.
    pub step_nm: f64,
    /// Number of channels.
    pub count: usize,
}

impl Wavelengths {
    /// Every channel's wavelength.
    pub fn all(&self) -> Vec<f64> {
        (0..self.count)
            .map(|i| self.first_nm + self.step_nm * i as f64)
            .collect()
    }
}

/// `get wl`: `<first> <step> <count>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GetWavelengths;
impl Command for GetWavelengths {
    type Response = Wavelengths;
    fn device(&self) -> u8 {
        SPECTRO
    }
    fn words(&self) -> String {
        "get wl".into()
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<Wavelengths, ResponseError> {
        let t: Vec<&str> = reply.data.split_whitespace().collect();
        match t.as_slice() {
            [a, b, c] => Ok(Wavelengths {
                first_nm: parse_num(a, "first wavelength")?,
                step_nm: parse_num(b, "wavelength step")?,
                count: parse_num(c, "channel count")?,
            }),
            _ => Err(bad(&reply.data, "first, step and count")),
        }
    }
}

/// `get temp`: detector temperature, °C.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GetTemperature;
impl Command for GetTemperature {
    type Response = f64;
    fn device(&self) -> u8 {
        SPECTRO
    }
    fn words(&self) -> String {
        "get temp".into()
    }
    fn parse(&self, reply: &Reply, _: &[Info]) -> Result<f64, ResponseError> {
        parse_num(&reply.data, "a temperature in °C")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reply(data: &str) -> Reply {
        Reply {
            device: 2,
            axis: 0,
            id: Some(3),
            accepted: true,
            busy: false,
            warning: None,
            data: data.into(),
        }
    }

    fn info(text: &str) -> Info {
        Info {
            device: 2,
            axis: 0,
            id: Some(3),
            text: text.into(),
        }
    }

    #[test]
    fn move_geometry_writes_millidegrees() {
        let m = MoveGeometry(Pose {
            inc: 60.0,
            rcv: -20.0,
            tilt: 0.0,
            rot: 45.0,
        });
        assert_eq!(m.words(), "move geom 60000 -20000 0 45000");
        assert_eq!(m.retry(), Retry::Motion);
    }

    #[test]
    fn positions_parse_into_degrees() {
        let p = GetPositions.parse(&reply("60000 -20001 0 45000"), &[]).unwrap();
        assert_eq!(
            p,
            Pose {
                inc: 60.0,
                rcv: -20.001,
                tilt: 0.0,
                rot: 45.0
            }
        );
        assert!(GetPositions.parse(&reply("1 2 3"), &[]).is_err());
    }

    #[test]
    fn fetched_scan_parses_meta_and_counts_in_order() {
        let lines = [
            info("meta scan=12 t=100 avg=3 rng=0 T=25.31 sat=0 shutter=open"),
            info("d 0 1 2 3"),
            info("d 3 4 5"),
        ];
        let s = FetchScan.parse(&reply("5"), &lines).unwrap();
        assert_eq!((s.scan_id, s.int_ms, s.avg, s.range, s.dark), (12, 100, 3, 0, false));
        assert_eq!(s.counts, [1, 2, 3, 4, 5]);
        let out_of_order = [lines[0].clone(), lines[2].clone(), lines[1].clone()];
        assert!(FetchScan.parse(&reply("5"), &out_of_order).is_err());
        assert!(FetchScan.parse(&reply("6"), &lines).is_err());
    }

    #[test]
    fn lamp_and_error_word_parse() {
        assert_eq!(
            GetLamp.parse(&reply("WARMUP 12.5"), &[]).unwrap(),
            LampState::Warmup(12.5)
        );
        assert!(GetLamp.parse(&reply("WARM"), &[]).is_err());
        let e = GetError { axis: 2 }.parse(&reply("0011"), &[]).unwrap();
        assert_eq!(e.names(), ["+limit", "stall"]);
    }
}
