//! The receiving side of the byte stream: collects bytes up to each 0x00 delimiter and
//! opens the frame. A fixed buffer, no allocation; garbage costs at most the frame it
//! lands in, and the decoder is back in step at the next delimiter.
use super::frame::{open, DecodeError, MAX_PAYLOAD, MAX_WIRE};

/// Accumulates wire bytes into frames.
pub struct FrameDecoder {
    buf: [u8; MAX_WIRE],
    len: usize,
    overlong: bool,
    payload: [u8; MAX_PAYLOAD + 2],
}

impl Default for FrameDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameDecoder {
    /// An empty decoder.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_WIRE],
            len: 0,
            overlong: false,
            payload: [0; MAX_PAYLOAD + 2],
        }
    }

    /// Forgets a partly received frame (after a timeout: its rest may never come).
    pub fn reset(&mut self) {
        self.len = 0;
        self.overlong = false;
    }

    /// Whether bytes of an unfinished frame are held.
    pub fn partial(&self) -> bool {
        self.len > 0 || self.overlong
    }

    /// Takes one byte; at a delimiter returns the opened frame's payload or why it was
    /// refused. Empty frames (two delimiters in a row) are skipped.
    pub fn push(&mut self, b: u8) -> Option<Result<&[u8], DecodeError>> {
        if b != 0 {
            if self.len < self.buf.len() {
                self.buf[self.len] = b;
                self.len += 1;
            } else {
                self.overlong = true;
            }
            return None;
        }
        let (len, overlong) = (self.len, self.overlong);
        self.reset();
        if overlong {
            return Some(Err(DecodeError::Overlong(MAX_WIRE)));
        }
        if len == 0 {
            return None;
        }
        Some(match open(&self.buf[..len], &mut self.payload) {
            Ok(n) => Ok(&self.payload[..n]),
            Err(e) => Err(e),
        })
    }
}
