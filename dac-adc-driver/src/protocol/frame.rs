//! The frames of the serial protocol (see `docs/serial-protocol.md`): fixed little-endian
//! layouts, a CRC-16 appended big-endian, the whole COBS-encoded and ended by 0x00.
//! Everything here works on caller-provided buffers: nothing allocates.
use super::cobs;
use super::crc::crc16;

/// Protocol version carried in every frame; a board speaking another refuses the frame.
pub const PROTOCOL_VERSION: u8 = 1;
/// Most channels per direction a frame can carry.
pub const MAX_WIRE_CHANNELS: usize = 8;
/// A sample value meaning "no valid reading" (converter out of range): `i32::MIN`.
pub const SAMPLE_INVALID: i32 = i32::MIN;

/// Command type: (re)configure the board for an experiment.
pub const CMD_CONFIGURE: u8 = 0x01;
/// Command type: optionally apply outputs, then sample the inputs.
pub const CMD_EXCHANGE: u8 = 0x02;
/// Command type: put every output at its safe value and hold it.
pub const CMD_SAFE: u8 = 0x03;
/// A reply's type is its command's with this bit set.
pub const REPLY_BIT: u8 = 0x80;

/// Exchange flag: apply the outputs carried before sampling (otherwise hold them).
pub const FLAG_APPLY: u8 = 1 << 0;

/// Board status: every output is at its safe value.
pub const BOARD_OUTPUTS_SAFE: u16 = 1 << 0;
/// Board status: the board's watchdog drove the outputs safe since the last reply.
pub const BOARD_WATCHDOG: u16 = 1 << 1;
/// Board status: an input is out of its converter range (its sample is [`SAMPLE_INVALID`]).
pub const BOARD_INPUT_OOR: u16 = 1 << 2;
/// Board status: an output was clamped to the DAC range.
pub const BOARD_OUTPUT_CLAMPED: u16 = 1 << 3;
/// Board status: the board received a frame it could not decode since the last reply.
pub const BOARD_RX_ERROR: u16 = 1 << 4;
/// Board status: no CONFIGURE received yet; outputs are safe and commands are refused.
pub const BOARD_NOT_CONFIGURED: u16 = 1 << 5;
/// Board status: this command was refused (wrong version, channel count or type).
pub const BOARD_REFUSED: u16 = 1 << 6;

/// Payload bytes before the samples of a command.
pub const COMMAND_HEADER: usize = 8;
/// Payload bytes before the samples of a reply.
pub const REPLY_HEADER: usize = 14;
/// Bytes a CONFIGURE adds after the command header, before the safe values.
pub const CONFIGURE_EXTRA: usize = 16;
/// Largest payload (a reply with both directions full).
pub const MAX_PAYLOAD: usize = REPLY_HEADER + 8 * MAX_WIRE_CHANNELS;
/// Largest frame on the wire: payload, CRC, COBS overhead and the delimiter.
pub const MAX_WIRE: usize = cobs::max_encoded_len(MAX_PAYLOAD + 2) + 1;

/// Why a frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// COBS framing was broken.
    #[error("framing: {0}")]
    Cobs(#[from] cobs::CobsError),
    /// More bytes arrived without a delimiter than any frame can have.
    #[error("more than {0} bytes without a frame delimiter")]
    Overlong(usize),
    /// The CRC does not match.
    #[error("CRC 0x{found:04x} received, 0x{computed:04x} computed")]
    Crc {
        /// CRC in the frame.
        found: u16,
        /// CRC of the payload.
        computed: u16,
    },
    /// Too short for its type or its channel counts.
    #[error("{len} bytes, {need} needed")]
    Length {
        /// Bytes present.
        len: usize,
        /// Bytes the header implies.
        need: usize,
    },
    /// An unknown type byte.
    #[error("unknown frame type 0x{0:02x}")]
    Type(u8),
    /// Another protocol version.
    #[error("protocol version {0}, this side speaks {PROTOCOL_VERSION}")]
    Version(u8),
    /// A channel count above [`MAX_WIRE_CHANNELS`].
    #[error("{0} channels, at most {MAX_WIRE_CHANNELS}")]
    Channels(u8),
}

/// Host → board.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Command {
    /// [`CMD_CONFIGURE`], [`CMD_EXCHANGE`] or [`CMD_SAFE`].
    pub kind: u8,
    /// `FLAG_*` bits (exchange only).
    pub flags: u8,
    /// Echoed in the reply.
    pub seq: u32,
    /// Outputs in use.
    pub n_out: u8,
    /// Inputs in use.
    pub n_in: u8,
    /// CONFIGURE: sample period of the experiment, ns.
    pub period_ns: u32,
    /// CONFIGURE: board watchdog, ms (0: off).
    pub watchdog_ms: u16,
    /// CONFIGURE: seed for an emulated board's noise; firmware ignores it.
    pub seed: u64,
    /// EXCHANGE: outputs, µV at the connector; CONFIGURE: the safe values, µV.
    pub outputs: [i32; MAX_WIRE_CHANNELS],
}

