//! The daemon's control service (iceoryx2 request-response): a client submits an
//! experiment, which is validated and started in that one request, then follows and stops
//! it by the run id the answer carries. Texts travel inline as fixed-size UTF-8 buffers
//! so the service needs no dynamic payloads.
//!
//! Submission is one request, not a load followed by a start: with two requests, two
//! clients submitting at once could each start the other's experiment.
use iceoryx2::prelude::ZeroCopySend;

use crate::{FrameError, Header};

/// Largest experiment file the control service carries, bytes.
pub const MAX_EXPERIMENT_BYTES: usize = 16 * 1024;
/// Largest answer text (an error message or a JSON summary), bytes.
pub const MAX_ANSWER_BYTES: usize = 32 * 1024;

// Commands 1 and 2 were a separate load and start; they are retired, not reused, so an
// old client is refused instead of misunderstood.
/// Request: stop the running experiment (outputs go safe, summary kept). With a nonzero
/// `run_id`, only if that run is the one running.
pub const CONTROL_STOP: u32 = 3;
/// Request: report state and progress. With a nonzero `run_id`, of that run (its JSON
/// summary once it ended); with 0, of the daemon (the last run's summary, if any).
pub const CONTROL_STATUS: u32 = 4;
/// Request: stop any experiment and end the daemon process.
pub const CONTROL_SHUTDOWN: u32 = 5;
/// Request: validate the experiment in `text` (TOML) and start it, or refuse; the answer's
/// `run_id` names the run.
pub const CONTROL_SUBMIT: u32 = 6;

/// Request: change a number of the running experiment. `text` is JSON: `{"name": "kp",
/// "value": 1.5}`, optionally with `"at_cycle"` (the cycle it takes effect at; absent:
/// the next) and `"who"`. The answer's JSON names the cycle `k` it took effect at.
pub const CONTROL_SET: u32 = 7;

/// Answer code: done.
pub const ANSWER_OK: u32 = 0;
/// Answer code: refused; the text says why.
pub const ANSWER_REFUSED: u32 = 1;

/// Daemon state: waiting, outputs safe, no experiment loaded.
pub const STATE_IDLE: u32 = 1;
/// Daemon state: an experiment is running.
pub const STATE_RUNNING: u32 = 3;
/// Daemon state: the last experiment finished (its summary is available); idle otherwise.
pub const STATE_FINISHED: u32 = 4;
/// Daemon state: the last experiment ended in a fault (its summary says which); idle
/// otherwise.
pub const STATE_FAULTED: u32 = 5;

/// Client → daemon.
#[derive(Clone, Copy, Debug, ZeroCopySend)]
#[type_name("piezo_hil::ControlRequest.v4")]
#[repr(C)]
pub struct ControlRequest {
    /// Common header; `seq` is the client's request counter.
    pub header: Header,
    /// One of the `CONTROL_*` commands.
    pub command: u32,
    /// Bytes used in `text`.
    pub len: u32,
    /// The run a [`CONTROL_STATUS`] or [`CONTROL_STOP`] is about; 0: whichever.
    pub run_id: u64,
    /// UTF-8 payload: the experiment TOML for [`CONTROL_SUBMIT`], empty otherwise.
    pub text: [u8; MAX_EXPERIMENT_BYTES],
}

