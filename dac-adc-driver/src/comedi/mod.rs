//! The comedi backend: any card with a comedi kernel driver, through comedilib loaded at run
//! time. Volts at the connector only; scaling to µm lives in the driver's configuration.

pub mod card;
pub mod convert;
pub mod device;
pub mod error;
pub mod ffi;
pub mod selftest;
pub mod settings;

pub use card::{ChannelInfo, ComediBackend, DeviceInfo};
pub use convert::CalibrationSource;
pub use error::ComediError;
pub use selftest::{selftest, SelftestOptions, SelftestReport};
pub use settings::{Aref, ComediSettings};
