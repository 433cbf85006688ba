//! gonio: drive a goniospectrophotometer, simulate one, sweep, replay and fit.
//!
//! Data flows one way: plan → driver ⇄ transport ⇄ (instrument | simulator |
//! replay) → sweep events → session files → fit → report. See
//! `ARCHITECTURE.md` for the layering each module keeps.
#![deny(clippy::unwrap_used, clippy::expect_used)]
#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]
#![warn(missing_docs)]

pub mod brdf;
pub mod cli;
pub mod color;
pub mod config;
pub mod dataset;
pub mod domain;
pub mod driver;
pub mod error;
pub mod fit;
pub mod hw;
pub mod instrument;
pub mod protocol;
pub mod report;
pub mod session;
pub mod sim;
pub mod sweep;
pub mod transport;
pub mod units;
