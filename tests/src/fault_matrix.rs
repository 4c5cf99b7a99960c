//! Rows of the fault matrix (`docs/fault-matrix.md`), written by the tests that prove
//! them: each test calls [`record`] after its assertions passed, so a row exists only
//! for a fault whose handling was just shown to work. A table generator reads every
//! `<test>.json` in [`dir`]: one JSON object per line with the keys `test`, `fault`,
//! `injected`, `outcome`, `time_to_safe_ms` (number or null) and `records_lost` (number
//! or null).
use std::path::PathBuf;

/// One row.
#[derive(Clone, Debug, Default)]
pub struct Row {
    /// The fault, in words ("board stalls 1.5 s while idle").
    pub fault: String,
    /// How the test injects it ("hil-daq-emulator --inject stall@3:1500").
    pub injected: String,
    /// What happened ("run completed, 0 missed samples").
    pub outcome: String,
    /// From the fault to the safe output on the board, ms (None: not applicable, e.g.
    /// the outputs were safe already).
    pub time_to_safe_ms: Option<f64>,
    /// Telemetry records lost (None: no run was recording).
    pub records_lost: Option<u64>,
}

/// Where the rows go: `$HIL_FAULT_MATRIX_DIR`, else `$CARGO_TARGET_DIR/fault-matrix`,
/// else `target/fault-matrix` in the workspace.
pub fn dir() -> PathBuf {
    if let Some(d) = std::env::var_os("HIL_FAULT_MATRIX_DIR") {
        return d.into();
    }
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .parent()
                .expect("workspace")
                .join("target")
        });
    target.join("fault-matrix")
}

fn json_str(s: &str) -> String {
    serde_json::Value::String(s.to_owned()).to_string()
}

fn json_num<T: Into<serde_json::Value>>(v: Option<T>) -> String {
    v.map_or(serde_json::Value::Null, Into::into).to_string()
}

/// Writes `rows` as the rows of `test` (replacing what an earlier run wrote).
pub fn record(test: &str, rows: &[Row]) {
    let d = dir();
    std::fs::create_dir_all(&d).unwrap_or_else(|e| panic!("creating {}: {e}", d.display()));
    let mut text = String::new();
    for r in rows {
        let t = r.time_to_safe_ms.filter(|t| t.is_finite());
        text.push_str(&format!(
            "{{\"test\":{},\"fault\":{},\"injected\":{},\"outcome\":{},\"time_to_safe_ms\":{},\"records_lost\":{}}}\n",
            json_str(test),
            json_str(&r.fault),
            json_str(&r.injected),
            json_str(&r.outcome),
            json_num(t),
            json_num(r.records_lost),
        ));
    }
    let p = d.join(format!("{test}.json"));
    std::fs::write(&p, text).unwrap_or_else(|e| panic!("writing {}: {e}", p.display()));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_json_lines_with_every_key() {
        let d = std::env::temp_dir().join(format!("fault-matrix-{}", std::process::id()));
        // The only test of this binary that reads the variable.
        std::env::set_var("HIL_FAULT_MATRIX_DIR", &d);
        record(
            "example",
            &[Row {
                fault: "a \"quoted\" fault".into(),
                injected: "by hand".into(),
                outcome: "safe".into(),
                time_to_safe_ms: Some(1.5),
                records_lost: None,
            }],
        );
        let text = std::fs::read_to_string(d.join("example.json")).unwrap();
        let v: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
        assert_eq!(v["fault"], "a \"quoted\" fault");
        assert_eq!(v["time_to_safe_ms"], 1.5);
        assert!(v["records_lost"].is_null());
        assert_eq!(v["test"], "example");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
