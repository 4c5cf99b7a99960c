//! Real-time primitives shared by `hil-daemon` and `hil-jitter`.
#![deny(missing_docs)]
