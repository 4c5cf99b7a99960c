//! The per-cycle exchange between the daemon and its one I/O process (plant simulator or
//! DAQ driver). Both directions go over one publish-subscribe service each, so frames of
//! one direction arrive in the order they were sent: an actuation for cycle k always
//! reaches the I/O process before the sample request of cycle k+1.
use iceoryx2::prelude::ZeroCopySend;

use crate::header::{check_channels, check_finite};
use crate::{ChannelInfo, ChannelMap, FrameError, Header, MAX_CHANNELS};

/// Downlink kind: an experiment begins; the I/O process resets (a simulator re-discretises
/// its plant for [`Downlink::period_ns`]) and answers [`UPLINK_READY`].
pub const DOWNLINK_BEGIN: u32 = 1;
/// Downlink kind: take a sample for cycle `header.seq` now and answer [`UPLINK_SAMPLE`].
pub const DOWNLINK_SAMPLE: u32 = 2;
/// Downlink kind: apply [`Downlink::outputs`] for cycle `header.seq`; no answer. A
/// simulator advances its plant by exactly one period with these outputs held.
pub const DOWNLINK_ACTUATE: u32 = 3;
/// Downlink kind: put the outputs at [`Downlink::outputs`] (the safe values) and hold them;
/// sent while idle as a heartbeat too. Answered with [`UPLINK_STATUS`].
pub const DOWNLINK_SAFE: u32 = 4;

/// Uplink kind: answer to [`DOWNLINK_BEGIN`].
pub const UPLINK_READY: u32 = 1;
/// Uplink kind: answer to [`DOWNLINK_SAMPLE`].
pub const UPLINK_SAMPLE: u32 = 2;
/// Uplink kind: answer to [`DOWNLINK_SAFE`], or a fault reported without being asked.
pub const UPLINK_STATUS: u32 = 3;

/// Status bit: the outputs are at their safe values.
pub const STATUS_OUTPUTS_SAFE: u32 = 1 << 0;
/// Status bit: an output was clamped to the configured range since the last uplink.
pub const STATUS_OUTPUT_CLAMPED: u32 = 1 << 1;
/// Status bit: the I/O process's watchdog drove the outputs safe (no command in time).
pub const STATUS_WATCHDOG_TRIPPED: u32 = 1 << 2;
/// Status bit: an input was out of its converter range.
pub const STATUS_INPUT_OUT_OF_RANGE: u32 = 1 << 3;
/// Status bit: the device reported a fault (see the I/O process's log for details).
pub const STATUS_DEVICE_FAULT: u32 = 1 << 4;
/// Status bit: the I/O process received a frame it refused.
pub const STATUS_FRAME_REFUSED: u32 = 1 << 5;
/// Status bit: a sample request arrived for a cycle whose actuation never came.
pub const STATUS_SEQUENCE_GAP: u32 = 1 << 6;

/// Daemon → I/O process.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("piezo_hil::Downlink.v4")]
#[repr(C)]
pub struct Downlink {
    /// Common header; `seq` is the cycle number, `t_ref_ns` its deadline.
    pub header: Header,
    /// One of the `DOWNLINK_*` kinds.
    pub kind: u32,
    /// Number of meaningful entries in `outputs`.
    pub n_outputs: u32,
    /// Sample period of the experiment, ns (meaningful in [`DOWNLINK_BEGIN`]).
    pub period_ns: u64,
    /// Seed for the simulator's noise (meaningful in [`DOWNLINK_BEGIN`]).
    pub seed: u64,
    /// Output values in physical units of the actuator (volts for a piezo amplifier input).
    pub outputs: [f64; MAX_CHANNELS],
}

/// I/O process → daemon.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("piezo_hil::Uplink.v4")]
#[repr(C)]
pub struct Uplink {
    /// Common header; `seq` echoes the request, `t_ref_ns` is when the inputs were sampled.
    pub header: Header,
    /// One of the `UPLINK_*` kinds.
    pub kind: u32,
    /// `STATUS_*` bits.
    pub status: u32,
    /// Number of meaningful entries in `inputs`.
    pub n_inputs: u32,
    /// Number of meaningful entries in `outputs_applied`.
    pub n_outputs: u32,
    /// Actuations applied since the last [`DOWNLINK_BEGIN`].
    pub actuations: u64,
    /// Faults counted by the I/O process since it started.
    pub faults: u64,
    /// Input values in physical units (µm for a position sensor).
    pub inputs: [f64; MAX_CHANNELS],
    /// Outputs really on the device, after the I/O process's own clamping.
    pub outputs_applied: [f64; MAX_CHANNELS],
    /// Who answers, NUL-padded ASCII (e.g. `plant-sim:nano-op65`): for the record only,
    /// the daemon's behaviour never depends on it.
    pub source: [u8; 32],
    /// What each input is (meaningful in [`UPLINK_READY`], first `n_inputs` entries).
    pub input_channels: [ChannelInfo; MAX_CHANNELS],
    /// What each output is (meaningful in [`UPLINK_READY`], first `n_outputs` entries).
    pub output_channels: [ChannelInfo; MAX_CHANNELS],
}

