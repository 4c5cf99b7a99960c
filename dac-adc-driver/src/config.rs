//! `hil-daq`'s configuration: parsed raw (unknown keys refused, toml names key and line),
//! then validated into [`DaqConfig`] with every error naming the key and its line.
use serde::Deserialize;
use toml::Spanned;

use shm_schema::{
    unit_from_symbol, ChannelInfo, ChannelMap, ROLE_DRIVE, ROLE_MONITOR, ROLE_POSITION,
    ROLE_VELOCITY, UNIT_MICROMETRE, UNIT_MICROMETRE_PER_S, UNIT_NONE, UNIT_VOLT,
};

use crate::protocol::MAX_WIRE_CHANNELS;

/// The built-in default configuration.
pub const DEFAULT_DAQ_CONFIG: &str = include_str!("../default-daq.toml");

pub use hil_exchange::ConfigError;

/// Which card type.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// A microcontroller board on a serial line.
    Serial,
    /// A comedi device.
    Comedi,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    #[serde(default = "default_rig")]
    rig: Spanned<String>,
    backend: BackendKind,
    serial: Option<RawSerial>,
    comedi: Option<crate::comedi::ComediSettings>,
    #[serde(default)]
    watchdog: RawWatchdog,
    #[serde(default)]
    output: Vec<RawOutput>,
    #[serde(default)]
    input: Vec<RawInput>,
    #[serde(default)]
    realtime: hil_exchange::PeerRealtime,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSerial {
    device: String,
    #[serde(default = "default_baud")]
    baud: u32,
    reply_timeout_us: Spanned<u64>,
    #[serde(default = "default_configure_ms")]
    configure_timeout_ms: u64,
    #[serde(default)]
    board_watchdog_ms: u16,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWatchdog {
    #[serde(default = "default_cycles")]
    cycles: Spanned<u32>,
    #[serde(default = "yes")]
    watch_daemon_node: bool,
    #[serde(default = "default_dead_ms")]
    device_dead_after_ms: u64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawOutput {
    channel: Spanned<usize>,
    volts_per_unit: Spanned<f64>,
    #[serde(default)]
    offset_v: f64,
    min: Spanned<f64>,
    max: Spanned<f64>,
    safe: Spanned<f64>,
    /// The daemon-side unit of the output (`V` by default; `um` for a stage driven in
    /// position units).
    #[serde(default)]
    unit: Option<Spanned<String>>,
    #[serde(default)]
    name: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInput {
    channel: Spanned<usize>,
    um_per_volt: Spanned<f64>,
    #[serde(default)]
    offset_um: f64,
    /// `position`, `velocity` or `monitor`; the first input is the position by default,
    /// the others monitors (recorded, never fed to a controller).
    #[serde(default)]
    role: Option<Spanned<String>>,
    #[serde(default)]
    name: Option<String>,
}

impl Default for RawWatchdog {
    fn default() -> Self {
        Self {
            cycles: default_cycles(),
            watch_daemon_node: true,
            device_dead_after_ms: default_dead_ms(),
        }
    }
}

fn default_rig() -> Spanned<String> {
    Spanned::new(0..0, shm_schema::DEFAULT_RIG.to_owned())
}
fn default_baud() -> u32 {
    115_200
}
fn default_configure_ms() -> u64 {
    200
}
fn default_cycles() -> Spanned<u32> {
    Spanned::new(0..0, 10)
}
fn default_dead_ms() -> u64 {
    10_000
}
fn yes() -> bool {
    true
}

/// The serial line.
#[derive(Clone, Debug, PartialEq)]
pub struct SerialSection {
    /// Device path.
    pub device: String,
    /// Baud rate.
    pub baud: u32,
    /// Reply budget in the loop, µs.
    pub reply_timeout_us: u64,
    /// Reply budget for CONFIGURE, ms.
    pub configure_timeout_ms: u64,
    /// The board's own watchdog, ms (0: off).
    pub board_watchdog_ms: u16,
}

/// One output: daemon value → card volts, with the clamp and safe value in daemon units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutputMap {
    /// Card channel.
    pub channel: usize,
    /// Card volts per daemon unit.
    pub volts_per_unit: f64,
    /// Card volts at daemon value 0.
    pub offset_v: f64,
    /// Lowest daemon value passed on; lower requests are clamped.
    pub min: f64,
    /// Highest daemon value passed on.
    pub max: f64,
    /// Safe value, daemon units.
    pub safe: f64,
    /// What the daemon is told this output is.
    pub info: ChannelInfo,
}

impl OutputMap {
    /// Card volts for daemon value `u` (already clamped).
    pub fn volts(&self, u: f64) -> f64 {
        u * self.volts_per_unit + self.offset_v
    }
}

/// One input: card volts → µm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputMap {
    /// Card channel.
    pub channel: usize,
    /// µm per card volt.
    pub um_per_volt: f64,
    /// µm at 0 V.
    pub offset_um: f64,
    /// What the daemon is told this input is.
    pub info: ChannelInfo,
}

impl InputMap {
    /// µm for card volts `v`.
    pub fn um(&self, v: f64) -> f64 {
        v * self.um_per_volt + self.offset_um
    }
}

/// A validated configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct DaqConfig {
    /// Rig whose services to serve.
    pub rig: String,
    /// Card type.
    pub backend: BackendKind,
    /// The serial line (when `backend = "serial"`).
    pub serial: Option<SerialSection>,
    /// The `[comedi]` table (parsed with the rest, so its errors name their line too).
    pub comedi: Option<crate::comedi::ComediSettings>,
    /// Outputs safe after this many periods without a frame from the daemon.
    pub watchdog_cycles: u32,
    /// Also watch the daemon's iceoryx2 node.
    pub watch_daemon_node: bool,
    /// Exit when every card operation failed for this long, ms (0: never).
    pub device_dead_after_ms: u64,
    /// Daemon output i → card.
    pub outputs: Vec<OutputMap>,
    /// Card → daemon input i.
    pub inputs: Vec<InputMap>,
    /// Priority, core and pacing of the process (the systemd unit reads them from here).
    pub realtime: hil_exchange::PeerRealtime,
}

