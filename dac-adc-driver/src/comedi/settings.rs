//! The `[comedi]` table of the driver's configuration.

use std::path::PathBuf;

use serde::Deserialize;

use super::error::ComediError;
use super::ffi;

/// Analog reference of a channel.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Aref {
    /// Referenced to analog ground.
    #[default]
    Ground,
    /// Referenced to analog common.
    Common,
    /// Differential.
    Diff,
    /// Board-specific.
    Other,
}

impl Aref {
    /// comedi's `AREF_*` value.
    pub fn code(self) -> u32 {
        match self {
            Aref::Ground => ffi::AREF_GROUND,
            Aref::Common => ffi::AREF_COMMON,
            Aref::Diff => ffi::AREF_DIFF,
            Aref::Other => ffi::AREF_OTHER,
        }
    }

    /// The `SDF_*` flag a subdevice sets when it supports this reference.
    pub fn subdevice_flag(self) -> i32 {
        match self {
            Aref::Ground => ffi::SDF_GROUND,
            Aref::Common => ffi::SDF_COMMON,
            Aref::Diff => ffi::SDF_DIFF,
            Aref::Other => ffi::SDF_OTHER,
        }
    }
}

/// How to drive a comedi card. Volts only: scaling to µm is the driver's business.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ComediSettings {
    /// The device node.
    pub device: PathBuf,
    /// Analog-output subdevice; the first AO subdevice when absent.
    pub ao_subdevice: Option<u32>,
    /// Analog-input subdevice; the first AI subdevice when absent.
    pub ai_subdevice: Option<u32>,
    /// Hardware channel of each output, in the order the daemon sends them.
    pub ao_channels: Vec<u32>,
    /// Hardware channel of each input, in the order the daemon receives them.
    pub ai_channels: Vec<u32>,
    /// Range index for every output channel (see `comedi_board_info`).
    pub ao_range: u32,
    /// Range index for every input channel.
    pub ai_range: u32,
    /// Analog reference of the outputs.
    pub ao_aref: Aref,
    /// Analog reference of the inputs.
    pub ai_aref: Aref,
    /// Settling time between the output write and the input read, nanoseconds, done by the
    /// kernel's INSN_WAIT inside the same instruction list (0 = none; must be < 100 000).
    pub settling_ns: u32,
    /// Volts written to each output at open, on `write_safe` and on close; empty = 0 V each.
    pub safe_volts: Vec<f64>,
    /// Soft-calibration file; comedilib's default path for the device when absent.
    pub calibration_file: Option<PathBuf>,
}

impl Default for ComediSettings {
    fn default() -> Self {
        ComediSettings {
            device: PathBuf::from("/dev/comedi0"),
            ao_subdevice: None,
            ai_subdevice: None,
            ao_channels: vec![0],
            ai_channels: vec![0],
            ao_range: 0,
            ai_range: 0,
            ao_aref: Aref::Ground,
            ai_aref: Aref::Ground,
            settling_ns: 0,
            safe_volts: Vec::new(),
            calibration_file: None,
        }
    }
}

impl ComediSettings {
    /// Checks what can be checked without the device.
    pub fn validate(&self) -> Result<(), ComediError> {
        let bad = |field, reason: String| Err(ComediError::Settings { field, reason });
        if self.ao_channels.is_empty() {
            return bad(
                "ao_channels",
                "at least one output channel is needed".into(),
            );
        }
        if self.ai_channels.is_empty() {
            return bad("ai_channels", "at least one input channel is needed".into());
        }
        for (field, list) in [
            ("ao_channels", &self.ao_channels),
            ("ai_channels", &self.ai_channels),
        ] {
            for (i, c) in list.iter().enumerate() {
                if list[..i].contains(c) {
                    return bad(field, format!("channel {c} is listed twice"));
                }
                if *c > 0xffff {
                    return bad(field, format!("channel {c} does not fit comedi's 16 bits"));
                }
            }
        }
        for (field, r) in [("ao_range", self.ao_range), ("ai_range", self.ai_range)] {
            if r > 0xff {
                return bad(
                    field,
                    format!("range index {r} does not fit comedi's 8 bits"),
                );
            }
        }
        if self.settling_ns >= ffi::INSN_WAIT_LIMIT_NS {
            return bad(
                "settling_ns",
                format!(
                    "{} ns: the kernel's INSN_WAIT accepts less than {} ns",
                    self.settling_ns,
                    ffi::INSN_WAIT_LIMIT_NS
                ),
            );
        }
        if !self.safe_volts.is_empty() && self.safe_volts.len() != self.ao_channels.len() {
            return bad(
                "safe_volts",
                format!(
                    "{} values for {} output channels (give one per channel, or none for 0 V)",
                    self.safe_volts.len(),
                    self.ao_channels.len()
                ),
            );
        }
        if let Some(v) = self.safe_volts.iter().find(|v| !v.is_finite()) {
            return bad("safe_volts", format!("{v} is not a finite voltage"));
        }
        Ok(())
    }

    /// The safe voltage of output `i`.
    pub fn safe_volts_of(&self, i: usize) -> f64 {
        self.safe_volts.get(i).copied().unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ComediSettings, toml::de::Error> {
        toml::from_str(text)
    }

    #[test]
    fn defaults_fill_what_is_left_out() {
        let s =
            parse("ao_channels = [2, 3]\nsafe_volts = [0.5, -0.5]\nai_aref = \"diff\"").unwrap();
        assert_eq!(s.device, PathBuf::from("/dev/comedi0"));
        assert_eq!(s.ao_channels, vec![2, 3]);
        assert_eq!(s.ai_channels, vec![0]);
        assert_eq!(s.ai_aref, Aref::Diff);
        assert_eq!(s.ao_subdevice, None);
        s.validate().unwrap();
        assert_eq!(s.safe_volts_of(1), -0.5);
    }

    #[test]
    fn unknown_keys_are_rejected_by_name() {
        let e = parse("ao_chanels = [1]").unwrap_err().to_string();
        assert!(e.contains("ao_chanels"), "{e}");
    }

    #[test]
    fn validation_names_the_field() {
        let cases = [
            ("ao_channels = []", "ao_channels"),
            ("ai_channels = [1, 1]", "ai_channels"),
            ("settling_ns = 100000", "settling_ns"),
            ("ao_channels = [0, 1]\nsafe_volts = [0.0]", "safe_volts"),
            ("ai_range = 256", "ai_range"),
        ];
        for (text, field) in cases {
            let e = parse(text).unwrap().validate().unwrap_err().to_string();
            assert!(e.starts_with(&format!("[comedi] {field}:")), "{text}: {e}");
        }
        parse("settling_ns = 99999").unwrap().validate().unwrap();
    }
}
