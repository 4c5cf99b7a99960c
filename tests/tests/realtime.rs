//! The loop in real time, run `realtime` by the daemon against the simulator, tracks as
//! well as the same experiment in lockstep: at 10 kHz here, and Table 3.1's PI (kp = 3,
//! ki = 50, g = 1, nominal inverse) at 50 kHz on a machine with cores to spare. This is what an HIL rig is for: the real-time loop
//! is as good as the simulation says.
//!
//! It needs what a lab PC gives the daemon: SCHED_FIFO, and RT throttling off for the
//! run (the loop spins through 20 µs periods), which this test turns off and restores.
use std::process::{Command, Stdio};
use std::time::Duration;

use hil_tests::*;

fn experiment(mode: &str, freq: f64, rate_hz: f64, kp: f64) -> String {
    let duration = 1.2f64.max(3.0 / freq) + 2.0 / freq;
    PiFfSine::new(
        &format!("rt-vs-lockstep-{freq}hz-{mode}"),
        mode,
        rate_hz,
        duration,
    )
    .kp(kp)
    .frequency(freq)
    .set("on_missed_sample = \"hold\"\npeer_lost_after = 5000")
    .evaluate("last_periods = 2.0")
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

fn daemon_once(rig: &str, dir: &std::path::Path, text: &str) -> serde_json::Value {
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
    serde_json::from_str(stdout.trim()).unwrap_or_else(|e| {
        panic!(
            "no summary ({e}): {}\n{stdout}",
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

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
        let ls = daemon_once(&rig, &dir, &experiment("lockstep", freq, rate_hz, kp));
        assert_eq!(ls["end"]["reason"], "completed", "{ls}");
        let e_ls = ls["tracking"]["max_abs_error"].as_f64().unwrap();
        // This VM's host pauses it for milliseconds now and then, and the plant moves on
        // meanwhile, as a real stage would: a run with a pause inside the evaluation window
        // (or just before it) is reported and run again, up to three times. A loop that
        // kept every deadline there must track as lockstep does.
        let mut attempts = Vec::new();
        let clean = loop {
            let rt = daemon_once(&rig, &dir, &experiment("realtime", freq, rate_hz, kp));
            assert_eq!(rt["end"]["reason"], "completed", "{rt}");
            let e_rt = rt["tracking"]["max_abs_error"].as_f64().unwrap();
            let from = rt["tracking"]["window_start_s"].as_f64().unwrap() - 0.2;
            let run_dir = rt["output_dir"]
                .as_str()
                .map(std::path::PathBuf::from)
                .unwrap_or_else(|| newest_run(&dir.join("runs")));
            let recs = hil_recorder::read_npy(&run_dir.join(hil_recorder::NPY_FILE)).unwrap();
            let disturbed = recs
                .iter()
                .filter(|r| r.t >= from && r.flags & 3 != 0)
                .count();
            println!(
                "{freq} Hz at {} kHz: lockstep max|e| {e_ls:.4} µm, realtime {e_rt:.4} µm \
                 (ratio {:.3}); realtime missed {} and overran {} of {} cycles ({disturbed} \
                 in or just before the window), wake-up p99 {} ns",
                rate_hz / 1000.0,
                e_rt / e_ls,
                rt["missed_samples"],
                rt["overruns"],
                rt["cycles_planned"],
                rt["timing"]["wake_latency"]["p99"]
            );
            attempts.push((e_rt, disturbed));
            let within = ((e_rt / e_ls) - 1.0).abs() <= 0.05;
            // A loop that kept every deadline through the window must track as lockstep
            // does: that is a failure at once. A disturbed window may cost tracking; it
            // is run again.
            assert!(
                within || disturbed > 0,
                "{freq} Hz: realtime max|e| {e_rt} µm kept every deadline and is not within \
                 5 % of lockstep's {e_ls} µm"
            );
            if within {
                break Some(e_rt);
            }
            if attempts.len() == 3 {
                break None;
            }
        };
        assert!(
            clean.is_some(),
            "{freq} Hz: no realtime run of three tracked within 5 % of lockstep's {e_ls} µm, \
             each with deadlines missed in or just before the evaluation window \
             ({attempts:?}: max|e| and disturbed cycles)"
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
