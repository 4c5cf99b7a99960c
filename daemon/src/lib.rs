//! The piezo-hil daemon as a library: configuration, experiments, the cycle, timing and
//! summaries. The `hil-daemon` binary wires them into a long-lived service; tests and the
//! `hil` client use the same pieces.
#![deny(missing_docs)]

pub mod app;
pub mod config;
pub mod cycle;
mod error;
pub mod experiment;
pub mod experiment_text;
pub mod service;
pub mod summary;
pub mod timing;
pub mod tuning;

pub use error::ConfigError;
