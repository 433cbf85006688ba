//! TCP transport, for serial-to-network bridges and `gonio sim --tcp`.

use tokio::net::TcpStream;

use super::TransportError;

/// Connects to `addr` (`host:port`) with Nagle's delay off, since the protocol is line-at-a-time.
pub async fn connect(addr: &str) -> Result<TcpStream, TransportError> {
    let stream = TcpStream::connect(addr).await.map_err(|source| TransportError::Tcp {
        addr: addr.to_string(),
        source,
    })?;
    stream.set_nodelay(true).map_err(|source| TransportError::Tcp {
        addr: addr.to_string(),
        source,
    })?;
    Ok(stream)
}
