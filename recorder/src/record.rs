//! The on-disk record: the per-cycle values a user analyses, packed to 68 bytes so that
//! 20 kHz × 10 min (12 M cycles) stays under 1 GB in the binary file.
use shm_schema::Telemetry;

/// One column of the record, as the files and the manifest describe it.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Column {
    /// Field name in the .npy dtype and the CSV header (without unit).
    pub name: &'static str,
    /// NumPy type string (little-endian).
    pub dtype: &'static str,
    /// Unit; empty for counts and bit fields.
    pub unit: &'static str,
    /// What it is.
    pub description: &'static str,
}

/// The columns, in file order.
pub const COLUMNS: [Column; 11] = [
    Column {
        name: "seq",
        dtype: "<u8",
        unit: "",
        description: "cycle number k (gaps: overruns skipped cycles, or lost records)",
    },
    Column {
        name: "t",
        dtype: "<f8",
        unit: "s",
        description: "experiment time k·Ts",
    },
    Column {
        name: "r",
        dtype: "<f8",
        unit: "um",
        description: "reference",
    },
    Column {
        name: "y",
        dtype: "<f8",
        unit: "um",
        description: "measured output (NaN: sample missed)",
    },
    Column {
        name: "u",
        dtype: "<f8",
        unit: "V",
        description: "actuator command sent",
    },
    Column {
        name: "e",
        dtype: "<f8",
        unit: "um",
        description: "tracking error r - y",
    },
    Column {
        name: "wake_latency",
        dtype: "<u4",
        unit: "ns",
        description: "actual - scheduled cycle start (0 in lockstep)",
    },
    Column {
        name: "exchange",
        dtype: "<u4",
        unit: "ns",
        description: "sample request sent -> sample received",
    },
    Column {
        name: "compute",
        dtype: "<u4",
        unit: "ns",
        description: "controller compute time",
    },
    Column {
        name: "sample_to_actuation",
        dtype: "<u4",
        unit: "ns",
        description: "sample taken by the I/O process -> actuation sent (0: sample missed)",
    },
    Column {
        name: "flags",
        dtype: "<u4",
        unit: "",
        description:
            "bit 0 missed sample, 1 overrun, 2 output limited, 3 safe state, 4 parameter changed",
    },
];

/// Bytes of one record on disk.
pub const RECORD_BYTES: usize = 68;

/// One cycle as stored.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Record {
    /// See [`COLUMNS`].
    pub seq: u64,
    /// Experiment time, s.
    pub t: f64,
    /// Reference.
    pub r: f64,
    /// Measured output.
    pub y: f64,
    /// Actuator command.
    pub u: f64,
    /// Tracking error.
    pub e: f64,
    /// ns.
    pub wake_latency: u32,
    /// ns.
    pub exchange: u32,
    /// ns.
    pub compute: u32,
    /// ns.
    pub sample_to_actuation: u32,
    /// `TELEMETRY_*` bits.
    pub flags: u32,
}

/// Durations above 4.29 s do not fit 32 bits; they are stored as `u32::MAX`, which no
/// cycle that finished can honestly have taken anyway.
fn ns32(v: u64) -> u32 {
    u32::try_from(v).unwrap_or(u32::MAX)
}

impl From<&Telemetry> for Record {
    fn from(t: &Telemetry) -> Self {
        Self {
            seq: t.header.seq,
            t: t.t,
            r: t.r,
            y: t.y,
            u: t.u,
            e: t.e,
            wake_latency: ns32(t.wake_latency_ns),
            exchange: ns32(t.exchange_ns),
            compute: ns32(t.compute_ns),
            sample_to_actuation: ns32(t.sample_to_actuation_ns),
            flags: t.flags,
        }
    }
}

impl Record {
    /// Little-endian packed bytes, field order of [`COLUMNS`].
    pub fn to_bytes(&self) -> [u8; RECORD_BYTES] {
        let mut b = [0u8; RECORD_BYTES];
        b[0..8].copy_from_slice(&self.seq.to_le_bytes());
        for (i, v) in [self.t, self.r, self.y, self.u, self.e].iter().enumerate() {
            b[8 + 8 * i..16 + 8 * i].copy_from_slice(&v.to_le_bytes());
        }
        let ints = [
            self.wake_latency,
            self.exchange,
            self.compute,
            self.sample_to_actuation,
            self.flags,
        ];
        for (i, v) in ints.iter().enumerate() {
            b[48 + 4 * i..52 + 4 * i].copy_from_slice(&v.to_le_bytes());
        }
        b
    }

    /// Inverse of [`Record::to_bytes`].
    pub fn from_bytes(b: &[u8; RECORD_BYTES]) -> Self {
        let f = |i: usize| f64::from_le_bytes(b[8 + 8 * i..16 + 8 * i].try_into().unwrap());
        let u = |i: usize| u32::from_le_bytes(b[48 + 4 * i..52 + 4 * i].try_into().unwrap());
        Self {
            seq: u64::from_le_bytes(b[0..8].try_into().unwrap()),
            t: f(0),
            r: f(1),
            y: f(2),
            u: f(3),
            e: f(4),
            wake_latency: u(0),
            exchange: u(1),
            compute: u(2),
            sample_to_actuation: u(3),
            flags: u(4),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_add_up_to_the_record_size() {
        let bytes: usize = COLUMNS
            .iter()
            .map(|c| c.dtype[2..].parse::<usize>().unwrap())
            .sum();
        assert_eq!(bytes, RECORD_BYTES);
    }

    #[test]
    fn bytes_round_trip() {
        let r = Record {
            seq: 7,
            t: 0.5,
            r: 1.0,
            y: f64::NAN,
            u: -3.25,
            e: 2.0,
            wake_latency: 1,
            exchange: 2,
            compute: 3,
            sample_to_actuation: u32::MAX,
            flags: 5,
        };
        let back = Record::from_bytes(&r.to_bytes());
        assert_eq!(back.seq, 7);
        assert!(back.y.is_nan());
        assert_eq!(back.u, -3.25);
        assert_eq!(back.sample_to_actuation, u32::MAX);
        assert_eq!(back.flags, 5);
    }
}
