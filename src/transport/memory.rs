//! An in-memory, full-duplex byte pipe: host on one end, simulator on the other.

use tokio::io::DuplexStream;

/// Buffer size of each direction; larger than any burst the protocol sends.
pub const PIPE_BYTES: usize = 64 * 1024;

/// A connected pair `(host_end, device_end)`.
pub fn pair() -> (DuplexStream, DuplexStream) {
    tokio::io::duplex(PIPE_BYTES)
}
