//! Service names. Every service of one rig lives under `piezo-hil/<rig>/`, so two rigs
//! (two stages on one PC, or a test beside a running service) never meet.

/// The rig used when none is configured.
pub const DEFAULT_RIG: &str = "default";

/// A rig name that is not usable in a service name.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "rig name {0:?}: use 1 to 64 characters of a-z, A-Z, 0-9, '-' and '_' (it becomes part \
     of the iceoryx2 service names)"
)]
pub struct BadRigName(pub String);

/// The service names of one rig.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServiceNames {
    rig: String,
}

impl ServiceNames {
    /// Names for `rig`, checked.
    pub fn new(rig: &str) -> Result<Self, BadRigName> {
        let ok = !rig.is_empty()
            && rig.len() <= 64
            && rig
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
        if ok {
            Ok(Self {
                rig: rig.to_owned(),
            })
        } else {
            Err(BadRigName(rig.to_owned()))
        }
    }

    /// The rig.
    pub fn rig(&self) -> &str {
        &self.rig
    }

    /// Daemon → I/O process, [`crate::Downlink`].
    pub fn downlink(&self) -> String {
        format!("piezo-hil/{}/io/downlink", self.rig)
    }

    /// I/O process → daemon, [`crate::Uplink`].
    pub fn uplink(&self) -> String {
        format!("piezo-hil/{}/io/uplink", self.rig)
    }

    /// I/O process → daemon, [`crate::IoConfig`] on every BEGIN.
    pub fn io_config(&self) -> String {
        format!("piezo-hil/{}/io/config", self.rig)
    }

    /// Daemon → anyone, [`crate::Telemetry`].
    pub fn telemetry(&self) -> String {
        format!("piezo-hil/{}/telemetry-batches", self.rig)
    }

    /// Client ↔ daemon, [`crate::ControlRequest`] / [`crate::ControlAnswer`].
    pub fn control(&self) -> String {
        format!("piezo-hil/{}/control", self.rig)
    }
}
