//! Telemetry out of the daemon: batches of per-cycle records on a publish-subscribe service
//! that recorders and live viewers subscribe to, like any other client.
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use shm_schema::{Telemetry, TelemetryBatch, TELEMETRY_BATCH};

use crate::endpoint::port_error;
use crate::{Endpoint, ExchangeError};

/// Records a subscriber may queue: ~0.8 s at 20 kHz, so a recorder that is descheduled
/// for a moment loses nothing, and one that stalls loses the oldest records (counted by
/// sequence gaps) while the daemon goes on undisturbed.
pub const TELEMETRY_QUEUE: usize = 16 * 1024;
/// The same queue in batches.
const QUEUE_BATCHES: usize = TELEMETRY_QUEUE / TELEMETRY_BATCH;
const MAX_SUBSCRIBERS: usize = 4;

/// The daemon's telemetry output: one [`Telemetry`] per cycle, gathered into batches and
/// sent without waiting. Only the daemon's telemetry thread uses it, never the cycle.
pub struct TelemetryPublisher {
    publisher: Publisher<ipc::Service, TelemetryBatch, ()>,
    batch: TelemetryBatch,
    dropped: u64,
}

impl TelemetryPublisher {
    /// Opens (or creates) the rig's telemetry service.
    pub fn open(ep: &Endpoint) -> Result<Self, ExchangeError> {
        let name = ep.names().telemetry();
        let factory = ep.pubsub::<TelemetryBatch>(&name, QUEUE_BATCHES, 1, MAX_SUBSCRIBERS)?;
        let publisher = factory
            .publisher_builder()
            .max_loaned_samples(2)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| port_error("telemetry publisher", name, e))?;
        Ok(Self {
            publisher,
            batch: TelemetryBatch::new(),
            dropped: 0,
        })
    }

    /// Adds one record; a full batch is sent. A failure is counted, never waited on.
    #[inline]
    pub fn publish(&mut self, record: &Telemetry) {
        let n = self.batch.len as usize;
        self.batch.records[n] = *record;
        self.batch.len += 1;
        if self.batch.len as usize == TELEMETRY_BATCH {
            self.flush();
        }
    }

    /// Sends the records gathered so far, if any.
    pub fn flush(&mut self) {
        let n = self.batch.len as u64;
        if n == 0 {
            return;
        }
        let sent = match self.publisher.loan_uninit() {
            Ok(s) => s.write_payload(self.batch).send().is_ok(),
            Err(_) => false,
        };
        if !sent {
            self.dropped += n;
        }
        self.batch.len = 0;
    }

    /// Records waiting in the unsent batch.
    pub fn pending(&self) -> usize {
        self.batch.len as usize
    }

    /// Connects to subscribers that appeared since the last send (a recorder started for
    /// a run, a live view). A failure is not fatal: sending retries, and records it
    /// cannot deliver are counted as dropped.
    pub fn connect(&self) -> bool {
        self.publisher.update_connections().is_ok()
    }

    /// Records that could not be published.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// A reader of the daemon's telemetry (recorder, live view), one record at a time.
/// Losses show as gaps in the sequence numbers, which [`TelemetrySubscriber::lost`]
/// counts.
pub struct TelemetrySubscriber {
    subscriber: Subscriber<ipc::Service, TelemetryBatch, ()>,
    batch: Box<TelemetryBatch>,
    next_in_batch: usize,
    next_seq: Option<u64>,
    lost: u64,
}

impl TelemetrySubscriber {
    /// Opens (or creates) the rig's telemetry service.
    pub fn open(ep: &Endpoint) -> Result<Self, ExchangeError> {
        let name = ep.names().telemetry();
        let factory = ep.pubsub::<TelemetryBatch>(&name, QUEUE_BATCHES, 1, MAX_SUBSCRIBERS)?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(QUEUE_BATCHES)
            .create()
            .map_err(|e| port_error("telemetry subscriber", name, e))?;
        Ok(Self {
            subscriber,
            batch: Box::new(TelemetryBatch::new()),
            next_in_batch: 0,
            next_seq: None,
            lost: 0,
        })
    }

    /// Takes the oldest waiting record, if any.
    pub fn try_recv(&mut self) -> Result<Option<Telemetry>, ExchangeError> {
        if self.next_in_batch >= self.batch.records().len() {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    *self.batch = *sample.payload();
                    self.next_in_batch = 0;
                }
                Ok(None) => return Ok(None),
                Err(_) => {
                    return Err(ExchangeError::Receive {
                        service: "telemetry",
                        detail: "receive failed",
                    })
                }
            }
        }
        let Some(rec) = self.batch.records().get(self.next_in_batch).copied() else {
            return Ok(None);
        };
        self.next_in_batch += 1;
        let seq = rec.header.seq;
        if let Some(expected) = self.next_seq {
            if seq > expected {
                self.lost += seq - expected;
            }
        }
        self.next_seq = Some(seq + 1);
        Ok(Some(rec))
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
