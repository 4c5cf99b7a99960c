//! Recording failures across processes: the disk filling up in the middle of a run, and
//! an output directory that cannot be written at all. Either makes the run a fault, ends
//! it with the outputs safe, leaves every file readable with whole rows only, and the
//! summary reaches the client and a place on disk.
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use hil_recorder::{read_npy, CSV_FILE, NPY_FILE, NPY_HEADER_BYTES};
use hil_tests::*;

/// A realtime run at 1 kHz: slow enough to fill a disk on cue, small enough (8000
/// records, about 2.5 MB with CSV, two extra signals and margin) to pass the disk check
/// on 4 MB.
fn run_1khz(name: &str, seconds: f64) -> String {
    PiFfSine::new(name, "realtime", 1000.0, seconds)
        .kp(0.0)
        .safe_output(0.5)
        .set(SLOW_REALTIME)
        // A third file to keep whole and in step with the other two.
        .signals(&["integral", "velocity"])
        .text()
}

fn daemon_once(rig: &str, out: &Path, state: &Path, exp: &Path, config: Option<&Path>) -> Child {
    let mut cmd = Command::new(hil_binary());
    cmd.args(["daemon", "--no-rt", "--rig", rig, "--output-dir"])
        .arg(out)
        .arg("--once")
        .arg(exp);
    if let Some(c) = config {
        cmd.arg("--config").arg(c);
    }
    cmd.env("XDG_STATE_HOME", state)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Exit code, the JSON summary the daemon printed, its stderr.
fn finish(child: Child) -> (i32, serde_json::Value, String) {
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    println!("daemon stderr:\n{stderr}");
    let last = stdout.trim().lines().last().unwrap_or("");
    let s = serde_json::from_str(last)
        .unwrap_or_else(|e| panic!("summary JSON: {e}\n{stdout}\n{stderr}"));
    (out.status.code().unwrap_or(-1), s, stderr)
}

fn header_rows(npy: &Path) -> u64 {
    let bytes = std::fs::read(npy).unwrap();
    let text = std::str::from_utf8(&bytes[10..NPY_HEADER_BYTES]).unwrap();
    text.split("'shape': (")
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .trim()
        .parse()
        .unwrap()
}

fn only_entry(dir: &Path) -> Option<PathBuf> {
    std::fs::read_dir(dir)
        .ok()?
        .flatten()
        .next()
        .map(|e| e.path())
}

struct Setup {
    rig: String,
    work: PathBuf,
    _sim: SimProcess,
}

fn setup(tag: &str) -> Setup {
    let rig = rig(tag);
    let work = std::env::temp_dir().join(format!("{rig}-work"));
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work).unwrap();
    let sim = SimProcess::start(&rig, None);
    std::thread::sleep(Duration::from_millis(300));
    Setup {
        rig,
        work,
        _sim: sim,
    }
}

impl Drop for Setup {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.work);
    }
}

/// The summary saved outside the run directory, if one was.
fn fallback_summary(s: &serde_json::Value, state: &Path) -> Option<serde_json::Value> {
    let p = PathBuf::from(s["summary_saved_at"].as_str()?);
    assert!(p.starts_with(state.join("piezo-hil")), "{}", p.display());
    Some(serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap())
}

