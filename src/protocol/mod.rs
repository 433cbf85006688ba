//! GSP ASCII v1: pure encoding and decoding of the wire protocol.
//!
//! Layer 1. Knows bytes and lines, never ports, clocks or devices; both the
//! driver and the simulator build on it, and the golden transcripts in
//! `protocol/transcripts/` pin what it writes.

pub mod codec;
pub mod command;
pub mod lrc;
pub mod message;
pub mod transcript;

pub use codec::{Frame, FramedIo, Framer, NoiseKind, DEVICE_STARTS, HOST_STARTS};
pub use message::{Alert, DecodeError, DeviceMessage, Info, Rejection, Reply, Request, Warning, MAX_LINE};
