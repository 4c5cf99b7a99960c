//! Recording across processes: `hil daemon --once` against `hil plant-sim`, the files
//! read back (in Rust, and in Python with numpy and pandas where they are installed) and
//! checked against the run's summary; Ctrl-C and SIGKILL in the middle of a run.
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use hil_recorder::{
    read_npy, Manifest, Record, CSV_FILE, NPY_FILE, NPY_HEADER_BYTES, RECORD_BYTES,
};
use hil_tests::*;

/// A lockstep run of `seconds` at 200 kHz (lockstep runs as fast as the two processes
/// can exchange frames, so this takes about as many wall seconds as it simulates).
fn lockstep(name: &str, seconds: f64) -> String {
    PiFfSine::new(name, "lockstep", 200_000.0, seconds)
        .set("seed = 7")
        .evaluate("skip_s = 0.2")
        .text()
}

struct Rig {
    name: String,
    dir: PathBuf,
    _sim: SimProcess,
}

impl Rig {
    fn new(tag: &str) -> Self {
        let name = rig(tag);
        let sim = SimProcess::start(&name, None);
        let dir = std::env::temp_dir().join(&name);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::thread::sleep(Duration::from_millis(300));
        Self {
            name,
            dir,
            _sim: sim,
        }
    }

    /// Starts `hil daemon --once` on `experiment` (lockstep needs no privileges).
    fn daemon(&self, experiment: &str) -> Child {
        let exp = self.dir.join("exp.toml");
        std::fs::write(&exp, experiment).unwrap();
        // These runs check the CSV too, whatever their length.
        let cfg = self.dir.join("daemon.toml");
        std::fs::write(
            &cfg,
            hil_daemon::config::DEFAULT_DAEMON_CONFIG
                .replace("csv_max_cycles = 100000", "csv_max_cycles = 100000000"),
        )
        .unwrap();
        let cfg = cfg.to_string_lossy();
        daemon_once(
            &["--no-rt", "--rig", &self.name, "--config", &cfg],
            &self.dir.join("runs"),
            &exp,
        )
        .spawn()
        .unwrap()
    }

