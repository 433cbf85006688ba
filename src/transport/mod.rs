//! Byte streams to an instrument: serial port, TCP, in-memory pair, scripted mock.
//!
//! Layer 2. A transport is any `AsyncRead + AsyncWrite`; the driver is generic
//! over it and never learns which one it has. Read timeouts are applied by the
//! driver around every read (`tokio::time::timeout`), the same for every
//! transport, because tokio-serial ignores `set_timeout`. [`tap`] hands every
//! byte in and out to a recorder.

pub mod memory;
pub mod mock;
pub mod replay;
pub mod serial;
pub mod tap;
pub mod tcp;

use tokio::io::{AsyncRead, AsyncWrite};

/// What the driver needs of a byte stream.
pub trait Transport: AsyncRead + AsyncWrite + Unpin + Send + 'static {}
impl<T: AsyncRead + AsyncWrite + Unpin + Send + 'static> Transport for T {}

/// A transport chosen at run time (serial, TCP, in-memory).
pub type BoxedTransport = Box<dyn Transport>;

/// Why a transport could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The serial port could not be opened or configured.
    #[error("cannot open serial port {path} at {baud} baud: {source}")]
    Serial {
        /// Device path.
        path: String,
        /// Requested baud rate.
        baud: u32,
        /// The port library's error.
        source: tokio_serial::Error,
    },
    /// The serial ports could not be listed.
    #[error("cannot list serial ports: {0}")]
    Enumerate(tokio_serial::Error),
    /// The TCP connection failed.
    #[error("cannot connect to {addr}: {source}")]
    Tcp {
        /// Address.
        addr: String,
        /// The socket error.
        source: std::io::Error,
    },
}