/// Board → host.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Reply {
    /// The command's type | [`REPLY_BIT`].
    pub kind: u8,
    /// `BOARD_*` bits.
    pub status: u16,
    /// The command's `seq`.
    pub seq: u32,
    /// The board's cycle counter: APPLY exchanges executed since CONFIGURE.
    pub cycle: u32,
    /// Outputs reported.
    pub n_out: u8,
    /// Inputs reported.
    pub n_in: u8,
    /// Outputs really on the DACs after this command, µV.
    pub outputs: [i32; MAX_WIRE_CHANNELS],
    /// Inputs sampled after applying, µV ([`SAMPLE_INVALID`] when out of range).
    pub inputs: [i32; MAX_WIRE_CHANNELS],
}

impl Command {
    /// A command of `kind` with everything else zero.
    pub const fn new(kind: u8, seq: u32, n_out: u8, n_in: u8) -> Self {
        Self {
            kind,
            flags: 0,
            seq,
            n_out,
            n_in,
            period_ns: 0,
            watchdog_ms: 0,
            seed: 0,
            outputs: [0; MAX_WIRE_CHANNELS],
        }
    }

    /// Writes the payload (no CRC) into `buf`; returns its length.
    pub fn write_payload(&self, buf: &mut [u8; MAX_PAYLOAD]) -> usize {
        buf[0] = self.kind;
        buf[1] = self.flags;
        buf[2..6].copy_from_slice(&self.seq.to_le_bytes());
        buf[6] = self.n_out;
        buf[7] = self.n_in;
        let mut at = COMMAND_HEADER;
        let n_out = (self.n_out as usize).min(MAX_WIRE_CHANNELS);
        match self.kind {
            CMD_CONFIGURE => {
                buf[8] = PROTOCOL_VERSION;
                buf[9] = 0;
                buf[10..14].copy_from_slice(&self.period_ns.to_le_bytes());
                buf[14..16].copy_from_slice(&self.watchdog_ms.to_le_bytes());
                buf[16..24].copy_from_slice(&self.seed.to_le_bytes());
                at += CONFIGURE_EXTRA;
                at = put_samples(buf, at, &self.outputs[..n_out]);
            }
            CMD_EXCHANGE => at = put_samples(buf, at, &self.outputs[..n_out]),
            _ => {}
        }
        at
    }

    /// Parses a payload (CRC already checked and removed).
    pub fn parse(p: &[u8]) -> Result<Self, DecodeError> {
        need(p, COMMAND_HEADER)?;
        let mut c = Command::new(p[0], u32_at(p, 2), p[6], p[7]);
        c.flags = p[1];
        channels(c.n_out)?;
        channels(c.n_in)?;
        let n_out = c.n_out as usize;
        match c.kind {
            CMD_CONFIGURE => {
                need(p, COMMAND_HEADER + CONFIGURE_EXTRA + 4 * n_out)?;
                if p[8] != PROTOCOL_VERSION {
                    return Err(DecodeError::Version(p[8]));
                }
                c.period_ns = u32_at(p, 10);
                c.watchdog_ms = u16::from_le_bytes([p[14], p[15]]);
                c.seed = u64::from_le_bytes(p[16..24].try_into().unwrap_or([0; 8]));
                get_samples(p, 24, &mut c.outputs[..n_out]);
            }
            CMD_EXCHANGE => {
                need(p, COMMAND_HEADER + 4 * n_out)?;
                get_samples(p, COMMAND_HEADER, &mut c.outputs[..n_out]);
            }
            CMD_SAFE => {}
            t => return Err(DecodeError::Type(t)),
        }
        Ok(c)
    }
}

impl Reply {
    /// A reply to `cmd` with no samples and status 0.
    pub const fn to(cmd: &Command) -> Self {
        Self {
            kind: cmd.kind | REPLY_BIT,
            status: 0,
            seq: cmd.seq,
            cycle: 0,
            n_out: 0,
            n_in: 0,
            outputs: [0; MAX_WIRE_CHANNELS],
            inputs: [0; MAX_WIRE_CHANNELS],
        }
    }

    /// Writes the payload (no CRC) into `buf`; returns its length.
    pub fn write_payload(&self, buf: &mut [u8; MAX_PAYLOAD]) -> usize {
        buf[0] = self.kind;
        buf[1] = PROTOCOL_VERSION;
        buf[2..4].copy_from_slice(&self.status.to_le_bytes());
        buf[4..8].copy_from_slice(&self.seq.to_le_bytes());
        buf[8..12].copy_from_slice(&self.cycle.to_le_bytes());
        buf[12] = self.n_out;
        buf[13] = self.n_in;
        let n_out = (self.n_out as usize).min(MAX_WIRE_CHANNELS);
        let n_in = (self.n_in as usize).min(MAX_WIRE_CHANNELS);
        let at = put_samples(buf, REPLY_HEADER, &self.outputs[..n_out]);
        put_samples(buf, at, &self.inputs[..n_in])
    }

