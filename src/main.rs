//! `gonio`: parse the command line, set up logging, run, map the outcome to an exit code.

use std::process::ExitCode;

use clap::Parser;
use tracing_subscriber::EnvFilter;

fn main() -> ExitCode {
    // `gonio fit … | head` should end quietly when the reader goes, as Unix tools do,
    // not panic on the broken pipe. Sockets are unaffected (they are written with
    // MSG_NOSIGNAL) and serial ports are terminals, which never raise SIGPIPE.
    // SAFETY: restoring the default disposition before any thread starts.
    unsafe {
        let _ = nix::sys::signal::signal(nix::sys::signal::Signal::SIGPIPE, nix::sys::signal::SigHandler::SigDfl);
    }
    let cli = gonio::cli::Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("gonio=info")))
        .with_writer(gonio::cli::log::Logs)
        .with_ansi(false)
        .init();
    match gonio::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("gonio: {}", gonio::cli::describe(&e));
            ExitCode::from(gonio::cli::exit_code(&e))
        }
    }
}
