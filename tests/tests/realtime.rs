//! The loop in real time, run `realtime` by the daemon against the simulator, tracks as
//! the same experiment does in lockstep, cycle for cycle wherever it kept its deadlines:
//! at 10 kHz here, and Table 3.1's PI (kp = 3, ki = 50, g = 1, nominal inverse) at 50 kHz
//! on a machine with cores to spare. This is what an HIL rig is for: the real-time loop is
//! as good as the simulation says.
//!
//! It needs what a lab PC gives the daemon: SCHED_FIFO, and RT throttling off for the
//! run (the loop spins through 20 µs periods), which this test turns off and restores.
use std::process::{Command, Stdio};
use std::time::Duration;

use hil_tests::*;
use shm_schema::{TELEMETRY_MISSED_SAMPLE, TELEMETRY_OVERRUN};

/// Seconds of transient left out of the comparison: the integrator's (1/(ki·g) = 20 ms)
/// and the plant's settle well within it.
const SKIP_S: f64 = 0.4;

/// How long a disturbance (a missed sample or an overrun) is let show in the tracking:
/// five of the integrator's time constants. Measured here, a cluster of missed samples
/// that put the loop 17 µm off at 100 Hz had faded to 0.0005 µm by then.
const SETTLE_S: f64 = 0.1;

fn experiment(mode: &str, freq: f64, rate_hz: f64, kp: f64) -> String {
    PiFfSine::new(
        &format!("rt-vs-lockstep-{freq}hz-{mode}"),
        mode,
        rate_hz,
        2.4,
    )
    .kp(kp)
    .frequency(freq)
    .set("on_missed_sample = \"hold\"\npeer_lost_after = 5000")
    .evaluate(format!("skip_s = {SKIP_S}"))
    .text()
}

fn newest_run(runs: &std::path::Path) -> std::path::PathBuf {
    std::fs::read_dir(runs)
        .unwrap()
        .filter_map(|e| e.ok())
        .max_by_key(|e| e.metadata().and_then(|m| m.modified()).ok())
        .unwrap()
        .path()
}

