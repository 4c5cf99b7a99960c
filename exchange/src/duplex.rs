//! A publisher and a subscriber opened together, the building block of both exchange ends.
use core::fmt::Debug;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::endpoint::port_error;
use crate::{Endpoint, ExchangeError};

/// Frames queued per direction: a few cycles' worth; older ones are overwritten, and
/// sequence numbers reveal it.
const QUEUE: usize = 16;

/// One end of a two-way exchange: publishes `Tx`, receives `Rx`. Each service admits one
/// publisher, so a second daemon (or a second I/O process) on the same rig is refused.
pub struct Duplex<
    Tx: Debug + ZeroCopySend + Copy + 'static,
    Rx: Debug + ZeroCopySend + Copy + 'static,
> {
    tx: Publisher<ipc::Service, Tx, ()>,
    rx: Subscriber<ipc::Service, Rx, ()>,
    tx_name: &'static str,
    rx_name: &'static str,
}

impl<Tx, Rx> Duplex<Tx, Rx>
where
    Tx: Debug + ZeroCopySend + Copy + 'static,
    Rx: Debug + ZeroCopySend + Copy + 'static,
{
    pub(crate) fn open(
        ep: &Endpoint,
        tx_service: String,
        rx_service: String,
        (tx_name, rx_name): (&'static str, &'static str),
        who: &'static str,
    ) -> Result<Self, ExchangeError> {
        let tx_factory = ep.pubsub::<Tx>(&tx_service, QUEUE, 1, 2)?;
        let rx_factory = ep.pubsub::<Rx>(&rx_service, QUEUE, 1, 2)?;
        let tx = tx_factory
            .publisher_builder()
            .max_loaned_samples(2)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| port_error(who, tx_service.clone(), e))?;
        let rx = rx_factory
            .subscriber_builder()
            .buffer_size(QUEUE)
            .create()
            .map_err(|e| port_error("subscriber", rx_service.clone(), e))?;
        Ok(Self {
            tx,
            rx,
            tx_name,
            rx_name,
        })
    }

    /// Sends one frame. Never blocks: a full queue on the other side loses its oldest frame.
    #[inline]
    pub fn send(&self, frame: &Tx) -> Result<(), ExchangeError> {
        let sample = self.tx.loan_uninit().map_err(|_| ExchangeError::Send {
            service: self.tx_name,
            detail: "loan failed",
        })?;
        sample
            .write_payload(*frame)
            .send()
            .map(|_| ())
            .map_err(|_| ExchangeError::Send {
                service: self.tx_name,
                detail: "send failed",
            })
    }

    /// Takes the oldest waiting frame, if any. Never blocks.
    #[inline]
    pub fn try_recv(&self) -> Result<Option<Rx>, ExchangeError> {
        match self.rx.receive() {
            Ok(Some(sample)) => Ok(Some(*sample.payload())),
            Ok(None) => Ok(None),
            Err(_) => Err(ExchangeError::Receive {
                service: self.rx_name,
                detail: "receive failed",
            }),
        }
    }
}
