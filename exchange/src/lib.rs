//! The iceoryx2 side of the piezo-hil contract, one module per role, in the manner of
//! iceoryx2's examples. The daemon uses [`DaemonLink`]; every I/O process (plant simulator,
//! DAQ driver) uses [`IoLink`], so none of them can speak a dialect of its own.
//!
//! All ports poll: nothing here blocks or waits. Frames are copied in and out of the
//! loaned shared-memory chunks (they are a few hundred bytes), so callers never hold a
//! loan across a cycle.
#![deny(missing_docs)]

mod config_error;
mod control;
mod daemon_link;
mod duplex;
mod endpoint;
mod error;
mod io_handler;
mod io_link;
pub mod ownership;
mod peer_rt;
mod port;
mod telemetry;
mod telemetry_ring;

pub use config_error::{config_text, ConfigError};
pub use control::{rigs, ControlCallError, ControlClient, ControlServer, MAX_CONTROL_CLIENTS};
pub use daemon_link::DaemonLink;
pub use duplex::Duplex;
pub use endpoint::Endpoint;
pub use error::ExchangeError;
pub use io_handler::{paced_guard, serve, IoHandler, PollPolicy, ServeStats};
pub use io_link::IoLink;
pub use peer_rt::{PeerRealtime, PeerRealtimeApplied};
pub use port::{DaemonPort, Loopback};
pub use telemetry::{TelemetryPublisher, TelemetrySubscriber, TELEMETRY_QUEUE};
pub use telemetry_ring::{telemetry_ring, Forwarded, TelemetryFeed, TelemetryTap, TELEMETRY_RING};