    /// The one run directory under `runs/`, once it exists; fails with the daemon's
    /// output if it exits first.
    fn run_dir(&self, daemon: &mut Child, within: Duration) -> PathBuf {
        let until = Instant::now() + within;
        loop {
            if let Ok(mut it) = std::fs::read_dir(self.dir.join("runs")) {
                if let Some(Ok(e)) = it.next() {
                    return e.path();
                }
            }
            if let Ok(Some(status)) = daemon.try_wait() {
                let mut err = String::new();
                if let Some(mut e) = daemon.stderr.take() {
                    let _ = std::io::Read::read_to_string(&mut e, &mut err);
                }
                panic!("the daemon exited ({status}) before any run directory appeared:\n{err}");
            }
            assert!(Instant::now() < until, "no run directory appeared");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Waits for the daemon and returns its JSON summary.
fn summary_of(child: Child) -> serde_json::Value {
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("daemon stderr:\n{stderr}");
    let last = stdout.trim().lines().last().unwrap_or("");
    serde_json::from_str(last).unwrap_or_else(|e| panic!("summary JSON: {e}\n{stdout}\n{stderr}"))
}

/// Rows in the .npy header as a reader would see them now.
fn header_rows(npy: &Path) -> Option<u64> {
    let bytes = std::fs::read(npy).ok()?;
    let text = std::str::from_utf8(bytes.get(10..NPY_HEADER_BYTES)?).ok()?;
    text.split("'shape': (")
        .nth(1)?
        .split(',')
        .next()?
        .trim()
        .parse()
        .ok()
}

/// Every sequence number from 0, none missing: a lockstep run has no overruns.
fn assert_complete(recs: &[Record], cycles: u64) {
    assert_eq!(recs.len() as u64, cycles, "one record per cycle");
    for (k, r) in recs.iter().enumerate() {
        assert_eq!(r.seq, k as u64, "record {k} holds cycle {}", r.seq);
    }
}

fn assert_recording_lossless(s: &serde_json::Value) {
    let rec = &s["recording"];
    let cycles = s["cycles_done"].as_u64().unwrap();
    assert!(cycles > 0);
    assert_eq!(rec["records_expected"], cycles, "{rec}");
    assert_eq!(rec["records_written"], cycles, "{rec}");
    assert_eq!(rec["records_lost"], 0, "{rec}");
    assert_eq!(rec["write_error"], serde_json::Value::Null, "{rec}");
}

/// `python3` with numpy and pandas, or why not.
fn python() -> Result<(), String> {
    let out = Command::new("python3")
        .args(["-c", "import numpy, pandas"])
        .output()
        .map_err(|e| format!("python3 not runnable: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "python3 lacks numpy/pandas ({}); `python3 -m pip install numpy pandas` enables it",
            String::from_utf8_lossy(&out.stderr)
                .trim()
                .lines()
                .last()
                .unwrap_or("")
        ))
    }
}

/// Loads the files with numpy and pandas and checks them against summary.json, the way a
/// user would: np.load, pd.read_csv, the tracking metrics recomputed from e.
const PY_CHECK: &str = r#"
import json, sys
import numpy as np, pandas as pd
d = sys.argv[1]
s = json.load(open(d + "/summary.json"))
a = np.load(d + "/telemetry.npy")
assert a.dtype.itemsize == 68, a.dtype
assert len(a) == s["cycles_done"] == s["recording"]["records_written"], (len(a), s["cycles_done"])
assert (a["seq"] == np.arange(len(a))).all()
c = pd.read_csv(d + "/telemetry.csv")
assert len(c) == len(a), (len(c), len(a))
assert np.array_equal(c["y_um"].to_numpy(), a["y"], equal_nan=True)
assert np.array_equal(c["u_V"].to_numpy(), a["u"], equal_nan=True)
assert (c["exchange_ns"].to_numpy() == a["exchange"]).all()
df = pd.DataFrame(a)
assert list(df.columns)[:6] == ["seq", "t", "r", "y", "u", "e"]
tr = s["tracking"]
w = df[(df.t >= tr["window_start_s"] - 1e-12) & df.y.notna()]
assert len(w) == tr["samples"], (len(w), tr["samples"])
max_e = w.e.abs().max() if len(w) else 0.0
rms = float(np.sqrt((w.e ** 2).mean())) if len(w) else 0.0
assert max_e == tr["max_abs_error"], (max_e, tr["max_abs_error"])
assert abs(rms - tr["rms_error"]) <= 1e-9 * max(1.0, tr["rms_error"]), (rms, tr["rms_error"])
assert (w.u.abs().max() if len(w) else 0.0) == tr["peak_abs_u"]
m = json.load(open(d + "/manifest.json"))
assert m["recording"]["records_lost"] == 0
assert m["seeds"]["experiment"] == 7
print(f"python: {len(a)} rows, max|e| {max_e:.6f}, rms {rms:.6f} match summary.json")
"#;

fn python_check(dir: &Path) {
    match python() {
        Ok(()) => {
            let out = Command::new("python3")
                .arg("-c")
                .arg(PY_CHECK)
                .arg(dir)
                .output()
                .unwrap();
            println!("{}", String::from_utf8_lossy(&out.stdout));
            assert!(
                out.status.success(),
                "python check failed:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        Err(why) => hil_test_support::skip(format!("the Python read-back: {why}")),
    }
}

#[test]
fn a_lockstep_run_is_recorded_whole_and_matches_its_summary() {
    let rig = Rig::new("rec-lockstep");
    let s = summary_of(rig.daemon(&lockstep("rec-lockstep", 1.0)));
    assert_eq!(s["end"]["reason"], "completed", "{s}");
    assert_recording_lossless(&s);
    let dir = std::fs::read_dir(rig.dir.join("runs"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let recs = read_npy(&dir.join(NPY_FILE)).unwrap();
    assert_complete(&recs, s["cycles_done"].as_u64().unwrap());

    // The tracking metrics, recomputed from the recorded e over the summary's window.
    let tr = &s["tracking"];
    let ws = tr["window_start_s"].as_f64().unwrap();
    let win: Vec<&Record> = recs
        .iter()
        .filter(|r| r.t >= ws - 1e-12 && !r.y.is_nan())
        .collect();
    assert_eq!(win.len() as u64, tr["samples"].as_u64().unwrap());
    let max_e = win.iter().map(|r| r.e.abs()).fold(0.0, f64::max);
    assert_eq!(max_e, tr["max_abs_error"].as_f64().unwrap());
    for r in &recs {
        assert_eq!(r.e, r.r - r.y, "e = r - y at cycle {}", r.seq);
    }

    // CSV: a header with units, one row per record, the same numbers.
    let csv = std::fs::read_to_string(dir.join(CSV_FILE)).unwrap();
    let mut lines = csv.lines();
    assert!(lines
        .next()
        .unwrap()
        .starts_with("seq,t_s,r_um,y_um,u_V,e_um,"));
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), recs.len());
    let last: Vec<&str> = rows[rows.len() - 1].split(',').collect();
    assert_eq!(last[3].parse::<f64>().unwrap(), recs[recs.len() - 1].y);

    let m = Manifest::read(&dir).unwrap();
    assert_eq!(m.recording.records_written, recs.len() as u64);
    assert_eq!(m.summary["cycles_done"], s["cycles_done"]);
    assert!(m.experiment_text.contains("rec-lockstep"));
    assert!(m.daemon_config["recording"]["enabled"].as_bool().unwrap());
    assert_eq!(m.binary.header_bytes, NPY_HEADER_BYTES);
    python_check(&dir);

    // The report of this run: every chart as PNG and SVG, the metrics in the table.
    let out = rig.dir.join("report");
    let st = Command::new(hil_binary())
        .arg("report")
        .arg(&dir)
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    for stem in [
        "tracking",
        "error",
        "control",
        "hysteresis",
        "latency-exchange",
    ] {
        for ext in ["png", "svg"] {
            let p = out.join(format!("{stem}.{ext}"));
            assert!(
                std::fs::metadata(&p)
                    .map(|m| m.len() > 1000)
                    .unwrap_or(false),
                "{p:?}"
            );
        }
    }
    // Lockstep has no wake-up latency: no empty chart for it.
    assert!(!out.join("latency-wake.png").exists());
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let max_e = format!("{:.4}", tr["max_abs_error"].as_f64().unwrap());
    assert!(
        md.contains(&max_e),
        "max |e| {max_e} not in the report:\n{md}"
    );
    assert!(md.contains("![Hysteresis loop"));
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("<img src=\"tracking.svg\"") && html.contains(&max_e));
}

fn signal(child: &Child, sig: &str) {
    let ok = Command::new("kill")
        .arg(sig)
        .arg(child.id().to_string())
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill {sig} failed");
}

/// Waits until the recorder has flushed some rows (the header says so mid-run).
fn wait_for_rows(npy: &Path, at_least: u64) -> u64 {
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        if let Some(n) = header_rows(npy) {
            if n >= at_least {
                return n;
            }
        }
        assert!(
            Instant::now() < until,
            "the recorder flushed no rows within 30 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn ctrl_c_keeps_everything_recorded_so_far_flushed_and_readable() {
    let rig = Rig::new("rec-sigint");
    // 2 M cycles, longer than the test waits: the signal ends it. (Not longer still: the
    // daemon refuses runs whose recording would not fit on the disk.)
    let mut daemon = rig.daemon(&lockstep("rec-sigint", 10.0));
    let npy = rig
        .run_dir(&mut daemon, Duration::from_secs(20))
        .join(NPY_FILE);
    // Past the evaluation window's start (0.2 s = 40 000 cycles), so there are metrics
    // to compare.
    wait_for_rows(&npy, 60_000);
    signal(&daemon, "-INT");
    let s = summary_of(daemon);
    assert_eq!(s["end"]["reason"], "signal", "{s}");
    assert_recording_lossless(&s);
    let cycles = s["cycles_done"].as_u64().unwrap();
    assert!(cycles < 2_000_000, "the run was cut short");
    assert!(s["tracking"]["samples"].as_u64().unwrap() > 0);
    let dir = npy.parent().unwrap();
    assert_eq!(header_rows(&npy), Some(cycles));
    assert_eq!(
        std::fs::metadata(&npy).unwrap().len(),
        (NPY_HEADER_BYTES as u64) + cycles * RECORD_BYTES as u64
    );
    assert_complete(&read_npy(&npy).unwrap(), cycles);
    let csv_rows = std::fs::read_to_string(dir.join(CSV_FILE))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(csv_rows as u64, cycles);
    python_check(dir);
}

#[test]
fn after_sigkill_the_npy_file_is_still_a_valid_array() {
    let rig = Rig::new("rec-sigkill");
    let mut daemon = rig.daemon(&lockstep("rec-sigkill", 10.0));
    let npy = rig
        .run_dir(&mut daemon, Duration::from_secs(20))
        .join(NPY_FILE);
    wait_for_rows(&npy, 20_000);
    std::thread::sleep(Duration::from_millis(300));
    signal(&daemon, "-KILL");
    let _ = daemon.wait();
    // No close, no final header: what the last periodic flush left must load, and hold
    // every cycle from 0 up to its count.
    let rows = header_rows(&npy).unwrap();
    assert!(rows >= 20_000);
    let recs = read_npy(&npy).unwrap();
    assert_complete(&recs, rows);
    if python().is_ok() {
        let out = Command::new("python3")
            .args(["-c", "import numpy, sys; a = numpy.load(sys.argv[1]); print(len(a)); assert len(a) == int(sys.argv[2])"])
            .arg(&npy)
            .arg(rows.to_string())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}
