//! What a page (or any client) may ask of the console, parsed from untrusted bytes: the
//! body of `POST /api/command` and every WebSocket text message go through [`parse`], so
//! there is one set of rules and one place that can be fuzzed.

use std::fmt;

/// Largest client message, bytes: an experiment of the control service's maximum size,
/// escaped as JSON (every byte may double), plus the envelope.
pub const MAX_MESSAGE_BYTES: usize = 2 * shm_schema::MAX_EXPERIMENT_BYTES + 1024;
/// Longest parameter name: the daemon's names are short (`kp`, `reference.amplitude`).
pub const MAX_NAME_LEN: usize = 64;

/// One request from a client.
#[derive(Clone, Debug, PartialEq)]
pub enum ClientMessage {
    /// Validate an experiment text as `hil check` does, without a daemon.
    Check {
        /// Experiment TOML.
        text: String,
        /// Where it came from (a file name), named in the errors as `hil check` names
        /// the path.
        origin: String,
    },
    /// Validate and submit an experiment (CONTROL_SUBMIT).
    Start {
        /// Experiment TOML.
        text: String,
        /// As for `Check`.
        origin: String,
    },
    /// Stop the running experiment (CONTROL_STOP).
    Stop,
    /// Put the outputs at the safe value: the daemon does that by stopping the run.
    Safe,
    /// Change a named controller parameter of the running run.
    Set {
        /// Parameter name.
        name: String,
        /// New value (finite).
        value: f64,
        /// Cycle at which to apply it; `None`: the next cycle.
        at_cycle: Option<u64>,
    },
    /// The latest rig state, as `GET /api/state` gives it.
    State,
}

impl ClientMessage {
    /// Whether the message would change what the rig does (refused in read-only mode).
    pub fn changes_the_rig(&self) -> bool {
        matches!(
            self,
            Self::Start { .. } | Self::Stop | Self::Safe | Self::Set { .. }
        )
    }
}

/// Why a message was refused, in words a person can act on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MessageError(pub String);

impl fmt::Display for MessageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for MessageError {}

fn err<T>(msg: impl Into<String>) -> Result<T, MessageError> {
    Err(MessageError(msg.into()))
}

