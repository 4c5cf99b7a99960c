//! What the I/O process says about itself when an experiment begins: its configuration
//! file (plant parameters, or DAQ channels with their scaling, calibration and ranges),
//! so the daemon can keep it in the run's manifest. Published on every BEGIN, before the
//! READY, on a service of its own; never on the cycle's path.
use iceoryx2::prelude::ZeroCopySend;

use crate::TextTooLong;

/// Largest configuration text carried, bytes.
pub const MAX_IO_CONFIG_BYTES: usize = 16 * 1024;
/// Longest origin (the file's path, or "built-in default"), bytes.
pub const MAX_IO_ORIGIN_BYTES: usize = 256;

/// I/O process → daemon, once per BEGIN.
#[derive(Clone, Copy, Debug, ZeroCopySend)]
#[type_name("piezo_hil::IoConfig.v4")]
#[repr(C)]
pub struct IoConfig {
    /// Who: the I/O process's source name, as in its READY (`plant-sim:nano-op65`).
    pub source: [u8; 64],
    /// Bytes used in `source`.
    pub source_len: u32,
    /// Bytes used in `origin`.
    pub origin_len: u32,
    /// Where the text came from.
    pub origin: [u8; MAX_IO_ORIGIN_BYTES],
    /// Bytes used in `text`.
    pub len: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The configuration as the I/O process read it (TOML).
    pub text: [u8; MAX_IO_CONFIG_BYTES],
}

fn cut(s: &str, max: usize) -> &str {
    let mut n = s.len().min(max);
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    &s[..n]
}

impl IoConfig {
    /// The announcement of `text` read from `origin` by `source` (source and origin are
    /// cut to fit; a text that does not fit is refused).
    pub fn new(source: &str, origin: &str, text: &str) -> Result<Box<Self>, TextTooLong> {
        if text.len() > MAX_IO_CONFIG_BYTES {
            return Err(TextTooLong {
                len: text.len(),
                max: MAX_IO_CONFIG_BYTES,
            });
        }
        let mut c = Box::new(Self {
            source: [0; 64],
            source_len: 0,
            origin_len: 0,
            origin: [0; MAX_IO_ORIGIN_BYTES],
            len: text.len() as u32,
            reserved: 0,
            text: [0; MAX_IO_CONFIG_BYTES],
        });
        let s = cut(source, 64);
        c.source[..s.len()].copy_from_slice(s.as_bytes());
        c.source_len = s.len() as u32;
        let o = cut(origin, MAX_IO_ORIGIN_BYTES);
        c.origin[..o.len()].copy_from_slice(o.as_bytes());
        c.origin_len = o.len() as u32;
        c.text[..text.len()].copy_from_slice(text.as_bytes());
        Ok(c)
    }

    fn field(buf: &[u8], len: u32) -> Option<&str> {
        buf.get(..len as usize)
            .and_then(|b| std::str::from_utf8(b).ok())
    }

    /// `(source, origin, text)`, or `None` when a length or the UTF-8 is wrong (a frame
    /// from a hostile or broken peer is recorded as unreadable, never trusted).
    pub fn parts(&self) -> Option<(&str, &str, &str)> {
        Some((
            Self::field(&self.source, self.source_len)?,
            Self::field(&self.origin, self.origin_len)?,
            Self::field(&self.text, self.len)?,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_refuses_what_does_not_fit() {
        let c = IoConfig::new(
            "plant-sim:nano-op65",
            "built-in default",
            "[plant]\nkind = 1\n",
        )
        .unwrap();
        assert_eq!(
            c.parts(),
            Some((
                "plant-sim:nano-op65",
                "built-in default",
                "[plant]\nkind = 1\n"
            ))
        );
        assert!(IoConfig::new("s", "o", &"x".repeat(MAX_IO_CONFIG_BYTES + 1)).is_err());
        let mut bad = *c;
        bad.len = u32::MAX;
        assert_eq!(bad.parts(), None);
    }
}