/// Daemon → client.
#[derive(Clone, Copy, Debug, ZeroCopySend)]
#[type_name("piezo_hil::ControlAnswer.v4")]
#[repr(C)]
pub struct ControlAnswer {
    /// Common header; `seq` echoes the request.
    pub header: Header,
    /// [`ANSWER_OK`] or [`ANSWER_REFUSED`].
    pub code: u32,
    /// One of the `STATE_*` values.
    pub state: u32,
    /// Cycles done in the current or last experiment.
    pub cycles_done: u64,
    /// Cycles the current or last experiment has in all.
    pub cycles_total: u64,
    /// Missed samples so far.
    pub missed_samples: u64,
    /// Overruns so far.
    pub overruns: u64,
    /// Bytes used in `text`.
    pub len: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The run the answer is about (the one started by a [`CONTROL_SUBMIT`], the one
    /// asked about, or the current or last one); 0: none.
    pub run_id: u64,
    /// UTF-8: an error message, or the JSON summary of the last experiment.
    pub text: [u8; MAX_ANSWER_BYTES],
}

/// A text does not fit its fixed buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("text of {len} bytes does not fit the {max}-byte buffer")]
pub struct TextTooLong {
    /// Length of the text.
    pub len: usize,
    /// The buffer size.
    pub max: usize,
}

fn put_text(buf: &mut [u8], len: &mut u32, text: &str) -> Result<(), TextTooLong> {
    if text.len() > buf.len() {
        return Err(TextTooLong {
            len: text.len(),
            max: buf.len(),
        });
    }
    buf[..text.len()].copy_from_slice(text.as_bytes());
    *len = text.len() as u32;
    Ok(())
}

fn get_text<'a>(frame: &'static str, buf: &'a [u8], len: u32) -> Result<&'a str, FrameError> {
    let n = len as usize;
    if n > buf.len() {
        return Err(FrameError::ChannelCount {
            frame,
            field: "len",
            found: len,
            max: buf.len(),
        });
    }
    core::str::from_utf8(&buf[..n]).map_err(|_| FrameError::UnknownKind {
        frame,
        field: "text (not UTF-8)",
        found: len,
    })
}

impl ControlRequest {
    /// An empty request numbered `seq`.
    pub const fn new(seq: u64, command: u32, run_id: u64) -> Self {
        Self {
            header: Header::new(seq, 0, 0),
            command,
            len: 0,
            run_id,
            text: [0; MAX_EXPERIMENT_BYTES],
        }
    }

    /// Writes `text` into the request.
    pub fn set_text(&mut self, text: &str) -> Result<(), TextTooLong> {
        put_text(&mut self.text, &mut self.len, text)
    }

    /// Validates the header and command and returns the text.
    pub fn validated_text(&self) -> Result<&str, FrameError> {
        const F: &str = "ControlRequest";
        self.header.check(F)?;
        if !matches!(
            self.command,
            CONTROL_STOP | CONTROL_STATUS | CONTROL_SHUTDOWN | CONTROL_SUBMIT | CONTROL_SET
        ) {
            return Err(FrameError::UnknownKind {
                frame: F,
                field: "command",
                found: self.command,
            });
        }
        get_text(F, &self.text, self.len)
    }
}

impl ControlAnswer {
    /// An answer with no text for the request numbered `seq`.
    pub const fn empty(seq: u64) -> Self {
        Self {
            header: Header::new(seq, 0, 0),
            code: ANSWER_OK,
            state: 0,
            cycles_done: 0,
            cycles_total: 0,
            missed_samples: 0,
            overruns: 0,
            len: 0,
            reserved: 0,
            run_id: 0,
            text: [0; MAX_ANSWER_BYTES],
        }
    }

    /// Writes `text` into the answer; an over-long text is cut at a character boundary
    /// and marked, since an answer must always go out.
    pub fn set_text_lossy(&mut self, text: &str) {
        if put_text(&mut self.text, &mut self.len, text).is_err() {
            const MARK: &str = "… [cut]";
            let mut end = MAX_ANSWER_BYTES - MARK.len();
            while !text.is_char_boundary(end) {
                end -= 1;
            }
            self.text[..end].copy_from_slice(&text.as_bytes()[..end]);
            self.text[end..end + MARK.len()].copy_from_slice(MARK.as_bytes());
            self.len = (end + MARK.len()) as u32;
        }
    }

    /// Validates the header and returns the text.
    pub fn validated_text(&self) -> Result<&str, FrameError> {
        const F: &str = "ControlAnswer";
        self.header.check(F)?;
        get_text(F, &self.text, self.len)
    }
}
