//! Integration tests: one binary, one module per capability.

mod common;
mod driver_sim;
mod pty;
mod transcripts;
