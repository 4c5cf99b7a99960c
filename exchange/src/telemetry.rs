use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use shm_schema::Telemetry;

use crate::endpoint::port_error;
use crate::{Endpoint, ExchangeError};

/// Records a subscriber may queue: ~0.8 s at 20 kHz, so a recorder that is descheduled
/// for a moment loses nothing, and one that stalls loses the oldest records (counted by
/// sequence gaps) while the daemon goes on undisturbed.
pub const TELEMETRY_QUEUE: usize = 16 * 1024;
const MAX_SUBSCRIBERS: usize = 4;

/// The daemon's telemetry output: one [`Telemetry`] per cycle, sent without waiting.
pub struct TelemetryPublisher {
    publisher: Publisher<ipc::Service, Telemetry, ()>,
    dropped: u64,
}

impl TelemetryPublisher {
    /// Opens (or creates) the rig's telemetry service.
    pub fn open(ep: &Endpoint) -> Result<Self, ExchangeError> {
        let name = ep.names().telemetry();
        let factory = ep.pubsub::<Telemetry>(&name, TELEMETRY_QUEUE, 1, MAX_SUBSCRIBERS)?;
        let publisher = factory
            .publisher_builder()
            .max_loaned_samples(2)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| port_error("telemetry publisher", name, e))?;
        Ok(Self {
            publisher,
            dropped: 0,
        })
    }

    /// Publishes one record; a failure is counted, never waited on or reported here.
    #[inline]
    pub fn publish(&mut self, record: &Telemetry) {
        let sent = match self.publisher.loan_uninit() {
            Ok(s) => s.write_payload(*record).send().is_ok(),
            Err(_) => false,
        };
        if !sent {
            self.dropped += 1;
        }
    }

    /// Connects to subscribers that appeared since the last publish (the recorder started
    /// for this run). Called before the first cycle, so that the run's first `publish`
    /// does not map the new subscriber's queue inside the cycle. A failure is not fatal:
    /// `publish` retries, and records it cannot deliver are counted as dropped.
    pub fn connect(&self) -> bool {
        self.publisher.update_connections().is_ok()
    }

    /// Records that could not be published.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// A reader of the daemon's telemetry (recorder, live view). Losses show as gaps in the
/// sequence numbers, which [`TelemetrySubscriber::lost`] counts.
pub struct TelemetrySubscriber {
    subscriber: Subscriber<ipc::Service, Telemetry, ()>,
    next_seq: Option<u64>,
    lost: u64,
}

impl TelemetrySubscriber {
    /// Opens (or creates) the rig's telemetry service.
    pub fn open(ep: &Endpoint) -> Result<Self, ExchangeError> {
        let name = ep.names().telemetry();
        let factory = ep.pubsub::<Telemetry>(&name, TELEMETRY_QUEUE, 1, MAX_SUBSCRIBERS)?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(TELEMETRY_QUEUE)
            .create()
            .map_err(|e| port_error("telemetry subscriber", name, e))?;
        Ok(Self {
            subscriber,
            next_seq: None,
            lost: 0,
        })
    }

    /// Takes the oldest waiting record, if any.
    pub fn try_recv(&mut self) -> Result<Option<Telemetry>, ExchangeError> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => {
                let rec = *sample.payload();
                let seq = rec.header.seq;
                if let Some(expected) = self.next_seq {
                    if seq > expected {
                        self.lost += seq - expected;
                    }
                }
                self.next_seq = Some(seq + 1);
                Ok(Some(rec))
            }
            Ok(None) => Ok(None),
            Err(_) => Err(ExchangeError::Receive {
                service: "telemetry",
                detail: "receive failed",
            }),
        }
    }

    /// Records lost so far (gaps in the sequence numbers seen by this subscriber). A new
    /// experiment restarts its numbering; call [`TelemetrySubscriber::restart`] then.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Forgets the expected sequence number (a new experiment starts at 0).
    pub fn restart(&mut self) {
        self.next_seq = None;
    }
}