/// One run: its summary and its recorded cycles.
fn daemon_once(
    rig: &str,
    dir: &std::path::Path,
    text: &str,
) -> (serde_json::Value, Vec<hil_recorder::Record>) {
    let exp = dir.join("exp.toml");
    std::fs::write(&exp, text).unwrap();
    let out = Command::new(hil_binary())
        .args(["daemon", "--rig", rig, "--output-dir"])
        .arg(dir.join("runs"))
        .arg("--once")
        .arg(&exp)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let summary: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| {
        panic!(
            "no summary ({e}): {}\n{stdout}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    assert_eq!(summary["end"]["reason"], "completed", "{summary}");
    let run_dir = summary["output_dir"]
        .as_str()
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| newest_run(&dir.join("runs")));
    let recs = hil_recorder::read_npy(&run_dir.join(hil_recorder::NPY_FILE)).unwrap();
    (summary, recs)
}

/// The realtime run set beside the lockstep one, cycle by cycle, over the window.
#[derive(Debug)]
struct Comparison {
    /// Cycles in the window.
    window: usize,
    /// Of those, how many had no missed sample or overrun in the `SETTLE_S` before them.
    settled: usize,
    /// Largest |e_rt − e_ls| on settled cycles, µm.
    settled_deviation: f64,
    /// Largest |e| of lockstep over the window, µm.
    lockstep_max: f64,
    /// Largest |e_rt − e_ls| on any cycle, µm, with the time since the last disturbance.
    worst: (f64, f64),
}

fn compare(ls: &[hil_recorder::Record], rt: &[hil_recorder::Record]) -> Comparison {
    let by_seq: std::collections::HashMap<u64, &hil_recorder::Record> =
        ls.iter().map(|r| (r.seq, r)).collect();
    let mut c = Comparison {
        window: 0,
        settled: 0,
        settled_deviation: 0.0,
        lockstep_max: 0.0,
        worst: (0.0, 0.0),
    };
    let mut last_disturbed = f64::NEG_INFINITY;
    let mut last_seq = None;
    for r in rt {
        // A record the telemetry ring dropped is a cycle nobody can vouch for.
        if r.flags & (TELEMETRY_MISSED_SAMPLE | TELEMETRY_OVERRUN) != 0
            || last_seq.is_some_and(|s| r.seq != s + 1)
        {
            last_disturbed = r.t;
        }
        last_seq = Some(r.seq);
        if r.t < SKIP_S {
            continue;
        }
        let l = by_seq
            .get(&r.seq)
            .unwrap_or_else(|| panic!("lockstep has no cycle {}", r.seq));
        c.window += 1;
        c.lockstep_max = c.lockstep_max.max(l.e.abs());
        let d = (r.e - l.e).abs();
        if d > c.worst.0 {
            c.worst = (d, r.t - last_disturbed);
        }
        if r.t - last_disturbed > SETTLE_S {
            assert!(
                !d.is_nan(),
                "cycle {} kept its deadline but recorded no error",
                r.seq
            );
            c.settled += 1;
            c.settled_deviation = c.settled_deviation.max(d);
        }
    }
    c
}

/// The loop in real time keeps every deadline most of the time; where it did (and the
/// integrator has forgotten the last one it missed) it must track as lockstep does, cycle
/// for cycle, within 5 % of lockstep's largest error: any cycle further off follows a
/// disturbance that was counted. This VM's host pauses it for milliseconds now and then, and since Linux 6.12
/// ordinary tasks get up to 50 ms a second on the loop's core whatever the RT settings, so
/// a loaded machine costs deadlines: those cycles are counted and left out, not hidden. A
/// run with too few settled cycles to judge is run again, up to three times.
fn realtime_tracks_as_lockstep(rate_hz: f64, kp: f64) {
    if !may_use_fifo() {
        return hil_test_support::skip("SCHED_FIFO is not allowed here (run as root, as CI does)");
    }
    let _throttle = match hil_rt::setup::ThrottleOff::engage() {
        Ok(g) => g,
        Err(e) => return hil_test_support::skip(format!("cannot turn RT throttling off: {e}")),
    };
    let rig = rig(&format!("rt{}k", rate_hz as u64 / 1000));
    let dir = std::env::temp_dir().join(&rig);
    std::fs::create_dir_all(&dir).unwrap();
    let _sim = SimProcess::start(&rig, None);
    std::thread::sleep(Duration::from_millis(800));
    for freq in [10.0, 100.0] {
        let (ls, ls_recs) = daemon_once(&rig, &dir, &experiment("lockstep", freq, rate_hz, kp));
        let e_ls = ls["tracking"]["max_abs_error"].as_f64().unwrap();
        let mut attempts = Vec::new();
        let judged = loop {
            let (rt, rt_recs) = daemon_once(&rig, &dir, &experiment("realtime", freq, rate_hz, kp));
            let c = compare(&ls_recs, &rt_recs);
            println!(
                "{freq} Hz at {} kHz: lockstep max|e| {e_ls:.4} µm, realtime {:.4} µm; \
                 missed {} and overran {} of {} cycles; {} of {} window cycles settled, \
                 largest deviation there {:.5} µm; worst anywhere {:.4} µm {:.4} s after a \
                 disturbance; wake-up p99 {} ns",
                rate_hz / 1000.0,
                rt["tracking"]["max_abs_error"].as_f64().unwrap(),
                rt["missed_samples"],
                rt["overruns"],
                rt["cycles_planned"],
                c.settled,
                c.window,
                c.settled_deviation,
                c.worst.0,
                c.worst.1,
                rt["timing"]["wake_latency"]["p99"]
            );
            assert!(c.window > 0 && (c.lockstep_max - e_ls).abs() <= 1e-9 * e_ls.max(1.0));
            let missed = rt_recs
                .iter()
                .filter(|r| r.flags & TELEMETRY_MISSED_SAMPLE != 0)
                .count();
            assert_eq!(
                rt["missed_samples"].as_u64(),
                Some(missed as u64),
                "the summary counts every missed sample the recording flags"
            );
            // A tenth of the window is some 2 000 cycles spread over it, compared one by
            // one: enough to see a loop that tracks differently from its simulation.
            let enough = c.settled * 10 >= c.window;
            attempts.push((c.settled, c.window, rt["missed_samples"].clone()));
            if enough {
                break c;
            }
            assert!(
                attempts.len() < 3,
                "{freq} Hz: no realtime run of three kept its deadlines through a tenth of \
                 the window, so none can be judged ({attempts:?}: settled and window cycles, \
                 missed samples); the machine is loaded beyond what a rig tolerates"
            );
        };
        assert!(
            judged.settled_deviation <= 0.05 * e_ls,
            "{freq} Hz: where the realtime loop kept its deadlines it strayed {} µm from \
             lockstep, more than 5 % of lockstep's max|e| {e_ls} µm ({judged:?})",
            judged.settled_deviation
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn in_realtime_at_10_khz_the_loop_tracks_within_5_percent_of_lockstep() {
    // Integral action, feedforward and the nominal inverse: stable at 10 kHz, which this
    // 2-core VM holds with the I/O process and the recorder beside the loop.
    realtime_tracks_as_lockstep(10_000.0, 0.0);
}

#[test]
#[ignore = "needs a core for the loop and one for the I/O process that nothing else uses \
            (docs/lab-pc.md); on a 2-core VM ordinary work on those cores costs ~1 % of the \
            samples at 50 kHz and the kp = 3 loop, stable only above 46.5 kHz, falls apart; \
            hil-jitter bench reports it. Run with --ignored on such a PC"]
fn table_3_1_in_realtime_at_50_khz_tracks_within_5_percent_of_lockstep() {
    realtime_tracks_as_lockstep(50_000.0, 3.0);
}