/// Parses one client message: a JSON object with a `cmd` and that command's fields, and
/// nothing else.
pub fn parse(bytes: &[u8]) -> Result<ClientMessage, MessageError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return err(format!(
            "message of {} bytes refused: at most {MAX_MESSAGE_BYTES} bytes",
            bytes.len()
        ));
    }
    let text = std::str::from_utf8(bytes)
        .map_err(|e| MessageError(format!("message refused: not UTF-8 ({e})")))?;
    let value: serde_json::Value = serde_json::from_str(text)
        .map_err(|e| MessageError(format!("message refused: not JSON ({e})")))?;
    let serde_json::Value::Object(obj) = value else {
        return err("message refused: expected a JSON object like {\"cmd\": \"stop\"}");
    };
    let cmd = match obj.get("cmd") {
        Some(serde_json::Value::String(s)) => s.as_str(),
        Some(_) => return err("message refused: \"cmd\" must be a string"),
        None => return err("message refused: no \"cmd\" (check, start, stop, safe, set, state)"),
    };
    let allowed: &[&str] = match cmd {
        "check" | "start" => &["cmd", "text", "origin"],
        "set" => &["cmd", "name", "value", "at_cycle"],
        "stop" | "safe" | "state" => &["cmd"],
        other => {
            return err(format!(
                "message refused: unknown cmd {:?} (check, start, stop, safe, set, state)",
                clip(other)
            ))
        }
    };
    if let Some(k) = obj.keys().find(|k| !allowed.contains(&k.as_str())) {
        return err(format!(
            "message refused: unknown key {:?} for cmd {cmd:?}",
            clip(k)
        ));
    }
    let text = || -> Result<String, MessageError> {
        match obj.get("text") {
            Some(serde_json::Value::String(s)) if s.len() > shm_schema::MAX_EXPERIMENT_BYTES => {
                err(format!(
                    "experiment of {} bytes refused: at most {} bytes",
                    s.len(),
                    shm_schema::MAX_EXPERIMENT_BYTES
                ))
            }
            Some(serde_json::Value::String(s)) => Ok(s.clone()),
            Some(_) => err("message refused: \"text\" must be a string"),
            None => err("message refused: no \"text\" (the experiment file's contents)"),
        }
    };
    let origin = || -> Result<String, MessageError> {
        match obj.get("origin") {
            None | Some(serde_json::Value::Null) => Ok("uploaded experiment".into()),
            Some(serde_json::Value::String(s))
                if !s.is_empty() && s.len() <= 200 && !s.chars().any(char::is_control) =>
            {
                Ok(s.clone())
            }
            Some(_) => {
                err("message refused: \"origin\" must be a file name of 1 to 200 characters")
            }
        }
    };
    Ok(match cmd {
        "check" => ClientMessage::Check {
            text: text()?,
            origin: origin()?,
        },
        "start" => ClientMessage::Start {
            text: text()?,
            origin: origin()?,
        },
        "stop" => ClientMessage::Stop,
        "safe" => ClientMessage::Safe,
        "state" => ClientMessage::State,
        _ => {
            let name = match obj.get("name") {
                Some(serde_json::Value::String(s)) => s.clone(),
                Some(_) => return err("message refused: \"name\" must be a string"),
                None => return err("message refused: no \"name\" (the parameter, e.g. kp)"),
            };
            check_name(&name)?;
            let value = match obj.get("value") {
                Some(serde_json::Value::Number(n)) => n.as_f64().ok_or_else(|| {
                    MessageError("message refused: \"value\" is not a number".into())
                })?,
                Some(_) => return err("message refused: \"value\" must be a number"),
                None => return err("message refused: no \"value\""),
            };
            if !value.is_finite() {
                return err(format!("{name} = {value} refused: not a finite number"));
            }
            let at_cycle = match obj.get("at_cycle") {
                None | Some(serde_json::Value::Null) => None,
                Some(serde_json::Value::Number(n)) => Some(n.as_u64().ok_or_else(|| {
                    MessageError(
                        "message refused: \"at_cycle\" must be a cycle number (an integer ≥ 0)"
                            .into(),
                    )
                })?),
                Some(_) => return err("message refused: \"at_cycle\" must be an integer"),
            };
            ClientMessage::Set {
                name,
                value,
                at_cycle,
            }
        }
    })
}

/// A parameter name as the daemon spells them: letters, digits, `_` and `.`.
fn check_name(name: &str) -> Result<(), MessageError> {
    let ok = !name.is_empty()
        && name.len() <= MAX_NAME_LEN
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '.');
    if ok {
        Ok(())
    } else {
        err(format!(
            "parameter name {:?} refused: 1 to {MAX_NAME_LEN} letters, digits, '_' or '.'",
            clip(name)
        ))
    }
}

