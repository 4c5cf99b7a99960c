//! The DAQ driver: an [`hil_exchange::IoHandler`] that answers the daemon from a real card
//! (comedi or a serial microcontroller board) through one [`Backend`] per card type.
#![deny(missing_docs)]

pub mod app;
pub mod backend;
pub mod comedi;
pub mod config;
mod driver;
pub mod emulator;
pub mod faultlog;
mod peer;
pub mod protocol;
pub mod serial;

pub use backend::{Backend, BackendError, BackendEvents, ChannelCounts, CycleStamp};
pub use config::{BackendKind, ConfigError, DaqConfig, DEFAULT_DAQ_CONFIG};
pub use driver::{Driver, DriverSettings, DriverStats, GaveUp};
pub use faultlog::{FaultCounters, FaultKind, FaultLogger};
pub use peer::DaemonWatch;

/// Most card channels per direction the driver handles.
pub const MAX_CARD: usize = protocol::MAX_WIRE_CHANNELS;
