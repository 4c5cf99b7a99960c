//! The board emulator: a pseudo-terminal pair whose far end behaves like a DAQ board
//! speaking `docs/serial-protocol.md`, with any plant-sim model behind its converters, and
//! faults to inject on demand. It lets daemon ↔ hil-daq ↔ serial line ↔ board ↔ plant run
//! without hardware.
pub mod app;
mod board;
mod inject;

pub use board::{Board, BoardSpec, Change};
pub use inject::{Fault, Injection, InjectionParseError};
