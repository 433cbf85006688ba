//! The three kinds of GSP ASCII v1 line and their exact text form.
//!
//! A host sends [`Request`]s (`/DD A ID words:CC`); a device sends [`Reply`],
//! [`Info`] and [`Alert`] lines (`@`, `#`, `!`). Encoding always writes the
//! checksum; decoding verifies it when present. Nothing here performs I/O.

use std::fmt;

use super::lrc::{lrc, split_checksum};

/// Longest line either side may send, terminator included.
pub const MAX_LINE: usize = 80;

/// Why a line could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The line does not start with the character its direction requires.
    #[error("line does not start with {expected}")]
    BadStart {
        /// The start characters that would have been accepted.
        expected: &'static str,
    },
    /// The checksum suffix does not match the body.
    #[error("checksum mismatch: line says {found:02X}, body sums to {computed:02X}")]
    BadChecksum {
        /// Checksum written in the line.
        found: u8,
        /// Checksum computed from the body.
        computed: u8,
    },
    /// A field is missing or not of its form.
    #[error("malformed {field}: {text:?}")]
    Malformed {
        /// Which field was wrong.
        field: &'static str,
        /// The offending text.
        text: String,
    },
}

fn malformed(field: &'static str, text: &str) -> DecodeError {
    DecodeError::Malformed {
        field,
        text: text.to_string(),
    }
}

/// Warning and fault flags, declared in order of precedence (highest first).
///
/// A reply carries the highest-precedence flag active for what it addresses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Warning {
    /// Fault: lamp failed.
    FL,
    /// Fault: axis stalled.
    FS,
    /// Fault: limit switch fault.
    FE,
    /// Fault: collision detected.
    FC,
    /// Fault: over-temperature.
    FT,
    /// Warning: a limit switch was hit; the axis stopped.
    WL,
    /// Warning: not homed.
    WH,
    /// Warning: lamp still warming up.
    WW,
    /// Warning: the scan saturated.
    WS,
    /// Warning: the dark reference is stale.
    WD,
    /// Notice: a move was interrupted.
    NI,
    /// Notice: a value was rounded.
    NR,
}

impl Warning {
    /// Every flag, highest precedence first.
    pub const ALL: [Warning; 12] = [
        Warning::FL,
        Warning::FS,
        Warning::FE,
        Warning::FC,
        Warning::FT,
        Warning::WL,
        Warning::WH,
        Warning::WW,
        Warning::WS,
        Warning::WD,
        Warning::NI,
        Warning::NR,
    ];

    /// The two-letter code on the wire.
    pub fn code(self) -> &'static str {
        match self {
            Warning::FL => "FL",
            Warning::FS => "FS",
            Warning::FE => "FE",
            Warning::FC => "FC",
            Warning::FT => "FT",
            Warning::WL => "WL",
            Warning::WH => "WH",
            Warning::WW => "WW",
            Warning::WS => "WS",
            Warning::WD => "WD",
            Warning::NI => "NI",
            Warning::NR => "NR",
        }
    }

    /// True for the `F*` flags, which stop the affected subsystem.
    pub fn is_fault(self) -> bool {
        self.code().starts_with('F')
    }

    /// Parses a two-letter code; `--` (no flag) is handled by the caller.
    pub fn from_code(code: &str) -> Option<Warning> {
        Warning::ALL.into_iter().find(|w| w.code() == code)
    }

    /// The highest-precedence flag of a set, if any.
    pub fn highest(flags: impl IntoIterator<Item = Warning>) -> Option<Warning> {
        flags.into_iter().min()
    }
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.code())
    }
}

fn warning_field(w: Option<Warning>) -> &'static str {
    w.map_or("--", Warning::code)
}

fn parse_warning(text: &str) -> Result<Option<Warning>, DecodeError> {
    if text == "--" {
        return Ok(None);
    }
    Warning::from_code(text)
        .map(Some)
        .ok_or_else(|| malformed("warning flag", text))
}

/// Why a device refused a command (the data field of an `RJ` reply).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Rejection {
    /// Unknown command word.
    BadCommand,
    /// An argument is missing, malformed or out of range.
    BadData,
    /// The axis does not exist or does not take this command.
    BadAxis,
    /// The command's checksum did not match.
    BadCrc,
    /// Not possible yet (data not ready); ask again later.
    Again,
    /// The axis is not homed.
    NoRef,
    /// The target is outside the axis's travel.
    Limit,
    /// The target or the path brings the detector too close to the source.
    Occluded,
    /// The lamp is off.
    LampOff,
    /// The addressed axis or device is busy.
    StatusBusy,
    /// The addressed subsystem is in a fault state.
    Fault,
}

