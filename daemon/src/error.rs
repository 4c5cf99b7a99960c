/// A configuration or experiment file that cannot be used. Every message names the file
/// and the key (and, for syntax and unknown keys, the line).
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// TOML syntax, an unknown key or a mistyped value; toml's message carries the line,
    /// the column and the key.
    #[error("{origin}: {detail}")]
    Parse {
        /// File name or `built-in default`.
        origin: String,
        /// The parser's message.
        detail: String,
    },
    /// The file could not be read, or is not one a daemon would accept.
    #[error("{origin}: {detail}")]
    Read {
        /// File name.
        origin: String,
        /// What is wrong.
        detail: String,
    },
    /// A value outside its range.
    #[error("{origin}: {key}: {reason}")]
    Invalid {
        /// File name.
        origin: String,
        /// Dotted key.
        key: String,
        /// What is wrong, with the value.
        reason: String,
    },
}

pub(crate) fn invalid(origin: &str, key: &str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        origin: origin.to_owned(),
        key: key.to_owned(),
        reason: reason.into(),
    }
}

pub(crate) fn parse<T: serde::de::DeserializeOwned>(
    text: &str,
    origin: &str,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::Parse {
        origin: origin.to_owned(),
        detail: e.to_string().trim_end().to_owned(),
    })
}
