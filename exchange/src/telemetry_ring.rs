//! The cycle's side of telemetry: a preallocated wait-free ring to a non-real-time thread
//! that publishes over iceoryx2.
//!
//! Publishing straight from the cycle would let iceoryx2 do its connection bookkeeping
//! there: a subscriber that attaches mid-run (`hil-jitter live`, the console) makes the
//! next `send` map that subscriber's segment, inside the cycle. Behind the ring, only the
//! forwarding thread ever touches iceoryx2's telemetry service.
use core::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use shm_schema::Telemetry;

use crate::TelemetryPublisher;

/// Records the ring holds: 0.65 s at 100 kHz, 6.5 s at 10 kHz.
pub const TELEMETRY_RING: usize = 64 * 1024;

/// Counters both sides can read.
#[derive(Default, Debug)]
pub struct Forwarded {
    /// Records pushed into the ring.
    pub pushed: AtomicU64,
    /// Records the ring had no room for.
    pub ring_full: AtomicU64,
    /// Records taken out and handed to iceoryx2.
    pub forwarded: AtomicU64,
    /// Of those, records iceoryx2 could not publish.
    pub publish_failed: AtomicU64,
}

impl Forwarded {
    /// Records lost on the way so far (ring full or publish failed).
    pub fn dropped(&self) -> u64 {
        self.ring_full.load(Ordering::Relaxed) + self.publish_failed.load(Ordering::Relaxed)
    }

    /// Whether everything pushed so far has been handed to iceoryx2.
    pub fn drained(&self) -> bool {
        self.forwarded.load(Ordering::Acquire) >= self.pushed.load(Ordering::Acquire)
    }
}

/// The producer end, owned by the cycle. Pushing never blocks or allocates.
pub struct TelemetryFeed {
    tx: rtrb::Producer<Telemetry>,
    counters: Arc<Forwarded>,
}

/// The consumer end, owned by the forwarding thread.
pub struct TelemetryTap {
    rx: rtrb::Consumer<Telemetry>,
    counters: Arc<Forwarded>,
}

/// A ring of `capacity` records (allocated here, once).
pub fn telemetry_ring(capacity: usize) -> (TelemetryFeed, TelemetryTap) {
    let (tx, rx) = rtrb::RingBuffer::new(capacity);
    let counters = Arc::new(Forwarded::default());
    (
        TelemetryFeed {
            tx,
            counters: counters.clone(),
        },
        TelemetryTap { rx, counters },
    )
}

impl TelemetryFeed {
    /// Queues one record; a full ring counts a drop.
    #[inline]
    pub fn push(&mut self, rec: &Telemetry) {
        match self.tx.push(*rec) {
            Ok(()) => {
                self.counters.pushed.fetch_add(1, Ordering::Release);
            }
            Err(_) => {
                self.counters.ring_full.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Free slots now.
    #[inline]
    pub fn room(&self) -> usize {
        self.tx.slots()
    }

    /// The shared counters.
    pub fn counters(&self) -> &Arc<Forwarded> {
        &self.counters
    }
}

impl TelemetryTap {
    /// Publishes every record waiting in the ring; returns how many it took. A record
    /// iceoryx2 cannot deliver is counted and dropped.
    /// Records of a batch not yet full are sent too, so subscribers are never more than
    /// one round behind.
    pub fn forward(&mut self, publisher: &mut TelemetryPublisher) -> usize {
        let mut n = 0;
        let before = publisher.dropped();
        while let Ok(rec) = self.rx.pop() {
            publisher.publish(&rec);
            n += 1;
        }
        publisher.flush();
        let failed = publisher.dropped() - before;
        if failed > 0 {
            self.counters
                .publish_failed
                .fetch_add(failed, Ordering::Relaxed);
        }
        self.counters
            .forwarded
            .fetch_add(n as u64, Ordering::Release);
        n
    }

    /// Whether the feed is gone (its cycle thread ended): nothing more can arrive, so once
    /// [`TelemetryTap::forward`] returns 0 every record has been forwarded.
    pub fn feed_closed(&self) -> bool {
        self.rx.is_abandoned()
    }

    /// Takes every waiting record without publishing (tests, or no telemetry service).
    pub fn discard(&mut self) -> usize {
        let mut n = 0;
        while self.rx.pop().is_ok() {
            n += 1;
            self.counters.forwarded.fetch_add(1, Ordering::Release);
        }
        n
    }

    /// The shared counters.
    pub fn counters(&self) -> &Arc<Forwarded> {
        &self.counters
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_schema::Header;

    #[test]
    fn a_full_ring_counts_drops_and_never_blocks() {
        let (mut feed, mut tap) = telemetry_ring(4);
        for k in 0..6 {
            feed.push(&Telemetry::new(Header::new(k, 0, 0)));
        }
        let c = feed.counters().clone();
        assert_eq!(c.pushed.load(Ordering::Relaxed), 4);
        assert_eq!(c.ring_full.load(Ordering::Relaxed), 2);
        assert_eq!(c.dropped(), 2);
        assert!(!c.drained());
        assert_eq!(tap.discard(), 4);
        assert!(c.drained());
        assert_eq!(feed.room(), 4);
    }

    #[test]
    fn the_tap_sees_the_feed_close_only_after_its_last_push() {
        let (mut feed, mut tap) = telemetry_ring(8);
        feed.push(&Telemetry::new(Header::new(0, 0, 0)));
        assert_eq!(tap.discard(), 1);
        // Drained while the cycle still runs: not the end, a record may follow.
        assert!(feed.counters().drained() && !tap.feed_closed());
        feed.push(&Telemetry::new(Header::new(1, 0, 0)));
        drop(feed);
        assert!(tap.feed_closed());
        assert_eq!(
            tap.discard(),
            1,
            "the record pushed last is still there to forward"
        );
    }
}