impl Downlink {
    /// A frame of `kind` for cycle `seq` carrying `outputs`.
    pub fn new(kind: u32, header: Header, outputs: &[f64]) -> Self {
        let mut frame = Self {
            header,
            kind,
            n_outputs: outputs.len().min(MAX_CHANNELS) as u32,
            period_ns: 0,
            seed: 0,
            outputs: [0.0; MAX_CHANNELS],
        };
        let n = frame.n_outputs as usize;
        frame.outputs[..n].copy_from_slice(&outputs[..n]);
        frame
    }

    /// Validates a received frame: header, kind, channel count and finite outputs.
    pub fn validate(&self) -> Result<(), FrameError> {
        const F: &str = "Downlink";
        self.header.check(F)?;
        if !(DOWNLINK_BEGIN..=DOWNLINK_SAFE).contains(&self.kind) {
            return Err(FrameError::UnknownKind {
                frame: F,
                field: "kind",
                found: self.kind,
            });
        }
        let n = check_channels(F, "n_outputs", self.n_outputs)?;
        check_finite(F, "outputs", &self.outputs[..n])
    }

    /// The meaningful outputs.
    pub fn outputs(&self) -> &[f64] {
        &self.outputs[..(self.n_outputs as usize).min(MAX_CHANNELS)]
    }
}

impl Uplink {
    /// An uplink of `kind` with no channels; fill in what applies.
    pub fn new(kind: u32, header: Header) -> Self {
        Self {
            header,
            kind,
            status: 0,
            n_inputs: 0,
            n_outputs: 0,
            actuations: 0,
            faults: 0,
            inputs: [0.0; MAX_CHANNELS],
            outputs_applied: [0.0; MAX_CHANNELS],
            source: [0; 32],
            input_channels: [ChannelInfo::default(); MAX_CHANNELS],
            output_channels: [ChannelInfo::default(); MAX_CHANNELS],
        }
    }

    /// Validates a received frame: header, kind, channel counts and finite inputs. A NaN
    /// input (a converter's out-of-range reading) is refused here, so no controller ever
    /// sees it.
    pub fn validate(&self) -> Result<(), FrameError> {
        const F: &str = "Uplink";
        self.header.check(F)?;
        if !(UPLINK_READY..=UPLINK_STATUS).contains(&self.kind) {
            return Err(FrameError::UnknownKind {
                frame: F,
                field: "kind",
                found: self.kind,
            });
        }
        let n = check_channels(F, "n_inputs", self.n_inputs)?;
        check_channels(F, "n_outputs", self.n_outputs)?;
        check_finite(F, "inputs", &self.inputs[..n])
    }

    /// Sets the inputs (at most [`MAX_CHANNELS`]).
    pub fn set_inputs(&mut self, inputs: &[f64]) {
        let n = inputs.len().min(MAX_CHANNELS);
        self.n_inputs = n as u32;
        self.inputs[..n].copy_from_slice(&inputs[..n]);
    }

    /// Sets the applied outputs (at most [`MAX_CHANNELS`]).
    pub fn set_outputs_applied(&mut self, outputs: &[f64]) {
        let n = outputs.len().min(MAX_CHANNELS);
        self.n_outputs = n as u32;
        self.outputs_applied[..n].copy_from_slice(&outputs[..n]);
    }

    /// The meaningful inputs.
    pub fn inputs(&self) -> &[f64] {
        &self.inputs[..(self.n_inputs as usize).min(MAX_CHANNELS)]
    }

    /// Declares the channels (at most [`MAX_CHANNELS`] each way); a READY carries them.
    pub fn declare(&mut self, inputs: &[ChannelInfo], outputs: &[ChannelInfo]) {
        let ni = inputs.len().min(MAX_CHANNELS);
        let no = outputs.len().min(MAX_CHANNELS);
        self.input_channels = [ChannelInfo::default(); MAX_CHANNELS];
        self.output_channels = [ChannelInfo::default(); MAX_CHANNELS];
        self.input_channels[..ni].copy_from_slice(&inputs[..ni]);
        self.output_channels[..no].copy_from_slice(&outputs[..no]);
    }

    /// The channel map a READY declares, checked (see [`ChannelMap::check`]). The counts
    /// come from `n_inputs` and `n_outputs`, so a READY announces the shape of every
    /// SAMPLE that follows.
    pub fn channel_map(&self) -> Result<ChannelMap, FrameError> {
        let ni = (self.n_inputs as usize).min(MAX_CHANNELS);
        let no = (self.n_outputs as usize).min(MAX_CHANNELS);
        ChannelMap::check(
            "Uplink",
            &self.input_channels[..ni],
            &self.output_channels[..no],
        )
    }

    /// Sets [`Uplink::source`], truncated to fit.
    pub fn set_source(&mut self, name: &str) {
        self.source = [0; 32];
        let n = name.len().min(self.source.len());
        self.source[..n].copy_from_slice(&name.as_bytes()[..n]);
    }

    /// [`Uplink::source`] as text (up to the first NUL; non-UTF-8 shows as `?`).
    pub fn source(&self) -> &str {
        let end = self.source.iter().position(|&b| b == 0).unwrap_or(32);
        core::str::from_utf8(&self.source[..end]).unwrap_or("?")
    }
}
