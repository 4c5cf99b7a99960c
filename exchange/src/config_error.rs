//! One error type for every file a rig reads: the daemon's, the simulator's and the
//! driver's configuration, and experiment files. Each message names the file and the key,
//! and the line where it is known.
use core::fmt::Display;

/// A configuration or experiment file that cannot be used.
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
    /// The file could not be read, or is not one the program would accept.
    #[error("{origin}: {detail}")]
    Read {
        /// File name.
        origin: String,
        /// What is wrong.
        detail: String,
    },
    /// A value outside its range.
    #[error("{origin}{}: {key}: {detail}", at_line(*line))]
    Invalid {
        /// File name.
        origin: String,
        /// 1-based line of the value; 0 when not known (an absent key, a whole table).
        line: usize,
        /// Dotted key.
        key: String,
        /// What is wrong, with the value.
        detail: String,
    },
}

fn at_line(line: usize) -> String {
    if line == 0 {
        String::new()
    } else {
        format!(":{line}")
    }
}

impl ConfigError {
    /// The parser refused `origin`.
    pub fn parse(origin: &str, detail: impl Display) -> Self {
        Self::Parse {
            origin: origin.to_owned(),
            detail: detail.to_string().trim_end().to_owned(),
        }
    }

    /// `key` in `origin` has a value that cannot be used; its line is not known.
    pub fn invalid(origin: &str, key: &str, detail: impl Into<String>) -> Self {
        Self::invalid_at(origin, 0, key, detail)
    }

    /// `key` on `line` of `origin` has a value that cannot be used.
    pub fn invalid_at(origin: &str, line: usize, key: &str, detail: impl Into<String>) -> Self {
        Self::Invalid {
            origin: origin.to_owned(),
            line,
            key: key.to_owned(),
            detail: detail.into(),
        }
    }

    /// The same error with the line of its key in `text` filled in, where the error names
    /// a key that the text has (a refused default names none).
    pub fn locate(self, text: &str) -> Self {
        match self {
            Self::Invalid {
                origin,
                line: 0,
                key,
                detail,
            } => Self::Invalid {
                line: key_line(text, &key).unwrap_or(0),
                origin,
                key,
                detail,
            },
            other => other,
        }
    }

    /// The dotted key of an [`ConfigError::Invalid`], for tests and for tools that point at it.
    pub fn key(&self) -> Option<&str> {
        match self {
            Self::Invalid { key, .. } => Some(key),
            _ => None,
        }
    }
}

/// The 1-based line of the value at the dotted `key` (`rate_hz`, `controller.kp`,
/// `reference.amplitudes[2]`, `output[0].safe`) in the TOML `text`, if it is there.
pub fn key_line(text: &str, key: &str) -> Option<usize> {
    use toml::de::{DeTable, DeValue};
    let root = DeTable::parse(text).ok()?;
    let mut table = root.get_ref();
    let mut span = None;
    let mut parts = key.split('.').peekable();
    while let Some(part) = parts.next() {
        let (name, index) = match part.split_once('[') {
            Some((n, rest)) => (n, Some(rest.strip_suffix(']')?.parse::<usize>().ok()?)),
            None => (part, None),
        };
        let mut value = table.get(name)?;
        if let Some(i) = index {
            let DeValue::Array(a) = value.get_ref() else {
                return None;
            };
            value = a.get(i)?;
        }
        span = Some(value.span());
        if parts.peek().is_some() {
            let DeValue::Table(t) = value.get_ref() else {
                return None;
            };
            table = t;
        }
    }
    let start = span?.start.min(text.len());
    Some(text[..start].matches('\n').count() + 1)
}

/// The text of a configuration file and the name its errors give it: the file at `path`,
/// or `default` (named `built-in default`) when there is none.
pub fn config_text(
    path: Option<&std::path::Path>,
    default: &str,
) -> Result<(String, String), ConfigError> {
    match path {
        Some(p) => {
            let origin = p.display().to_string();
            std::fs::read_to_string(p)
                .map(|t| (t, origin.clone()))
                .map_err(|e| ConfigError::Read {
                    origin,
                    detail: format!("cannot read it: {e}"),
                })
        }
        None => Ok((default.to_owned(), "built-in default".to_owned())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_file_line_and_key() {
        let e =
            ConfigError::invalid_at("daq.toml", 12, "output[0].safe", "200 is outside [-10, 10]");
        assert_eq!(
            e.to_string(),
            "daq.toml:12: output[0].safe: 200 is outside [-10, 10]"
        );
        let e = ConfigError::invalid("sim.toml", "io.safe_output", "must be finite");
        assert_eq!(e.to_string(), "sim.toml: io.safe_output: must be finite");
        assert_eq!(e.key(), Some("io.safe_output"));
        let e = ConfigError::parse("x.toml", "TOML parse error at line 3\n");
        assert_eq!(e.to_string(), "x.toml: TOML parse error at line 3");
    }

    #[test]
    fn a_refused_key_is_found_on_its_line() {
        let text = "name = \"x\"\nrate_hz = -1.0\n\n[controller]\nkind = \"pi-ff\"\nkp = -3.0\n\n\
                    [reference]\namplitudes = [\n  1.0,\n  2.0,\n]\n\n[[output]]\nsafe = 0.0\n\n\
                    [[output]]\nsafe = 200.0\n";
        for (key, line) in [
            ("rate_hz", Some(2)),
            ("controller.kp", Some(6)),
            ("reference.amplitudes[1]", Some(11)),
            ("output[1].safe", Some(18)),
            ("controller.ki", None),
            ("output[2].safe", None),
            ("name.x", None),
        ] {
            assert_eq!(key_line(text, key), line, "{key}");
        }
        let e = ConfigError::invalid("exp.toml", "controller.kp", "must be >= 0, got -3");
        assert_eq!(
            e.locate(text).to_string(),
            "exp.toml:6: controller.kp: must be >= 0, got -3"
        );
        // An absent key keeps no line; a line already known is kept.
        let e = ConfigError::invalid("exp.toml", "controller.ki", "missing");
        assert_eq!(
            e.locate(text).to_string(),
            "exp.toml: controller.ki: missing"
        );
        let e = ConfigError::invalid_at("exp.toml", 3, "rate_hz", "bad");
        assert_eq!(e.locate(text).to_string(), "exp.toml:3: rate_hz: bad");
    }

    #[test]
    fn config_text_reads_the_file_or_names_the_default() {
        let (t, o) = config_text(None, "rig = \"a\"").unwrap();
        assert_eq!(
            (t.as_str(), o.as_str()),
            ("rig = \"a\"", "built-in default")
        );
        let missing = std::path::Path::new("/nonexistent/daq.toml");
        let e = config_text(Some(missing), "").unwrap_err().to_string();
        assert!(
            e.starts_with("/nonexistent/daq.toml: cannot read it:"),
            "{e}"
        );
    }
}
