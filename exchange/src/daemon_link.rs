//! The daemon's end of the per-cycle exchange: it publishes downlinks and polls uplinks.
use shm_schema::{Downlink, Uplink};

use crate::duplex::Duplex;
use crate::{Endpoint, ExchangeError};

/// The daemon's end of the per-cycle exchange: sends [`Downlink`], receives [`Uplink`].
pub type DaemonLink = Duplex<Downlink, Uplink>;

impl DaemonLink {
    /// Opens (or creates) the rig's downlink and uplink services as the daemon.
    pub fn open_daemon(ep: &Endpoint) -> Result<Self, ExchangeError> {
        Duplex::open(
            ep,
            ep.names().downlink(),
            ep.names().uplink(),
            ("downlink", "uplink"),
            "downlink publisher (is another hil-daemon running for this rig?)",
        )
    }
}