/// A client's string, cut short enough to quote back in an error.
fn clip(s: &str) -> String {
    s.chars().take(40).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn well_formed_messages_parse() {
        assert_eq!(parse(br#"{"cmd":"stop"}"#), Ok(ClientMessage::Stop));
        assert_eq!(
            parse(br#"{"cmd":"set","name":"kp","value":1.5}"#),
            Ok(ClientMessage::Set {
                name: "kp".into(),
                value: 1.5,
                at_cycle: None
            })
        );
        assert_eq!(
            parse(br#"{"cmd":"set","name":"reference.amplitude","value":-2,"at_cycle":100}"#),
            Ok(ClientMessage::Set {
                name: "reference.amplitude".into(),
                value: -2.0,
                at_cycle: Some(100)
            })
        );
        assert_eq!(
            parse(br#"{"cmd":"start","text":"name = \"x\""}"#),
            Ok(ClientMessage::Start {
                text: "name = \"x\"".into(),
                origin: "uploaded experiment".into()
            })
        );
    }

    #[test]
    fn malformed_messages_are_refused_with_a_reason() {
        let cases: &[(&[u8], &str)] = &[
            (b"", "not JSON"),
            (b"\xff\xfe", "not UTF-8"),
            (b"[1,2]", "expected a JSON object"),
            (br#"{"cmd":1}"#, "must be a string"),
            (br#"{"cmd":"launch"}"#, "unknown cmd"),
            (br#"{"cmd":"stop","run":1}"#, "unknown key"),
            (br#"{"cmd":"set","name":"kp"}"#, "no \"value\""),
            (
                br#"{"cmd":"set","name":"kp","value":"1"}"#,
                "must be a number",
            ),
            (br#"{"cmd":"set","name":"kp","value":1e999}"#, "not JSON"),
            (br#"{"cmd":"set","name":"k p","value":1}"#, "name"),
            (
                br#"{"cmd":"set","name":"kp","value":1,"at_cycle":-1}"#,
                "at_cycle",
            ),
            (
                br#"{"cmd":"set","name":"kp","value":1,"at_cycle":1.5}"#,
                "at_cycle",
            ),
            (br#"{"cmd":"start"}"#, "no \"text\""),
        ];
        for (input, want) in cases {
            let e = parse(input).expect_err(&String::from_utf8_lossy(input));
            assert!(
                e.0.contains(want),
                "{:?}: {e}",
                String::from_utf8_lossy(input)
            );
        }
        let big = format!(
            r#"{{"cmd":"start","text":"{}"}}"#,
            "a".repeat(MAX_MESSAGE_BYTES)
        );
        assert!(parse(big.as_bytes()).unwrap_err().0.contains("at most"));
        let long = format!(
            r#"{{"cmd":"start","text":"{}"}}"#,
            "a".repeat(shm_schema::MAX_EXPERIMENT_BYTES + 1)
        );
        assert!(parse(long.as_bytes())
            .unwrap_err()
            .0
            .contains("experiment of"));
    }

    /// Thousands of random and mutated inputs: every one parses or is refused with a
    /// sentence, and none panics.
    #[test]
    fn random_bytes_never_panic() {
        let seeds: &[&[u8]] = &[
            br#"{"cmd":"set","name":"kp","value":1.5,"at_cycle":7}"#,
            br#"{"cmd":"start","text":"name = \"a\"\nmode = \"lockstep\""}"#,
            br#"{"cmd":"stop"}"#,
        ];
        // A fixed xorshift: the same inputs every run, so a failure reproduces.
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for i in 0..20_000 {
            let input: Vec<u8> = if i % 2 == 0 {
                let n = (next() % 200) as usize;
                (0..n).map(|_| next() as u8).collect()
            } else {
                let mut v = seeds[i % seeds.len()].to_vec();
                for _ in 0..(1 + next() % 4) {
                    let at = (next() as usize) % v.len().max(1);
                    match next() % 3 {
                        0 if !v.is_empty() => v[at] = next() as u8,
                        1 => v.insert(at.min(v.len()), next() as u8),
                        _ if !v.is_empty() => {
                            v.remove(at);
                        }
                        _ => {}
                    }
                }
                v
            };
            if let Err(e) = parse(&input) {
                assert!(!e.0.is_empty());
                assert!(e.0.len() < 400, "{e}");
            }
        }
    }

    proptest::proptest! {
        #[test]
        fn any_string_is_parsed_or_refused(s in ".{0,300}") {
            let _ = parse(s.as_bytes());
        }

        #[test]
        fn finite_values_round_trip(v in -1e15f64..1e15, name in "[a-z][a-z0-9_.]{0,20}") {
            let msg = serde_json::json!({"cmd": "set", "name": name, "value": v}).to_string();
            match parse(msg.as_bytes()) {
                // serde_json's default float parser may be one ulp off; a gain does not care.
                Ok(ClientMessage::Set { value, .. }) => {
                    proptest::prop_assert!((value - v).abs() <= 4.0 * f64::EPSILON * v.abs())
                }
                other => proptest::prop_assert!(false, "{other:?}"),
            }
        }
    }
}
