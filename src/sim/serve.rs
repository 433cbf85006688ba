//! Runs a [`Simulator`] over a byte stream on the tokio clock.
//!
//! Under a paused runtime the clock jumps to the next event whenever every
//! task waits, so moves and integrations take no wall time; under a normal
//! runtime they take real time (`gonio sim --realtime`).

use std::io;
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, DuplexStream};
use tokio::task::JoinHandle;
use tokio::time::Instant;

use super::{SimConfig, Simulator};
use crate::protocol::{Alert, DeviceMessage, Frame, FramedIo, HOST_STARTS};
use crate::transport::memory;

fn secs_since(origin: Instant) -> f64 {
    origin.elapsed().as_secs_f64()
}

async fn sleep_until_wake(origin: Instant, wake: Option<f64>) {
    match wake {
        // Whole microseconds, so a millisecond-tick event maps exactly onto tokio's tick.
        Some(t) => tokio::time::sleep_until(origin + Duration::from_micros((t.max(0.0) * 1e6).round() as u64)).await,
        None => std::future::pending().await,
    }
}

/// Serves `sim` over `io` until the host closes the stream. `origin` is the
/// instant the simulator's clock reads zero, kept across connections.
pub async fn serve<S: AsyncRead + AsyncWrite + Unpin>(sim: &mut Simulator, origin: Instant, io: S) -> io::Result<()> {
    let mut framed = FramedIo::new(io, HOST_STARTS);
    // The simulator's time never runs backwards, and a wake-up counts as
    // reaching its deadline even where nanosecond rounding says otherwise.
    let mut now = secs_since(origin);
    loop {
        for chunk in sim.take_due(now) {
            framed.write_all(&chunk).await?;
        }
        let wake = sim.next_wake();
        tokio::select! {
            biased;
            frame = framed.read_frame() => {
                now = now.max(secs_since(origin));
                match frame? {
                    None => return Ok(()),
                    Some(Frame::Line(line)) => sim.receive(now, &line),
                    Some(Frame::Noise { kind, bytes }) => {
                        tracing::debug!(?kind, bytes = %String::from_utf8_lossy(&bytes), "simulator discarded noise");
                    }
                }
            }
            () = sleep_until_wake(origin, wake) => {
                now = now.max(secs_since(origin)).max(wake.unwrap_or(now));
                sim.advance(now);
            }
        }
    }
}

/// Most a refused host may send before its connection is dropped regardless.
const REFUSED_INPUT: usize = 4096;

/// Turns away a host while another is served: the alert `!01 0 IDLE -- INUSE`,
/// then the end of the stream. What the host sent meanwhile is read (up to a
/// bound) until it closes, so the close is orderly and the alert is not lost
/// to a reset.
pub async fn refuse<S: AsyncRead + AsyncWrite + Unpin>(mut io: S) -> io::Result<()> {
    let alert = DeviceMessage::Alert(Alert {
        device: 1,
        axis: 0,
        busy: false,
        warning: None,
        data: "INUSE".into(),
    });
    io.write_all(alert.encode().as_bytes()).await?;
    io.shutdown().await?;
    let mut buf = [0u8; 512];
    let mut seen = 0;
    while seen < REFUSED_INPUT {
        match io.read(&mut buf).await? {
            0 => break,
            n => seen += n,
        }
    }
    Ok(())
}

/// Starts a simulator on an in-memory pipe; returns the host end and the task,
/// which yields the simulator when the host end is dropped.
pub fn spawn_in_memory(cfg: SimConfig) -> (DuplexStream, JoinHandle<io::Result<Simulator>>) {
    let (host, device) = memory::pair();
    let task = tokio::spawn(async move {
        let mut sim = Simulator::new(cfg);
        serve(&mut sim, Instant::now(), device).await?;
        Ok(sim)
    });
    (host, task)
}
