//! The I/O process's end of the per-cycle exchange: it polls downlinks and publishes uplinks.
use shm_schema::{Downlink, Uplink};

use crate::duplex::Duplex;
use crate::{Endpoint, ExchangeError};

/// The I/O process's end of the per-cycle exchange: receives [`Downlink`], sends
/// [`Uplink`]. Plant simulator and DAQ driver both use it, so the daemon cannot tell them
/// apart.
pub type IoLink = Duplex<Uplink, Downlink>;

impl IoLink {
    /// Opens (or creates) the rig's downlink and uplink services as the I/O process.
    pub fn open_io(ep: &Endpoint) -> Result<Self, ExchangeError> {
        Duplex::open(
            ep,
            ep.names().uplink(),
            ep.names().downlink(),
            ("uplink", "downlink"),
            "uplink publisher (is another I/O process running for this rig?)",
        )
    }
}
