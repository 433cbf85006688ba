//! Integration tests: one binary, one module per capability.

mod cli;
mod common;
mod driver_robust;
mod driver_sim;
mod fit;
mod proptests;
mod pty;
mod replay;
mod report;
mod sweep;
mod sweep_cli;
mod transcripts;