impl Rejection {
    /// Every reason, in specification order.
    pub const ALL: [Rejection; 11] = [
        Rejection::BadCommand,
        Rejection::BadData,
        Rejection::BadAxis,
        Rejection::BadCrc,
        Rejection::Again,
        Rejection::NoRef,
        Rejection::Limit,
        Rejection::Occluded,
        Rejection::LampOff,
        Rejection::StatusBusy,
        Rejection::Fault,
    ];

    /// The word on the wire.
    pub fn word(self) -> &'static str {
        match self {
            Rejection::BadCommand => "BADCOMMAND",
            Rejection::BadData => "BADDATA",
            Rejection::BadAxis => "BADAXIS",
            Rejection::BadCrc => "BADCRC",
            Rejection::Again => "AGAIN",
            Rejection::NoRef => "NOREF",
            Rejection::Limit => "LIMIT",
            Rejection::Occluded => "OCCLUDED",
            Rejection::LampOff => "LAMPOFF",
            Rejection::StatusBusy => "STATUSBUSY",
            Rejection::Fault => "FAULT",
        }
    }

    /// Parses a rejection word.
    pub fn from_word(word: &str) -> Option<Rejection> {
        Rejection::ALL.into_iter().find(|r| r.word() == word)
    }
}

impl fmt::Display for Rejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.word())
    }
}

/// Host → device: `/DD A ID words[:CC]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Request {
    /// Device address: 01 goniometer, 02 spectrometer and lamp, 00 broadcast.
    pub device: u8,
    /// Axis, 0 for the whole device.
    pub axis: u8,
    /// Message id 0–99, echoed in the reply.
    pub id: Option<u8>,
    /// The command words and arguments, single-space separated.
    pub words: String,
    /// Checksum as received (decoding only; encoding always computes it).
    pub checksum: Option<u8>,
}

impl Request {
    /// A request with a message id; the checksum is computed on encoding.
    pub fn new(device: u8, axis: u8, id: Option<u8>, words: impl Into<String>) -> Self {
        Request {
            device,
            axis,
            id,
            words: words.into(),
            checksum: None,
        }
    }

    /// The body between `/` and `:`.
    pub fn body(&self) -> String {
        match self.id {
            Some(id) => format!("{:02} {} {:02} {}", self.device, self.axis, id, self.words),
            None => format!("{:02} {} {}", self.device, self.axis, self.words),
        }
    }

    /// The full line, checksum and `\n` included.
    pub fn encode(&self) -> String {
        let body = self.body();
        format!("/{body}:{:02X}\n", lrc(body.as_bytes()))
    }

    /// Decodes one host line (terminator already removed).
    ///
    /// The axis may be omitted (`/02 lamp on`); a one-character number is the
    /// axis, a two-character number the message id.
    pub fn decode(line: &str) -> Result<Request, DecodeError> {
        let rest = line.strip_prefix('/').ok_or(DecodeError::BadStart { expected: "/" })?;
        let (body, checksum) = split_checksum(rest).map_err(|_| malformed("checksum", rest))?;
        if let Some(found) = checksum {
            let computed = lrc(body.as_bytes());
            if found != computed {
                return Err(DecodeError::BadChecksum { found, computed });
            }
        }
        let mut tokens = body.split_whitespace().peekable();
        let dev = tokens.next().ok_or_else(|| malformed("device", body))?;
        let device = parse_number(dev, 2, "device")?;
        let mut axis = 0;
        let mut id = None;
        if let Some(t) = tokens.peek().copied()
            && t.len() == 1
            && t.bytes().all(|b| b.is_ascii_digit())
        {
            axis = parse_number(t, 1, "axis")?;
            tokens.next();
        }
        if let Some(t) = tokens.peek().copied()
            && t.len() == 2
            && t.bytes().all(|b| b.is_ascii_digit())
        {
            id = Some(parse_number(t, 2, "message id")?);
            tokens.next();
        }
        let words: Vec<&str> = tokens.collect();
        if words.is_empty() {
            return Err(malformed("command", body));
        }
        Ok(Request {
            device,
            axis,
            id,
            words: words.join(" "),
            checksum,
        })
    }
}

fn parse_number(text: &str, width: usize, field: &'static str) -> Result<u8, DecodeError> {
    if text.len() != width || !text.bytes().all(|b| b.is_ascii_digit()) {
        return Err(malformed(field, text));
    }
    text.parse().map_err(|_| malformed(field, text))
}

/// Device → host reply: `@DD A ID FL STATUS WW DATA:CC`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    /// Replying device.
    pub device: u8,
    /// Axis the command addressed.
    pub axis: u8,
    /// The request's message id, when it had one.
    pub id: Option<u8>,
    /// `OK` (true) or `RJ` (false).
    pub accepted: bool,
    /// `BUSY` (true) or `IDLE` (false).
    pub busy: bool,
    /// Highest active warning.
    pub warning: Option<Warning>,
    /// The data field: values, or the rejection reason.
    pub data: String,
}

