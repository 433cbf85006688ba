//! `session.lock`: one process at a time writes a session.
//!
//! The lock is the operating system's advisory lock on the file
//! (`flock`), not the file's existence: it ends with the process that holds
//! it, however that process ends, so a session left by a killed sweep
//! resumes at once. The file stays behind (deleting it would let a second
//! process lock a file a third can no longer see); it holds the holder's
//! process id and start time, for the message a second process gets.

use std::fs::{File, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use super::{SessionError, io_err};

/// The lock file's name in a session directory.
pub const LOCK: &str = "session.lock";

/// A held session lock; dropping it releases the session.
#[derive(Debug)]
pub struct SessionLock {
    _file: File,
}

impl SessionLock {
    /// Takes the lock of the session in `dir` (which must exist), or says at
    /// once which process holds it.
    pub fn acquire(dir: &Path) -> Result<SessionLock, SessionError> {
        let path = dir.join(LOCK);
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io_err(&path))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                // The holder writes its name just after it takes the lock.
                let holder = match holder.trim() {
                    "" => "another gonio process, just starting".to_string(),
                    h => h.to_string(),
                };
                return Err(SessionError::Busy {
                    dir: dir.to_path_buf(),
                    holder,
                });
            }
            Err(TryLockError::Error(e)) => return Err(io_err(&path)(e)),
        }
        let me = format!("gonio process {} since {}\n", std::process::id(), super::now_utc());
        file.set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| file.write_all(me.as_bytes()))
            .map_err(io_err(&path))?;
        Ok(SessionLock { _file: file })
    }

    /// The lock file of `dir`.
    pub fn path(dir: &Path) -> PathBuf {
        dir.join(LOCK)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_naming_the_first_and_a_dropped_lock_frees_the_session() {
        let tmp = tempfile::tempdir().unwrap();
        let first = SessionLock::acquire(tmp.path()).unwrap();
        let e = SessionLock::acquire(tmp.path()).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("in use") && text.contains(&std::process::id().to_string()),
            "{text}"
        );
        drop(first);
        SessionLock::acquire(tmp.path()).unwrap();
    }

    #[test]
    fn a_holder_that_has_not_written_its_name_yet_is_still_named_as_a_process() {
        let tmp = tempfile::tempdir().unwrap();
        let f = File::create(tmp.path().join(LOCK)).unwrap();
        f.try_lock().unwrap();
        let text = SessionLock::acquire(tmp.path()).unwrap_err().to_string();
        assert!(
            text.contains("in use by another gonio process, just starting"),
            "{text}"
        );
    }
}
