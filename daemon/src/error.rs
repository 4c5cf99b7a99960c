pub use hil_exchange::ConfigError;

pub(crate) fn invalid(origin: &str, key: &str, reason: impl Into<String>) -> ConfigError {
    ConfigError::invalid(origin, key, reason)
}

pub(crate) fn parse<T: serde::de::DeserializeOwned>(
    text: &str,
    origin: &str,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::parse(origin, e))
}
