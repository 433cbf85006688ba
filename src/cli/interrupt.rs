//! Ctrl-C during a sweep: the first asks it to stop after the current point
//! (it parks the instrument and leaves a session that resumes); a second ends
//! gonio at once, as SIGINT does by default.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use signal_hook::consts::SIGINT;

use crate::sweep::runner::StopSignal;

/// gonio's handling of SIGINT while a sweep runs.
pub struct CtrlC {
    flag: Arc<AtomicBool>,
}

impl CtrlC {
    /// Catches SIGINT: the first sets the stop flag and says so on stderr; any
    /// later one has the default effect and ends the process. Once per process.
    pub fn install() -> std::io::Result<CtrlC> {
        let flag = Arc::new(AtomicBool::new(false));
        // Registered before the flag is set, so it sees the flag as the previous
        // SIGINT left it: a second Ctrl-C kills.
        signal_hook::flag::register_conditional_default(SIGINT, flag.clone())?;
        signal_hook::flag::register(SIGINT, flag.clone())?;
        let mut signals = signal_hook::iterator::Signals::new([SIGINT])?;
        std::thread::spawn(move || {
            for _ in signals.forever() {
                eprintln!("\nstopping after the current point: parking the instrument (Ctrl-C again to kill)");
            }
        });
        Ok(CtrlC { flag })
    }

    /// The stop request the sweep runner watches.
    pub fn stop_signal(&self) -> StopSignal {
        self.flag.clone().into()
    }

    /// The sweep is over: from now on the first Ctrl-C ends gonio at once
    /// (during the fit that follows, say).
    pub fn kill_from_now(&self) {
        self.flag.store(true, Ordering::SeqCst);
    }
}
