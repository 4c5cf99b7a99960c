//! The serial board protocol, shared by the driver's serial backend and the board
//! emulator, and specified for firmware authors in `docs/serial-protocol.md`.
pub mod cobs;
pub mod crc;
mod decoder;
mod frame;

pub use decoder::FrameDecoder;
pub use frame::*;
