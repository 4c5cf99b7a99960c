//! The DAQ driver: an [`hil_exchange::IoHandler`] that answers the daemon from a real card
//! (comedi or a serial microcontroller board) through one [`Backend`] per card type.
#![deny(missing_docs)]

pub mod backend;

pub use backend::{Backend, BackendError, ChannelCounts, CycleStamp};
pub mod comedi;
