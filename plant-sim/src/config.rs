use hil_control::spec::PlantSpec;
use serde::Deserialize;

/// The configuration `hil-plant-sim` runs with when none is given: the Nano-OP65 stage of
/// the dissertation with every hysteresis weight perturbed by +0.15 µm/V against the
/// controller's nominal inverse (its robustness runs, Table 3.1).
pub const DEFAULT_SIM_CONFIG: &str = include_str!("../default-sim.toml");

/// `hil-plant-sim`'s configuration file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Rig whose services to serve.
    #[serde(default = "default_rig")]
    pub rig: String,
    /// The simulated stage.
    pub plant: PlantSpec,
    /// Output handling, as a DAQ driver would do it.
    #[serde(default)]
    pub io: IoSection,
    /// Priority, core and pacing of the process (the systemd unit reads them from here).
    #[serde(default)]
    pub realtime: hil_exchange::PeerRealtime,
}

/// Output handling.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IoSection {
    /// Output value when idle, at start and after faults, V.
    #[serde(default)]
    pub safe_output: f64,
    /// Lowest output the simulated amplifier accepts, V; lower requests are clamped.
    #[serde(default = "neg_big")]
    pub output_min: f64,
    /// Highest output, V.
    #[serde(default = "big")]
    pub output_max: f64,
}

impl Default for IoSection {
    fn default() -> Self {
        Self {
            safe_output: 0.0,
            output_min: neg_big(),
            output_max: big(),
        }
    }
}

fn default_rig() -> String {
    shm_schema::DEFAULT_RIG.to_owned()
}
fn big() -> f64 {
    1e6
}
fn neg_big() -> f64 {
    -1e6
}

pub use hil_exchange::ConfigError;

impl SimConfig {
    /// Parses and validates `text`; `origin` names it in errors, with the line of the
    /// refused key where the text has it.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ConfigError> {
        Self::parse_unlocated(text, origin).map_err(|e| e.locate(text))
    }

    fn parse_unlocated(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: SimConfig = toml::from_str(text).map_err(|e| ConfigError::parse(origin, e))?;
        let invalid = |key: &str, detail: String| ConfigError::invalid(origin, key, detail);
        shm_schema::ServiceNames::new(&cfg.rig).map_err(|e| invalid("rig", e.to_string()))?;
        cfg.realtime
            .validate()
            .map_err(|e| invalid("realtime", e))?;
        let io = &cfg.io;
        if !(io.output_min.is_finite()
            && io.output_max.is_finite()
            && io.output_min < io.output_max)
        {
            return Err(invalid(
                "io.output_min",
                format!(
                    "{} must be below io.output_max ({})",
                    io.output_min, io.output_max
                ),
            ));
        }
        if !(io.output_min..=io.output_max).contains(&io.safe_output) {
            return Err(invalid(
                "io.safe_output",
                format!(
                    "{} must lie in [io.output_min, io.output_max]",
                    io.safe_output
                ),
            ));
        }
        // Build once at a typical rate (or the only one a discrete-time model has) so a
        // bad plant is reported at start, not at the first experiment.
        let ts = cfg.plant.native_sample_period().unwrap_or(1e-4);
        cfg.plant.build(ts).map_err(|e| ConfigError::Read {
            origin: origin.to_owned(),
            detail: e.to_string(),
        })?;
        Ok(cfg)
    }
}
