//! Why opening or configuring a comedi device failed.

use crate::backend::BackendError;

/// A comedi setup failure, naming the device, subdevice or setting at fault.
#[derive(Debug, thiserror::Error)]
pub enum ComediError {
    /// libcomedi.so.0 could not be loaded or lacks a symbol.
    #[error("comedilib (libcomedi.so.0) is not usable: {reason}; install the libcomedi0 package")]
    Library {
        /// The loader's message.
        reason: String,
    },
    /// A `[comedi]` setting is invalid.
    #[error("[comedi] {field}: {reason}")]
    Settings {
        /// The setting's name.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// The device node could not be opened.
    #[error("cannot open comedi device {device}: {reason}")]
    Open {
        /// Device path.
        device: String,
        /// comedilib's message.
        reason: String,
    },
    /// The device does not offer what the settings ask for.
    #[error("comedi device {device}: {reason}")]
    Device {
        /// Device path.
        device: String,
        /// What is missing or failed.
        reason: String,
    },
    /// A calibration file could not be used.
    #[error("comedi calibration {path}: {reason}")]
    Calibration {
        /// The calibration file.
        path: String,
        /// What went wrong.
        reason: String,
    },
}

impl From<ComediError> for BackendError {
    fn from(e: ComediError) -> Self {
        let device = match &e {
            ComediError::Open { device, .. } | ComediError::Device { device, .. } => {
                format!("comedi:{device}")
            }
            _ => "comedi".to_string(),
        };
        BackendError::Open {
            device,
            reason: e.to_string(),
        }
    }
}