impl Reply {
    /// The rejection reason of an `RJ` reply.
    pub fn rejection(&self) -> Option<Rejection> {
        if self.accepted {
            None
        } else {
            Rejection::from_word(self.data.split_whitespace().next().unwrap_or(""))
        }
    }
}

/// Device → host information line: `#DD A ID TEXT:CC` (multi-line data, banner).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Info {
    /// Sending device.
    pub device: u8,
    /// Axis.
    pub axis: u8,
    /// The id of the request this belongs to; none for the boot banner.
    pub id: Option<u8>,
    /// Free text; never starts with a two-digit number.
    pub text: String,
}

/// Device → host unsolicited alert: `!DD A STATUS WW DATA:CC`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Alert {
    /// Sending device.
    pub device: u8,
    /// Axis concerned.
    pub axis: u8,
    /// `BUSY` (true) or `IDLE` (false).
    pub busy: bool,
    /// Highest active warning.
    pub warning: Option<Warning>,
    /// Data: `0` for motion, the scan's message id for a scan, `RESET` after a reboot.
    pub data: String,
}

/// Any line a device sends.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DeviceMessage {
    /// `@` reply.
    Reply(Reply),
    /// `#` information.
    Info(Info),
    /// `!` alert.
    Alert(Alert),
}

fn status_word(busy: bool) -> &'static str {
    if busy { "BUSY" } else { "IDLE" }
}

fn with_id(device: u8, axis: u8, id: Option<u8>) -> String {
    match id {
        Some(id) => format!("{device:02} {axis} {id:02}"),
        None => format!("{device:02} {axis}"),
    }
}

impl DeviceMessage {
    /// The body between the start character and `:`.
    pub fn body(&self) -> String {
        match self {
            DeviceMessage::Reply(r) => format!(
                "{} {} {} {} {}",
                with_id(r.device, r.axis, r.id),
                if r.accepted { "OK" } else { "RJ" },
                status_word(r.busy),
                warning_field(r.warning),
                r.data
            ),
            DeviceMessage::Info(i) => format!("{} {}", with_id(i.device, i.axis, i.id), i.text),
            DeviceMessage::Alert(a) => format!(
                "{:02} {} {} {} {}",
                a.device,
                a.axis,
                status_word(a.busy),
                warning_field(a.warning),
                a.data
            ),
        }
    }

    /// The start character of this kind of line.
    pub fn start(&self) -> char {
        match self {
            DeviceMessage::Reply(_) => '@',
            DeviceMessage::Info(_) => '#',
            DeviceMessage::Alert(_) => '!',
        }
    }

    /// The full line, checksum and `\r\n` included.
    pub fn encode(&self) -> String {
        let body = self.body();
        format!("{}{body}:{:02X}\r\n", self.start(), lrc(body.as_bytes()))
    }

    /// Decodes one device line (terminator already removed).
    pub fn decode(line: &str) -> Result<DeviceMessage, DecodeError> {
        let mut chars = line.chars();
        let start = chars.next().ok_or(DecodeError::BadStart { expected: "@#!" })?;
        if !matches!(start, '@' | '#' | '!') {
            return Err(DecodeError::BadStart { expected: "@#!" });
        }
        let rest = chars.as_str();
        let (body, checksum) = split_checksum(rest).map_err(|_| malformed("checksum", rest))?;
        if let Some(found) = checksum {
            let computed = lrc(body.as_bytes());
            if found != computed {
                return Err(DecodeError::BadChecksum { found, computed });
            }
        }
        let tokens: Vec<&str> = body.split(' ').collect();
        if tokens.len() < 2 || tokens.iter().any(|t| t.is_empty()) {
            return Err(malformed("line", body));
        }
        let device = parse_number(tokens[0], 2, "device")?;
        let axis = parse_number(tokens[1], 1, "axis")?;
        let mut at = 2;
        let id_here = |t: Option<&&str>| t.is_some_and(|t| t.len() == 2 && t.bytes().all(|b| b.is_ascii_digit()));
        let id = if start != '!' && id_here(tokens.get(at)) {
            at += 1;
            Some(parse_number(tokens[at - 1], 2, "message id")?)
        } else {
            None
        };
        let field = |i: usize, name: &'static str| tokens.get(i).copied().ok_or_else(|| malformed(name, body));
        match start {
            '@' => {
                let accepted = match field(at, "reply flag")? {
                    "OK" => true,
                    "RJ" => false,
                    other => return Err(malformed("reply flag", other)),
                };
                let busy = parse_status(field(at + 1, "status")?)?;
                let warning = parse_warning(field(at + 2, "warning flag")?)?;
                let data = tokens
                    .get(at + 3..)
                    .filter(|d| !d.is_empty())
                    .ok_or_else(|| malformed("data", body))?;
                Ok(DeviceMessage::Reply(Reply {
                    device,
                    axis,
                    id,
                    accepted,
                    busy,
                    warning,
                    data: data.join(" "),
                }))
            }
            '#' => {
                let text = tokens
                    .get(at..)
                    .filter(|d| !d.is_empty())
                    .ok_or_else(|| malformed("text", body))?;
                Ok(DeviceMessage::Info(Info {
                    device,
                    axis,
                    id,
                    text: text.join(" "),
                }))
            }
            _ => {
                let busy = parse_status(field(at, "status")?)?;
                let warning = parse_warning(field(at + 1, "warning flag")?)?;
                let data = tokens
                    .get(at + 2..)
                    .filter(|d| !d.is_empty())
                    .ok_or_else(|| malformed("data", body))?;
                Ok(DeviceMessage::Alert(Alert {
                    device,
                    axis,
                    busy,
                    warning,
                    data: data.join(" "),
                }))
            }
        }
    }
}

