//! A recorded run leaves the project the ways labs take data: `hil export --format mat`
//! loads in scipy.io.loadmat and `--format parquet` in pyarrow and pandas, with the same
//! values as telemetry.npy and the run's units,
//! and the shipped Python reader `piezo_hil.read_run` gives a DataFrame with units and
//! flag columns.
use std::path::{Path, PathBuf};
use std::process::Command;

use hil_daemon::experiment_text::PiFfSine;

fn hil(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(args)
        .output()
        .unwrap()
}

/// Records `experiment` (its text) with `hil demo` under `scratch/runs`; the run's directory.
fn run_dir(scratch: &Path, experiment: &PiFfSine) -> PathBuf {
    let exp = scratch.join("exp.toml");
    std::fs::write(&exp, experiment.text()).unwrap();
    let runs = scratch.join("runs");
    let o = hil(&[
        "demo",
        "--no-rt",
        "--experiment",
        exp.to_str().unwrap(),
        "--output-dir",
        runs.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::read_dir(&runs)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.is_dir())
        .unwrap()
}

/// `hil export DIR --format FORMAT --out OUT`, which must succeed.
fn export(dir: &Path, format: &str, out: &Path) {
    let o = hil(&[
        "export",
        dir.to_str().unwrap(),
        "--format",
        format,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn python(script: &str) -> String {
    let py = Path::new(env!("CARGO_MANIFEST_DIR")).join("../python");
    let o = Command::new("python3")
        .arg("-c")
        .arg(script)
        .env("PYTHONPATH", py)
        .env("PYTHONIOENCODING", "utf-8")
        .output()
        .expect("python3");
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

fn needs(module: &str) -> bool {
    let ok = Command::new("python3")
        .args(["-c", &format!("import {module}")])
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        hil_test_support::skip(format!(
            "python3 cannot import {module} (.ci/run installs it)"
        ));
    }
    ok
}

#[test]
fn a_run_exports_to_mat_and_reads_into_pandas_with_units_and_flags() {
    if !(needs("numpy") && needs("scipy") && needs("pandas") && needs("pyarrow")) {
        return;
    }
    let scratch = std::env::temp_dir().join(format!("hil-export-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch).unwrap();
    let dir = run_dir(
        &scratch,
        &PiFfSine::new("export", "lockstep", 10_000.0, 0.2).kp(0.0),
    );
    let mat = scratch.join("run.mat");
    export(&dir, "mat", &mat);
    let out = python(&format!(
        r#"
import json, numpy as np, scipy.io
m = scipy.io.loadmat({mat:?})
rec = np.load({npy:?})
for name in rec.dtype.names:
    a = m[name][:, 0]
    b = rec[name].astype(float)
    assert a.shape == b.shape, (name, a.shape, b.shape)
    assert np.array_equal(a, b, equal_nan=True), name
units = json.loads(str(m["units_json"][0]))
manifest = json.loads(str(m["manifest_json"][0]))
print(len(rec), units["y"], units["u"], manifest["summary"]["experiment"])
"#,
        mat = mat.display().to_string(),
        npy = dir.join("telemetry.npy").display().to_string(),
    ));
    let words: Vec<&str> = out.split_whitespace().collect();
    assert_eq!(words[0], "2000", "{out}");
    assert_eq!(&words[1..], ["µm", "V", "export"], "{out}");

    let out = python(&format!(
        r#"
import piezo_hil
df = piezo_hil.read_run({dir:?})
assert {{"t", "y", "u", "missed_sample", "overrun", "retuned"}} <= set(df.columns)
assert df.missed_sample.dtype == bool
print(len(df), df.attrs["units"]["y"], int(df.missed_sample.sum()))
"#,
        dir = dir.display().to_string()
    ));
    assert_eq!(
        out.split_whitespace().collect::<Vec<_>>(),
        ["2000", "µm", "0"],
        "{out}"
    );

    // Parquet: the .npy's values and types (unsigned stays unsigned, NaN stays NaN), the
    // units and the manifest in the file's metadata, read by pyarrow and by pandas.
    let pq = scratch.join("run.parquet");
    export(&dir, "parquet", &pq);
    let out = python(&format!(
        r#"
import json, numpy as np, pandas as pd, pyarrow.parquet as pq
t = pq.read_table({pq:?})
rec = np.load({npy:?})
assert t.column_names == list(rec.dtype.names), (t.column_names, rec.dtype.names)
for name in rec.dtype.names:
    a = t.column(name).to_numpy()
    assert a.dtype == rec.dtype[name].newbyteorder("="), (name, a.dtype, rec.dtype[name])
    assert np.array_equal(a, rec[name], equal_nan=a.dtype.kind == "f"), name
meta = t.schema.metadata
units = json.loads(meta[b"piezo_hil.units"])
manifest = json.loads(meta[b"piezo_hil.manifest"])
df = pd.read_parquet({pq:?})
print(t.num_rows, len(df), units["y"], units["u"], manifest["summary"]["experiment"])
"#,
        pq = pq.display().to_string(),
        npy = dir.join("telemetry.npy").display().to_string(),
    ));
    assert_eq!(
        out.split_whitespace().collect::<Vec<_>>(),
        ["2000", "2000", "µm", "V", "export"],
        "{out}"
    );

    // A format the tool does not write is refused by name.
    let o = hil(&["export", dir.to_str().unwrap(), "--format", "xlsx"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("give mat, parquet or csv"));
    let _ = std::fs::remove_dir_all(&scratch);
}

#[test]
fn an_experiments_extra_signals_are_recorded_row_for_row_and_read_into_pandas() {
    if !(needs("numpy") && needs("pandas")) {
        return;
    }
    let scratch = std::env::temp_dir().join(format!("hil-signals-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch).unwrap();
    let dir = run_dir(
        &scratch,
        &PiFfSine::new("signals", "lockstep", 10_000.0, 0.2)
            .kp(0.0)
            .signals(&["integral", "command", "velocity", "input0"]),
    );
    // With kp = 0 and g = 1 the PI's command is r plus its integral action, cycle for
    // cycle; the velocity is the simulator's declared channel, which follows the slope
    // of y (not equal to a finite difference: the stage rings near 2 kHz, at a fifth of
    // the sample rate).
    let out = python(&format!(
        r#"
import numpy as np, piezo_hil
sig = np.load({sig:?})
rec = np.load({npy:?})
assert sig.dtype.names == ("seq", "integral", "command", "velocity", "input0"), sig.dtype.names
assert np.array_equal(sig["seq"], rec["seq"])
# Input 0 is the position channel as it arrived: y itself.
assert np.array_equal(sig["input0"], rec["y"], equal_nan=True)
gap = np.abs(sig["command"] - (rec["r"] + sig["integral"])).max()
slope = (rec["y"][2:] - rec["y"][:-2]) / 2e-4
rel = 1 - np.corrcoef(slope, sig["velocity"][1:-1])[0, 1]
df = piezo_hil.read_run({dir:?})
print(len(sig), gap, rel, np.abs(sig["integral"]).max() > 0, df.attrs["units"]["velocity"], "command" in df.columns)
"#,
        sig = dir.join("signals.npy").display().to_string(),
        npy = dir.join("telemetry.npy").display().to_string(),
        dir = dir.display().to_string(),
    ));
    let w: Vec<&str> = out.split_whitespace().collect();
    assert_eq!(w[0], "2000", "{out}");
    assert!(
        w[1].parse::<f64>().unwrap() < 1e-9,
        "command ≠ r + integral: {out}"
    );
    assert!(
        w[2].parse::<f64>().unwrap() < 0.05,
        "velocity is not y's slope: {out}"
    );
    assert_eq!(&w[3..], ["True", "µm/s", "True"], "{out}");

    // Exports carry them too, with the velocity's unit.
    let mat = scratch.join("s.mat");
    let pq = scratch.join("s.parquet");
    for (format, file) in [("mat", &mat), ("parquet", &pq)] {
        export(&dir, format, file);
    }
    if needs("scipy") && needs("pyarrow") {
        let out = python(&format!(
            r#"
import json, numpy as np, scipy.io, pyarrow.parquet as pq
sig = np.load({sig:?})
m = scipy.io.loadmat({mat:?})
t = pq.read_table({pq:?})
for name in ("integral", "command", "velocity"):
    assert np.array_equal(m[name][:, 0], sig[name], equal_nan=True), name
    assert np.array_equal(t.column(name).to_numpy(), sig[name], equal_nan=True), name
print(json.loads(t.schema.metadata[b"piezo_hil.units"])["velocity"], json.loads(str(m["units_json"][0]))["integral"] == "")
"#,
            sig = dir.join("signals.npy").display().to_string(),
            mat = mat.display().to_string(),
            pq = pq.display().to_string(),
        ));
        assert_eq!(
            out.split_whitespace().collect::<Vec<_>>(),
            ["µm/s", "True"],
            "{out}"
        );
    }

    // A name the controller does not have is refused before anything runs, naming the
    // ones it has.
    let bad = scratch.join("bad.toml");
    let text = PiFfSine::new("bad", "lockstep", 10_000.0, 0.2)
        .signals(&["integral", "sliding"])
        .text();
    std::fs::write(&bad, text).unwrap();
    let o = hil(&["check", bad.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("recording.signals[1]")
            && err.contains(
                "\"sliding\" is not a signal of pi-ff: give one of integral, command, velocity, input0 to input3"
            ),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&scratch);
}