    /// Parses a payload (CRC already checked and removed).
    pub fn parse(p: &[u8]) -> Result<Self, DecodeError> {
        need(p, REPLY_HEADER)?;
        if !matches!(p[0] & !REPLY_BIT, CMD_CONFIGURE | CMD_EXCHANGE | CMD_SAFE)
            || p[0] & REPLY_BIT == 0
        {
            return Err(DecodeError::Type(p[0]));
        }
        if p[1] != PROTOCOL_VERSION {
            return Err(DecodeError::Version(p[1]));
        }
        let mut r = Reply {
            kind: p[0],
            status: u16::from_le_bytes([p[2], p[3]]),
            seq: u32_at(p, 4),
            cycle: u32_at(p, 8),
            n_out: channels(p[12])?,
            n_in: channels(p[13])?,
            outputs: [0; MAX_WIRE_CHANNELS],
            inputs: [0; MAX_WIRE_CHANNELS],
        };
        let (n_out, n_in) = (r.n_out as usize, r.n_in as usize);
        need(p, REPLY_HEADER + 4 * (n_out + n_in))?;
        get_samples(p, REPLY_HEADER, &mut r.outputs[..n_out]);
        get_samples(p, REPLY_HEADER + 4 * n_out, &mut r.inputs[..n_in]);
        Ok(r)
    }
}

/// Appends the CRC to `payload[..len]`, COBS-encodes it and the delimiter into `wire`;
/// returns the bytes to send.
pub fn seal(payload: &[u8; MAX_PAYLOAD], len: usize, wire: &mut [u8; MAX_WIRE]) -> usize {
    let mut with_crc = [0u8; MAX_PAYLOAD + 2];
    with_crc[..len].copy_from_slice(&payload[..len]);
    with_crc[len..len + 2].copy_from_slice(&crc16(&payload[..len]).to_be_bytes());
    let n = cobs::encode(&with_crc[..len + 2], &mut wire[..]);
    wire[n] = 0;
    n + 1
}

/// Undoes [`seal`] for one frame whose delimiter was already removed: COBS-decodes `frame`
/// into `payload`, checks and strips the CRC; returns the payload length.
pub fn open(frame: &[u8], payload: &mut [u8; MAX_PAYLOAD + 2]) -> Result<usize, DecodeError> {
    let n = cobs::decode(frame, &mut payload[..])?;
    if n < 3 {
        return Err(DecodeError::Length { len: n, need: 3 });
    }
    let found = u16::from_be_bytes([payload[n - 2], payload[n - 1]]);
    let computed = crc16(&payload[..n - 2]);
    if found != computed {
        return Err(DecodeError::Crc { found, computed });
    }
    Ok(n - 2)
}

/// Encodes a command ready to send; returns the bytes in `wire`.
pub fn encode_command(cmd: &Command, wire: &mut [u8; MAX_WIRE]) -> usize {
    let mut p = [0u8; MAX_PAYLOAD];
    let n = cmd.write_payload(&mut p);
    seal(&p, n, wire)
}

/// Encodes a reply ready to send; returns the bytes in `wire`.
pub fn encode_reply(reply: &Reply, wire: &mut [u8; MAX_WIRE]) -> usize {
    let mut p = [0u8; MAX_PAYLOAD];
    let n = reply.write_payload(&mut p);
    seal(&p, n, wire)
}

/// Volts to the wire's integer microvolts, rounded to nearest, saturating.
pub fn volts_to_uv(v: f64) -> i32 {
    let uv = (v * 1e6).round();
    if uv.is_nan() {
        0
    } else {
        uv.clamp(i32::MIN as f64 + 1.0, i32::MAX as f64) as i32
    }
}

/// The wire's microvolts to volts; `None` for [`SAMPLE_INVALID`].
pub fn uv_to_volts(uv: i32) -> Option<f64> {
    (uv != SAMPLE_INVALID).then_some(uv as f64 * 1e-6)
}

fn need(p: &[u8], n: usize) -> Result<(), DecodeError> {
    if p.len() < n {
        Err(DecodeError::Length {
            len: p.len(),
            need: n,
        })
    } else {
        Ok(())
    }
}

fn channels(n: u8) -> Result<u8, DecodeError> {
    if n as usize > MAX_WIRE_CHANNELS {
        Err(DecodeError::Channels(n))
    } else {
        Ok(n)
    }
}

fn u32_at(p: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([p[at], p[at + 1], p[at + 2], p[at + 3]])
}

fn put_samples(buf: &mut [u8], mut at: usize, s: &[i32]) -> usize {
    for v in s {
        buf[at..at + 4].copy_from_slice(&v.to_le_bytes());
        at += 4;
    }
    at
}

fn get_samples(p: &[u8], mut at: usize, out: &mut [i32]) {
    for v in out {
        *v = i32::from_le_bytes([p[at], p[at + 1], p[at + 2], p[at + 3]]);
        at += 4;
    }
}
