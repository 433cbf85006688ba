//! Integration tests: one binary, one module per capability.

mod cli;
mod cloth;
mod cloth_spec;
mod common;
mod datasets;
mod driver_robust;
mod driver_sim;
mod exit_codes;
mod fit;
mod interrupt;
mod messages;
mod proptests;
mod pty;
mod replay;
mod report;
mod report_browser;
mod rig;
mod sessions;
mod sweep;
mod sweep_cli;
mod transcripts;
mod uncertainty;
mod validation;