impl DaqConfig {
    /// Card channels needed per direction (highest mapped channel + 1).
    pub fn card_channels(&self) -> (usize, usize) {
        let o = self
            .outputs
            .iter()
            .map(|m| m.channel + 1)
            .max()
            .unwrap_or(0);
        let i = self.inputs.iter().map(|m| m.channel + 1).max().unwrap_or(0);
        (o, i)
    }

    /// Safe volts on every card output (unmapped channels at 0 V).
    pub fn card_safe_volts(&self) -> Vec<f64> {
        let mut v = vec![0.0; self.card_channels().0];
        for m in &self.outputs {
            v[m.channel] = m.volts(m.safe);
        }
        v
    }

    /// Parses and validates `text`; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let raw: Raw = toml::from_str(text).map_err(|e| ConfigError::parse(origin, e))?;
        let line = |span: core::ops::Range<usize>| {
            if span.is_empty() && span.start == 0 {
                0
            } else {
                text[..span.start.min(text.len())].matches('\n').count() + 1
            }
        };
        let bad = |span: core::ops::Range<usize>, key: String, detail: String| {
            ConfigError::invalid_at(origin, line(span), &key, detail)
        };
        shm_schema::ServiceNames::new(raw.rig.get_ref())
            .map_err(|e| bad(raw.rig.span(), "rig".into(), e.to_string()))?;
        let serial = match (raw.backend, raw.serial) {
            (BackendKind::Serial, None) => {
                return Err(bad(
                    0..0,
                    "serial".into(),
                    "backend = \"serial\" needs a [serial] table".into(),
                ))
            }
            (_, Some(s)) => {
                let t = *s.reply_timeout_us.get_ref();
                if !(10..=1_000_000).contains(&t) {
                    return Err(bad(
                        s.reply_timeout_us.span(),
                        "serial.reply_timeout_us".into(),
                        format!("{t} µs: use 10 ..= 1000000"),
                    ));
                }
                Some(SerialSection {
                    device: s.device,
                    baud: s.baud,
                    reply_timeout_us: t,
                    configure_timeout_ms: s.configure_timeout_ms,
                    board_watchdog_ms: s.board_watchdog_ms,
                })
            }
            (BackendKind::Comedi, None) => None,
        };
        if raw.backend == BackendKind::Comedi && raw.comedi.is_none() {
            return Err(bad(
                0..0,
                "comedi".into(),
                "backend = \"comedi\" needs a [comedi] table".into(),
            ));
        }
        let cycles = *raw.watchdog.cycles.get_ref();
        if cycles == 0 {
            return Err(bad(
                raw.watchdog.cycles.span(),
                "watchdog.cycles".into(),
                "must be at least 1".into(),
            ));
        }
        if let Err(e) = raw.realtime.validate() {
            return Err(bad(0..0, "realtime".into(), e));
        }
        if raw.output.is_empty() || raw.output.len() > shm_schema::MAX_CHANNELS {
            return Err(bad(
                0..0,
                "output".into(),
                format!("give 1 to {} [[output]] tables", shm_schema::MAX_CHANNELS),
            ));
        }
        if raw.input.is_empty() || raw.input.len() > shm_schema::MAX_CHANNELS {
            return Err(bad(
                0..0,
                "input".into(),
                format!("give 1 to {} [[input]] tables", shm_schema::MAX_CHANNELS),
            ));
        }
        let mut outputs = Vec::new();
        for (i, o) in raw.output.iter().enumerate() {
            let key = |k: &str| format!("output[{i}].{k}");
            let ch = *o.channel.get_ref();
            if ch >= MAX_WIRE_CHANNELS || raw.output[..i].iter().any(|p| *p.channel.get_ref() == ch)
            {
                return Err(bad(
                    o.channel.span(),
                    key("channel"),
                    format!("{ch}: must be below {MAX_WIRE_CHANNELS} and not mapped twice"),
                ));
            }
            let g = *o.volts_per_unit.get_ref();
            if !(g.is_finite() && g != 0.0) {
                return Err(bad(
                    o.volts_per_unit.span(),
                    key("volts_per_unit"),
                    "must be finite and non-zero".into(),
                ));
            }
            let (min, max, safe) = (*o.min.get_ref(), *o.max.get_ref(), *o.safe.get_ref());
            if !(min.is_finite() && max.is_finite() && min < max) {
                return Err(bad(
                    o.max.span(),
                    key("max"),
                    format!("min ({min}) must be below max ({max})"),
                ));
            }
            if !(min..=max).contains(&safe) {
                return Err(bad(
                    o.safe.span(),
                    key("safe"),
                    format!("{safe} must lie in [min, max] = [{min}, {max}]"),
                ));
            }
            if !o.offset_v.is_finite() {
                return Err(bad(
                    o.volts_per_unit.span(),
                    key("offset_v"),
                    "must be finite".into(),
                ));
            }
            let unit = match &o.unit {
                None => UNIT_VOLT,
                Some(u) => unit_from_symbol(u.get_ref()).ok_or_else(|| {
                    bad(
                        u.span(),
                        key("unit"),
                        format!("{:?}: not a unit; use V, um or m", u.get_ref()),
                    )
                })?,
            };
            let name = o.name.clone().unwrap_or_else(|| format!("ao{ch}"));
            outputs.push(OutputMap {
                channel: ch,
                volts_per_unit: g,
                offset_v: o.offset_v,
                min,
                max,
                safe,
                info: ChannelInfo::new(ROLE_DRIVE, unit, &name),
            });
        }
        let mut inputs = Vec::new();
        for (i, m) in raw.input.iter().enumerate() {
            let key = |k: &str| format!("input[{i}].{k}");
            let ch = *m.channel.get_ref();
            if ch >= MAX_WIRE_CHANNELS || raw.input[..i].iter().any(|p| *p.channel.get_ref() == ch)
            {
                return Err(bad(
                    m.channel.span(),
                    key("channel"),
                    format!("{ch}: must be below {MAX_WIRE_CHANNELS} and not mapped twice"),
                ));
            }
            let g = *m.um_per_volt.get_ref();
            if !(g.is_finite() && g != 0.0 && m.offset_um.is_finite()) {
                return Err(bad(
                    m.um_per_volt.span(),
                    key("um_per_volt"),
                    "gain must be finite and non-zero, offset finite".into(),
                ));
            }
            let (role, unit) = match m.role.as_ref().map(|r| (r.get_ref().as_str(), r.span())) {
                None if i == 0 => (ROLE_POSITION, UNIT_MICROMETRE),
                None => (ROLE_MONITOR, UNIT_NONE),
                Some(("position", _)) => (ROLE_POSITION, UNIT_MICROMETRE),
                Some(("velocity", _)) => (ROLE_VELOCITY, UNIT_MICROMETRE_PER_S),
                Some(("monitor", _)) => (ROLE_MONITOR, UNIT_NONE),
                Some((other, span)) => {
                    return Err(bad(
                        span,
                        key("role"),
                        format!("{other:?}: use \"position\", \"velocity\" or \"monitor\""),
                    ))
                }
            };
            let name = m.name.clone().unwrap_or_else(|| format!("ai{ch}"));
            inputs.push(InputMap {
                channel: ch,
                um_per_volt: g,
                offset_um: m.offset_um,
                info: ChannelInfo::new(role, unit, &name),
            });
        }
        let infos: Vec<ChannelInfo> = inputs.iter().map(|m| m.info).collect();
        let outs: Vec<ChannelInfo> = outputs.iter().map(|m| m.info).collect();
        // The daemon checks the same rules on READY; refusing here names the file's key.
        if let Err(e) = ChannelMap::check("daq.toml", &infos, &outs) {
            let why = match e {
                shm_schema::FrameError::BadDeclaration { why, .. } => why.to_owned(),
                other => other.to_string(),
            };
            return Err(bad(
                0..0,
                "input".into(),
                format!("{why} (set role on [[input]])"),
            ));
        }
        Ok(Self {
            rig: raw.rig.into_inner(),
            backend: raw.backend,
            serial,
            comedi: raw.comedi,
            watchdog_cycles: cycles,
            watch_daemon_node: raw.watchdog.watch_daemon_node,
            device_dead_after_ms: raw.watchdog.device_dead_after_ms,
            realtime: raw.realtime,
            outputs,
            inputs,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_valid() {
        let c = DaqConfig::parse(DEFAULT_DAQ_CONFIG, "default").unwrap();
        assert_eq!(c.backend, BackendKind::Serial);
        assert_eq!(c.card_channels(), (1, 1));
        assert_eq!(c.outputs[0].volts(3.5), 3.5);
    }

    #[test]
    fn an_unknown_key_is_named_with_its_line() {
        let text = DEFAULT_DAQ_CONFIG.replace("baud = 115200", "baud = 115200\nparity = \"odd\"");
        let e = DaqConfig::parse(&text, "f.toml").unwrap_err().to_string();
        assert!(e.contains("parity") && e.contains("line"), "{e}");
    }

    #[test]
    fn a_bad_value_is_named_with_key_and_line() {
        let text = DEFAULT_DAQ_CONFIG.replace("safe = 0.0", "safe = 200.0");
        let e = DaqConfig::parse(&text, "f.toml").unwrap_err().to_string();
        let want_line = text
            .lines()
            .position(|l| l.starts_with("safe = 200"))
            .unwrap()
            + 1;
        assert!(
            e.starts_with(&format!("f.toml:{want_line}: output[0].safe")),
            "{e}"
        );
        let text = DEFAULT_DAQ_CONFIG.replace("reply_timeout_us = 400", "reply_timeout_us = 1");
        let e = DaqConfig::parse(&text, "f.toml").unwrap_err().to_string();
        assert!(e.contains("serial.reply_timeout_us"), "{e}");
    }

    #[test]
    fn comedi_needs_its_table() {
        let text = DEFAULT_DAQ_CONFIG.replace("backend = \"serial\"", "backend = \"comedi\"");
        assert!(DaqConfig::parse(&text, "f").is_err());
        let ok = format!("{text}\n[comedi]\ndevice = \"/dev/comedi0\"\n");
        assert_eq!(
            DaqConfig::parse(&ok, "f").unwrap().backend,
            BackendKind::Comedi
        );
    }

    fn with_second_input(role: &str) -> String {
        let extra = format!("\n[[input]]\nchannel = 1\num_per_volt = 1.0\n{role}\n");
        // The [[input]] tables must come before [realtime], so put the new one after the first.
        DEFAULT_DAQ_CONFIG.replace(
            "name = \"stage_y\"\n",
            &format!("name = \"stage_y\"\n{extra}"),
        )
    }

    #[test]
    fn inputs_declare_their_roles_and_a_second_input_is_a_monitor_by_default() {
        let c = DaqConfig::parse(&with_second_input(""), "f").unwrap();
        assert_eq!(c.inputs.len(), 2);
        assert_eq!(c.inputs[0].info.role, ROLE_POSITION);
        assert_eq!(c.inputs[0].info.name(), "stage_y");
        assert_eq!(c.inputs[1].info.role, ROLE_MONITOR);
        assert_eq!(c.inputs[1].info.name(), "ai1");
        assert_eq!(c.outputs[0].info.role, ROLE_DRIVE);
        assert_eq!(c.outputs[0].info.unit_symbol(), "V");
        let c = DaqConfig::parse(&with_second_input("role = \"velocity\""), "f").unwrap();
        assert_eq!(c.inputs[1].info.role, ROLE_VELOCITY);
        assert_eq!(c.inputs[1].info.unit_symbol(), "µm/s");
    }

    #[test]
    fn bad_roles_are_refused_by_name() {
        let e = DaqConfig::parse(&with_second_input("role = \"speed\""), "f")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("input[1].role") && e.contains("\"speed\""),
            "{e}"
        );
        let e = DaqConfig::parse(&with_second_input("role = \"position\""), "f")
            .unwrap_err()
            .to_string();
        assert!(e.contains("more than one position"), "{e}");
        let text = DEFAULT_DAQ_CONFIG.replace("role = \"position\"", "role = \"monitor\"");
        let e = DaqConfig::parse(&text, "f").unwrap_err().to_string();
        assert!(e.contains("no input declared as the position"), "{e}");
    }
}
