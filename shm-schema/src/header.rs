use iceoryx2::prelude::ZeroCopySend;

use crate::SCHEMA_VERSION;

/// `b"PHIL"` read as a little-endian `u32`: marks a frame as ours before anything else is read.
pub const MAGIC: u32 = u32::from_le_bytes(*b"PHIL");

/// First field of every payload.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("piezo_hil::Header.v4")]
#[repr(C)]
pub struct Header {
    /// Always [`MAGIC`].
    pub magic: u32,
    /// The sender's [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// Sequence number: the cycle a frame belongs to. Replies echo the request's number.
    pub seq: u64,
    /// CLOCK_MONOTONIC at the moment the sender wrote the frame, ns.
    pub t_sent_ns: u64,
    /// CLOCK_MONOTONIC time the frame refers to, ns: in downlink frames the cycle's
    /// deadline (0 in lockstep mode, which has none), in uplink frames the instant the
    /// inputs were sampled.
    pub t_ref_ns: u64,
}

/// Why a received frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum FrameError {
    /// The magic number is wrong: the sender is not a piezo-hil process.
    #[error("{frame}: bad magic 0x{found:08x} (expected 0x{MAGIC:08x}); not a piezo-hil frame")]
    BadMagic {
        /// Payload type name.
        frame: &'static str,
        /// What was found.
        found: u32,
    },
    /// The sender uses another schema version.
    #[error(
        "{frame}: schema version {found} from the peer, this build speaks {SCHEMA_VERSION}; \
         rebuild both processes from the same release"
    )]
    SchemaVersion {
        /// Payload type name.
        frame: &'static str,
        /// The peer's version.
        found: u32,
    },
    /// A discriminant field holds a value this version does not define.
    #[error("{frame}.{field}: unknown value {found}")]
    UnknownKind {
        /// Payload type name.
        frame: &'static str,
        /// Field name.
        field: &'static str,
        /// What was found.
        found: u32,
    },
    /// A channel count is above [`crate::MAX_CHANNELS`].
    #[error("{frame}.{field}: {found} channels, at most {max}")]
    ChannelCount {
        /// Payload type name.
        frame: &'static str,
        /// Field name.
        field: &'static str,
        /// What was found.
        found: u32,
        /// The limit.
        max: usize,
    },
    /// A channel declaration the daemon cannot use.
    #[error("{frame}.{field}: {why}")]
    BadDeclaration {
        /// Payload type name.
        frame: &'static str,
        /// Field name.
        field: &'static str,
        /// What is wrong.
        why: &'static str,
    },
    /// A sample value is NaN or infinite.
    #[error("{frame}.{field}[{index}]: not a finite number ({value})")]
    NotFinite {
        /// Payload type name.
        frame: &'static str,
        /// Field name.
        field: &'static str,
        /// Channel index.
        index: usize,
        /// The value.
        value: f64,
    },
}

impl Header {
    /// A header of this schema version.
    pub const fn new(seq: u64, t_sent_ns: u64, t_ref_ns: u64) -> Self {
        Self {
            magic: MAGIC,
            schema_version: SCHEMA_VERSION,
            seq,
            t_sent_ns,
            t_ref_ns,
        }
    }

    /// Checks magic and schema version; `frame` names the payload in the error.
    pub fn check(&self, frame: &'static str) -> Result<(), FrameError> {
        if self.magic != MAGIC {
            return Err(FrameError::BadMagic {
                frame,
                found: self.magic,
            });
        }
        if self.schema_version != SCHEMA_VERSION {
            return Err(FrameError::SchemaVersion {
                frame,
                found: self.schema_version,
            });
        }
        Ok(())
    }
}

pub(crate) fn check_finite(
    frame: &'static str,
    field: &'static str,
    values: &[f64],
) -> Result<(), FrameError> {
    for (index, &value) in values.iter().enumerate() {
        if !value.is_finite() {
            return Err(FrameError::NotFinite {
                frame,
                field,
                index,
                value,
            });
        }
    }
    Ok(())
}

pub(crate) fn check_channels(
    frame: &'static str,
    field: &'static str,
    n: u32,
) -> Result<usize, FrameError> {
    if n as usize > crate::MAX_CHANNELS {
        return Err(FrameError::ChannelCount {
            frame,
            field,
            found: n,
            max: crate::MAX_CHANNELS,
        });
    }
    Ok(n as usize)
}
