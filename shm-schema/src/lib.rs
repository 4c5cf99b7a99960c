//! The piezo-hil shared-memory contract: every payload type exchanged over iceoryx2 and
//! every service name. Nothing else in the workspace defines a payload.
//!
//! All payloads are `#[repr(C)]`, contain only fixed-size plain data, and start with a
//! [`Header`]. Discriminants are plain `u32` constants rather than Rust enums because a
//! peer could write any bit pattern into shared memory and an invalid enum value would be
//! undefined behaviour; [`Header::check`] and the `decode`-style accessors validate instead.
//!
//! A peer built with another [`SCHEMA_VERSION`] is refused twice over: the iceoryx2 type
//! names carry the version, so opening a service created with another version fails with
//! an incompatible-type error, and every header carries the version, checked per frame.
#![deny(missing_docs)]

mod channels;
mod control;
mod header;
mod io;
mod io_config;
mod names;
mod telemetry;

pub use channels::*;
pub use control::*;
pub use header::*;
pub use io::*;
pub use io_config::*;
pub use names::*;
pub use telemetry::*;

/// Version of this contract. Bump it on any change of a payload's layout or meaning; the
/// type names in the `#[type_name]` attributes must carry the same number (a test checks).
pub const SCHEMA_VERSION: u32 = 4;

/// Number of analogue channels carried per direction. Fixed so frames stay plain data.
pub const MAX_CHANNELS: usize = 4;
