//! Automated sweeps: the plan (pure), the events a sweep emits, and the runner.
//!
//! `plan` is layer 1 (pure: what to measure, in which order, how long it
//! takes); the runner is layer 4 and emits events into a sink, knowing
//! nothing of files or terminals. `adaptive` (pure, over `fit`) chooses an
//! adaptive sweep's rounds from the rows measured so far; `references` (pure)
//! says when darks and whites are taken and what they cost.

pub mod adaptive;
pub mod event;
pub mod plan;
pub mod reduce;
pub mod references;
pub mod runner;
pub mod shares;
