use std::path::Path;

/// What can go wrong while recording or reading a recording.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// A file could not be written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A file is not what the recorder writes.
    #[error("{path}: {why}")]
    Format {
        /// The file.
        path: String,
        /// What is wrong.
        why: String,
    },
    /// The telemetry subscriber could not be opened or read.
    #[error("telemetry: {0}")]
    Exchange(#[from] hil_exchange::ExchangeError),
    /// The recording thread could not start or died.
    #[error("recorder thread: {0}")]
    Thread(String),
    /// Not enough disk space for the run.
    #[error(
        "{dir}: the recording needs about {need_mb:.0} MB, only {free_mb:.0} MB are free \
         (shorten the run, free space, or set recording.csv = false in the daemon config)"
    )]
    DiskSpace {
        /// The output directory.
        dir: String,
        /// Estimated need, MB.
        need_mb: f64,
        /// Free, MB.
        free_mb: f64,
    },
}

impl RecorderError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.display().to_string(),
            source,
        }
    }
}