#[test]
fn a_disk_that_fills_mid_run_stops_the_run_as_a_fault_and_keeps_whole_rows() {
    let test = "a_disk_that_fills_mid_run_stops_the_run_as_a_fault_and_keeps_whole_rows";
    let s = setup("diskfull");
    let fs = match Tmpfs::mount(&s.rig, "4m") {
        Ok(m) => m,
        Err(why) => return skip(test, &why),
    };
    let exp = s.work.join("exp.toml");
    std::fs::write(&exp, run_1khz("disk-full", 8.0)).unwrap();
    let state = s.work.join("state");
    let runs = fs.dir.join("runs");
    let mut daemon = daemon_once(&s.rig, &runs, &state, &exp, None);
    // Let some rows reach the disk, then take the rest of the space.
    let until = Instant::now() + Duration::from_secs(20);
    let npy = loop {
        if let Some(d) = only_entry(&runs) {
            let npy = d.join(NPY_FILE);
            if npy.exists() && header_rows(&npy) >= 500 {
                break npy;
            }
        }
        if let Ok(Some(st)) = daemon.try_wait() {
            panic!(
                "the daemon ended ({st}) before the disk was filled: {:?}",
                finish(daemon)
            );
        }
        assert!(Instant::now() < until, "no rows were recorded");
        std::thread::sleep(Duration::from_millis(20));
    };
    let filled_at = Instant::now();
    let filler = fs.fill();
    println!("filled the tmpfs with {filler} bytes");
    let (code, summary, _) = finish(daemon);
    let took = filled_at.elapsed();
    println!("summary: {summary}");
    assert_eq!(code, 2, "a recording failure is a fault: {summary}");
    assert_eq!(summary["end"]["reason"], "recording-failed", "{summary}");
    assert!(summary["fault"].as_bool().unwrap());
    let done = summary["cycles_done"].as_u64().unwrap();
    assert!(
        done < summary["cycles_planned"].as_u64().unwrap(),
        "the run was not stopped"
    );
    let rec = &summary["recording"];
    assert!(
        rec["write_error"]
            .as_str()
            .unwrap()
            .contains("No space left"),
        "{rec}"
    );
    // What is reported as written is what is on disk, whole and agreeing.
    let written = rec["records_written"].as_u64().unwrap();
    let dir = npy.parent().unwrap();
    let rows = read_npy(&npy).unwrap();
    assert_eq!(rows.len() as u64, written, "{rec}");
    assert_eq!(header_rows(&npy), written);
    let npy_len = std::fs::metadata(&npy).unwrap().len();
    assert_eq!(
        npy_len,
        (NPY_HEADER_BYTES + rows.len() * hil_recorder::RECORD_BYTES) as u64
    );
    // In order, none twice (a realtime run under load may skip cycles by overruns).
    for (k, w) in rows.windows(2).enumerate() {
        assert!(w[0].seq < w[1].seq, "rows {k} and {} out of order", k + 1);
    }
    let signals = dir.join(hil_recorder::SIGNALS_FILE);
    assert_eq!(
        header_rows(&signals),
        written,
        "signals.npy rows = records written"
    );
    assert_eq!(
        std::fs::metadata(&signals).unwrap().len(),
        (NPY_HEADER_BYTES + rows.len() * 24) as u64
    );
    let csv = std::fs::read_to_string(dir.join(CSV_FILE)).unwrap();
    assert!(
        csv.ends_with('\n'),
        "torn last CSV row: {:?}",
        &csv[csv.len().saturating_sub(80)..]
    );
    assert_eq!(
        csv.lines().count() as u64,
        written + 1,
        "CSV rows = records written"
    );
    let lost = rec["records_lost"].as_u64().unwrap();
    assert_eq!(lost, done - written, "{rec}");
    // The summary reached the client (printed above) and a file.
    let in_dir = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    let saved = in_dir.or_else(|| fallback_summary(&summary, &state));
    let saved = saved.expect("the summary was saved nowhere");
    assert_eq!(saved["end"]["reason"], "recording-failed");
    fault_matrix_row(
        "recording-disk-full",
        "disk full mid-run",
        "4 MB tmpfs as output dir, filled by another file once 500 rows were on disk",
        "run stopped as fault recording-failed (exit 2); files cut to whole rows, .npy \
         header = rows on disk; summary to the client and a file",
        &format!(
            "next cycle after the failed write; the daemon exited {:.0} ms after the disk filled",
            took.as_secs_f64() * 1e3
        ),
        &format!("{lost} of {done} (not writable: disk full), {written} kept"),
    );
}

#[test]
fn a_read_only_output_dir_never_drives_the_stage_and_the_summary_goes_elsewhere() {
    let test = "a_read_only_output_dir_never_drives_the_stage_and_the_summary_goes_elsewhere";
    let s = setup("rodir");
    let fs = match Tmpfs::mount(&s.rig, "1m") {
        Ok(m) => m,
        Err(why) => return skip(test, &why),
    };
    let runs = fs.dir.join("runs");
    std::fs::create_dir_all(&runs).unwrap();
    fs.remount_read_only();
    let exp = s.work.join("exp.toml");
    std::fs::write(&exp, run_1khz("read-only", 2.0)).unwrap();
    let state = s.work.join("state");

    // Recording on: the run must not go live without a place to record.
    let (code, summary, _) = finish(daemon_once(&s.rig, &runs, &state, &exp, None));
    println!("summary: {summary}");
    assert_eq!(code, 2, "{summary}");
    assert_eq!(summary["end"]["reason"], "recording-failed", "{summary}");
    assert_eq!(summary["cycles_done"], 0, "{summary}");
    assert!(
        summary["write_error"]
            .as_str()
            .unwrap()
            .contains("Read-only"),
        "{summary}"
    );
    let saved = fallback_summary(&summary, &state).expect("no fallback summary");
    assert_eq!(saved["end"]["reason"], "recording-failed");
    fault_matrix_row(
        "recording-read-only",
        "read-only output directory (recording on)",
        "output dir on a tmpfs remounted read-only",
        "run ended before its first cycle as fault recording-failed (exit 2); summary to \
         the client and $XDG_STATE_HOME/piezo-hil",
        "0 cycles: the outputs never left the safe value",
        "0 (no cycle ran)",
    );

    // Recording off: the run may go, but its summary must still be kept somewhere.
    let cfg = s.work.join("daemon.toml");
    std::fs::write(
        &cfg,
        hil_daemon::config::DEFAULT_DAEMON_CONFIG.replace("enabled = true", "enabled = false"),
    )
    .unwrap();
    let (code, summary, _) = finish(daemon_once(&s.rig, &runs, &state, &exp, Some(&cfg)));
    assert_eq!(code, 1, "results not written is an error: {summary}");
    assert_eq!(summary["end"]["reason"], "completed", "{summary}");
    assert!(
        summary["write_error"]
            .as_str()
            .unwrap()
            .contains("Read-only"),
        "{summary}"
    );
    let saved = fallback_summary(&summary, &state).expect("no fallback summary");
    assert_eq!(saved["cycles_done"], summary["cycles_done"]);
    fault_matrix_row(
        "recording-read-only-off",
        "read-only output directory (recording off)",
        "output dir on a tmpfs remounted read-only, [recording] enabled = false",
        "run completed; exit 1 (results not written); summary to the client and \
         $XDG_STATE_HOME/piezo-hil",
        "n/a (no fault during the run)",
        "n/a (recording off)",
    );
}