fn parse_status(text: &str) -> Result<bool, DecodeError> {
    match text {
        "BUSY" => Ok(true),
        "IDLE" => Ok(false),
        other => Err(malformed("status", other)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_encodes_with_id_and_checksum() {
        let r = Request::new(1, 2, Some(7), "move abs 30000");
        let line = r.encode();
        assert!(line.starts_with("/01 2 07 move abs 30000:"));
        assert!(line.ends_with('\n'));
        let back = Request::decode(line.trim_end()).unwrap();
        assert_eq!(
            (back.device, back.axis, back.id, back.words.as_str()),
            (1, 2, Some(7), "move abs 30000")
        );
    }

    #[test]
    fn request_without_axis_takes_a_two_digit_number_as_the_id() {
        let r = Request::decode("/02 12 scan").unwrap();
        assert_eq!((r.device, r.axis, r.id, r.words.as_str()), (2, 0, Some(12), "scan"));
        let r = Request::decode("/01 1 get status").unwrap();
        assert_eq!((r.axis, r.id), (1, None));
        let r = Request::decode("/02 lamp on").unwrap();
        assert_eq!((r.axis, r.id, r.words.as_str()), (0, None, "lamp on"));
    }

    #[test]
    fn request_with_wrong_checksum_is_refused() {
        assert!(matches!(
            Request::decode("/1 1 move abs 45000:39"),
            Err(DecodeError::BadChecksum {
                found: 0x39,
                computed: 0x38
            })
        ));
        assert!(matches!(
            Request::decode("/01 1 move abs 45000:09"),
            Err(DecodeError::BadChecksum {
                found: 0x09,
                computed: 0x08
            })
        ));
        assert!(Request::decode("/01 1 move abs 45000:08").is_ok());
    }

    #[test]
    fn reply_round_trips_and_names_its_rejection() {
        let m = DeviceMessage::Reply(Reply {
            device: 1,
            axis: 0,
            id: Some(1),
            accepted: false,
            busy: false,
            warning: None,
            data: "OCCLUDED".into(),
        });
        let line = m.encode();
        assert!(line.starts_with("@01 0 01 RJ IDLE -- OCCLUDED:"));
        let back = DeviceMessage::decode(line.trim_end()).unwrap();
        assert_eq!(back, m);
        let DeviceMessage::Reply(r) = back else { panic!() };
        assert_eq!(r.rejection(), Some(Rejection::Occluded));
    }

    #[test]
    fn info_and_alert_decode() {
        let i = DeviceMessage::decode("#02 0 12 d 0 1543 1602").unwrap();
        assert_eq!(
            i,
            DeviceMessage::Info(Info {
                device: 2,
                axis: 0,
                id: Some(12),
                text: "d 0 1543 1602".into()
            })
        );
        let a = DeviceMessage::decode("!02 0 IDLE -- 12").unwrap();
        assert_eq!(
            a,
            DeviceMessage::Alert(Alert {
                device: 2,
                axis: 0,
                busy: false,
                warning: None,
                data: "12".into()
            })
        );
    }

    #[test]
    fn warnings_rank_faults_over_warnings_over_notices() {
        assert_eq!(
            Warning::highest([Warning::NR, Warning::WH, Warning::FL]),
            Some(Warning::FL)
        );
        assert_eq!(Warning::highest([Warning::NI, Warning::WS]), Some(Warning::WS));
        assert_eq!(Warning::highest([]), None);
        assert!(Warning::FT.is_fault() && !Warning::WL.is_fault());
    }
}
