//! Faults across processes: the simulator killed with SIGKILL in the middle of a run.
use std::time::{Duration, Instant};

use hil_tests::*;

/// A loop that is stable at `rate`: kp = 3 needs more than ~46.5 kHz, so slow realtime
/// runs use integral action and feedforward only.
fn experiment(mode: &str, rate: f64, fallback: &str, timeout_line: &str) -> String {
    let kp = if rate >= 50_000.0 { 3.0 } else { 0.0 };
    PiFfSine::new(&format!("kill-peer-{mode}"), mode, rate, 30.0)
        .kp(kp)
        .safe_output(0.5)
        .set(format!(
            "on_missed_sample = \"{fallback}\"\npeer_lost_after = 5\n{timeout_line}"
        ))
        .text()
}

/// Starts `hil daemon --once`, kills the simulator after `after`, and returns the
/// daemon's exit status and JSON summary.
fn kill_peer_during(
    mode: &str,
    rate: f64,
    fallback: &str,
    timeout_line: &str,
) -> (i32, serde_json::Value, Duration) {
    let rig = rig(&format!("kill-{mode}-{fallback}"));
    let mut sim = SimProcess::start(&rig, None);
    let dir = std::env::temp_dir().join(&rig);
    std::fs::create_dir_all(&dir).unwrap();
    let exp_path = dir.join("exp.toml");
    std::fs::write(&exp_path, experiment(mode, rate, fallback, timeout_line)).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let mut args = vec!["daemon", "--rig", &rig];
    if !hil_rt::probe(&hil_rt::RtRequest {
        priority: Some(80),
        lock_memory: true,
        ..Default::default()
    })
    .is_empty()
    {
        println!("daemon without real-time: not privileged");
        args.push("--no-rt");
    }
    let daemon = daemon_once(&args[1..], &dir, &exp_path).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let killed_at = Instant::now();
    sim.kill9();
    let out = daemon.wait_with_output().unwrap();
    let took = killed_at.elapsed();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("daemon stderr:\n{stderr}");
    let summary: serde_json::Value = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("summary JSON: {e}\n{stdout}\n{stderr}"));
    let _ = std::fs::remove_dir_all(&dir);
    (out.status.code().unwrap_or(-1), summary, took)
}

#[test]
fn killed_simulator_in_lockstep_ends_the_run_safe_within_one_cycle() {
    let (code, s, took) =
        kill_peer_during("lockstep", 100_000.0, "safe", "lockstep_timeout_ms = 50.0");
    assert_eq!(code, 2, "a lost peer is a fault: {s}");
    assert_eq!(s["end"]["reason"], "peer-lost", "{s}");
    assert!(s["fault"].as_bool().unwrap());
    // Lockstep never falls back: the first unanswered request ends the run, lost.
    assert_eq!(s["missed_samples"].as_u64().unwrap(), 1, "{s}");
    // Safe output applied in the very cycle that missed its sample.
    assert_eq!(s["cycles_to_safe"], 0, "{s}");
    assert!(s["cycles_done"].as_u64().unwrap() < s["cycles_planned"].as_u64().unwrap());
    println!(
        "lockstep: daemon ended {took:?} after SIGKILL: {}",
        s["end"]
    );
    assert!(took < Duration::from_secs(20), "no hang");
}

#[test]
fn killed_simulator_in_realtime_with_hold_goes_safe_when_the_peer_is_declared_lost() {
    // 200 Hz with 90 % of the period to answer: on this shared 2-core machine a
    // simulator without real-time priority can be descheduled for milliseconds, and the
    // test is about the kill, not about that.
    let (code, s, took) =
        kill_peer_during("realtime", 200.0, "hold", "reply_timeout_fraction = 0.9");
    assert_eq!(code, 2, "{s}");
    assert_eq!(s["end"]["reason"], "peer-lost", "{s}");
    // The run was serving until the kill: it ends on one outage of exactly
    // peer_lost_after misses, the run's last cycles, after a stretch that was answered
    // (how long a stretch depends on how soon a loaded machine started the run within
    // the 1.5 s before the kill).
    let done = s["cycles_done"].as_u64().unwrap();
    assert!(s["missed_samples"].as_u64().unwrap() >= 5, "{s}");
    let detail = s["end"]["detail"].as_str().unwrap();
    assert!(
        detail.contains(&format!("(from cycle {})", done - 5)),
        "{detail}"
    );
    assert!(done > 20, "{s}");
    // Hold for the first four misses, safe at the fifth.
    assert_eq!(s["cycles_to_safe"], 4, "{s}");
    println!(
        "realtime: daemon ended {took:?} after SIGKILL: {}",
        s["end"]
    );
    assert!(took < Duration::from_secs(20), "no hang");
}
