//! A pseudo-terminal pair for serving the simulator to serial programs (Unix).
//!
//! The simulator holds the master end; the slave end's path is what a
//! terminal program or `gonio --port` opens. The simulator also keeps the
//! slave open itself, so a client closing and reopening it never makes the
//! master read fail.

use std::io;
use std::os::fd::{AsFd, OwnedFd};
use std::path::PathBuf;
use std::pin::Pin;
use std::task::{Context, Poll, ready};

use nix::fcntl::{FcntlArg, OFlag, fcntl};
use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};
use tokio::io::unix::AsyncFd;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// The master end of a pseudo-terminal as an async byte stream.
pub struct PtyMaster {
    fd: AsyncFd<OwnedFd>,
}

/// An open pseudo-terminal pair.
pub struct Pty {
    /// The simulator's end.
    pub master: PtyMaster,
    /// Path of the slave device, e.g. `/dev/pts/3`.
    pub path: PathBuf,
    _slave: OwnedFd,
}

fn nix_io(e: nix::Error) -> io::Error {
    io::Error::from_raw_os_error(e as i32)
}

/// Opens a new pseudo-terminal in raw mode (no echo, no line editing).
pub fn open() -> io::Result<Pty> {
    let pair = nix::pty::openpty(None, None).map_err(nix_io)?;
    let mut t = tcgetattr(&pair.slave).map_err(nix_io)?;
    cfmakeraw(&mut t);
    tcsetattr(&pair.slave, SetArg::TCSANOW, &t).map_err(nix_io)?;
    let path = nix::unistd::ttyname(pair.slave.as_fd()).map_err(nix_io)?;
    let flags = fcntl(&pair.master, FcntlArg::F_GETFL).map_err(nix_io)?;
    fcntl(
        &pair.master,
        FcntlArg::F_SETFL(OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK),
    )
    .map_err(nix_io)?;
    Ok(Pty {
        master: PtyMaster {
            // SAFETY: the OwnedFd moves into the AsyncFd and stays open, and
            // refers to the same descriptor, for as long as the AsyncFd lives.
            fd: unsafe { AsyncFd::register(pair.master) }.map_err(io::Error::from)?,
        },
        path,
        _slave: pair.slave,
    })
}

impl AsyncRead for PtyMaster {
    fn poll_read(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        loop {
            let mut guard = ready!(self.fd.poll_read_ready(cx))?;
            let unfilled = buf.initialize_unfilled();
            match guard.try_io(|fd| nix::unistd::read(fd.get_ref(), unfilled).map_err(nix_io)) {
                Ok(Ok(n)) => {
                    buf.advance(n);
                    return Poll::Ready(Ok(()));
                }
                Ok(Err(e)) => return Poll::Ready(Err(e)),
                Err(_would_block) => continue,
            }
        }
    }
}

impl AsyncWrite for PtyMaster {
    fn poll_write(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        loop {
            let mut guard = ready!(self.fd.poll_write_ready(cx))?;
            match guard.try_io(|fd| nix::unistd::write(fd.get_ref(), buf).map_err(nix_io)) {
                Ok(r) => return Poll::Ready(r),
                Err(_would_block) => continue,
            }
        }
    }

    fn poll_flush(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }

    fn poll_shutdown(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }
}
