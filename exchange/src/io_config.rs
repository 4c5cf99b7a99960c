//! The I/O process's configuration, announced on every BEGIN for the run's manifest (see
//! [`shm_schema::IoConfig`]). Off the cycle's path on both sides: the I/O process sends
//! it before its READY, the daemon's run thread reads the latest after the run.
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use shm_schema::IoConfig;

use crate::endpoint::port_error;
use crate::{Endpoint, ExchangeError};

/// Announcements a subscriber keeps; only the newest matters.
const KEEP: usize = 2;

/// The I/O process's end.
pub struct IoConfigPublisher {
    publisher: Publisher<ipc::Service, IoConfig, ()>,
    config: Box<IoConfig>,
}

impl IoConfigPublisher {
    /// Opens the rig's configuration service to announce `config`.
    pub fn open(ep: &Endpoint, config: Box<IoConfig>) -> Result<Self, ExchangeError> {
        let name = ep.names().io_config();
        // Two publishers: a restarted I/O process may meet its dead predecessor's port.
        let factory = ep.pubsub::<IoConfig>(&name, KEEP, 2, 2)?;
        let publisher = factory
            .publisher_builder()
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| port_error("I/O configuration publisher", name, e))?;
        Ok(Self { publisher, config })
    }

    /// Sends the configuration; a failure only loses it from the manifest.
    pub fn announce(&mut self) -> bool {
        let _ = self.publisher.update_connections();
        match self.publisher.loan_uninit() {
            Ok(sample) => sample.write_payload(*self.config).send().is_ok(),
            Err(_) => false,
        }
    }
}

/// The daemon's end.
pub struct IoConfigSubscriber {
    subscriber: Subscriber<ipc::Service, IoConfig, ()>,
    latest: Option<Box<IoConfig>>,
}

impl IoConfigSubscriber {
    /// Opens the rig's configuration service to read announcements.
    pub fn open(ep: &Endpoint) -> Result<Self, ExchangeError> {
        let name = ep.names().io_config();
        let factory = ep.pubsub::<IoConfig>(&name, KEEP, 2, 2)?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(KEEP)
            .create()
            .map_err(|e| port_error("I/O configuration subscriber", name, e))?;
        Ok(Self {
            subscriber,
            latest: None,
        })
    }

    /// Forgets every announcement so far (before a run, so what follows is its own).
    pub fn forget(&mut self) {
        while let Ok(Some(_)) = self.subscriber.receive() {}
        self.latest = None;
    }

    /// The newest announcement so far, if any.
    pub fn latest(&mut self) -> Option<&IoConfig> {
        while let Ok(Some(sample)) = self.subscriber.receive() {
            self.latest = Some(Box::new(*sample.payload()));
        }
        self.latest.as_deref()
    }
}
