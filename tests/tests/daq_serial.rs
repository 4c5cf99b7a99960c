//! The serial DAQ chain end to end: daemon ↔ `hil daq` ↔ pseudo-terminal ↔
//! `hil daq-emulator` ↔ Nano-OP65, against the same experiment on plant-sim; faults on the
//! line; the daemon killed under a live output. Every wait has a limit (no hang), and no
//! assertion is about wall-clock time: times are measured and printed.
use std::time::{Duration, Instant};

use hil_daemon::cycle::EndReason;
use hil_daemon::experiment::Experiment;
use hil_tests::*;
use shm_schema::STATUS_DEVICE_FAULT;

/// The same stage for both sides: the Nano-OP65 with perturbed weights, sensor noise on
/// (seeded), so the comparison also covers the noise draws.
const PLANT: &str = r#"
[plant]
kind = "nano-op65"
weight_perturbation = 0.15
convention = "full-width"
noise_std = 0.002
seed = 7
"#;

/// plant-sim with that stage and the driver's clamp range (±10 V).
fn sim_config(rig: &str) -> String {
    format!("rig = \"{rig}\"\n{PLANT}\n[io]\nsafe_output = 0.0\noutput_min = -10.0\noutput_max = 10.0\n")
}

/// The wire carries integer µV: the sensor's LSB is 1 µV × 10 µm/V = 1e-5 µm, the
/// output's 1 µV. Allow 100 sensor LSBs for their effect through the closed loop.
const QUANTISATION_TOL_UM: f64 = 100.0 * 1e-5;

/// PI (integral only, stable at 1 kHz) + feedforward + nominal inverse on a 10 Hz sine.
fn experiment(mode: &str, duration: f64, extra: &str) -> String {
    PiFfSine::new(&format!("daq-serial-{mode}"), mode, 1000.0, duration)
        .kp(0.0)
        .output_range(-10.0, 10.0)
        .safe_output(0.0)
        .set(format!("seed = 7\n{extra}"))
        .evaluate("last_periods = 5.0")
        .text()
}

#[test]
fn lockstep_through_the_serial_chain_matches_plant_sim_within_quantisation() {
    let _one = one_chain_at_a_time();
    let rig = rig("daq-lock");
    let _chain = DaqChain::start(
        &rig,
        Some(PLANT),
        "",
        |dev| daq_config(&rig, dev, 500_000, 1000),
        false,
    );
    let text = experiment("lockstep", 10.0, "lockstep_timeout_ms = 2000.0");
    let exp = Experiment::parse(&text, "test").unwrap();
    let t0 = Instant::now();
    let (a, rec_a) = run_over_iceoryx2(&rig, &exp);
    let took = t0.elapsed();
    let (b, rec_b) = run_in_process(&sim_config(&rig), &exp);
    assert_eq!(a.end, EndReason::Completed, "{:?}", a.end);
    assert_eq!(b.end, EndReason::Completed);
    assert_eq!(a.missed_samples, 0);
    assert!(a.io_source.starts_with("serial:"), "{}", a.io_source);
    assert_eq!(rec_a.records.len(), rec_b.records.len());
    let (mut dy, mut du) = (0.0f64, 0.0f64);
    for (x, y) in rec_a.records.iter().zip(&rec_b.records) {
        dy = dy.max((x.y - y.y).abs());
        du = du.max((x.u - y.u).abs());
    }
    let drms = (a.metrics.rms_error - b.metrics.rms_error).abs();
    let dmax = (a.metrics.max_abs_error - b.metrics.max_abs_error).abs();
    println!(
        "{} cycles over serial in {took:?}: max|Δy| {dy:.2e} µm, max|Δu| {du:.2e} V, \
         rms e {:.6} vs {:.6} µm (Δ {drms:.2e}), max|e| {:.6} vs {:.6} µm (Δ {dmax:.2e})",
        rec_a.records.len(),
        a.metrics.rms_error,
        b.metrics.rms_error,
        a.metrics.max_abs_error,
        b.metrics.max_abs_error
    );
    assert!(dy <= QUANTISATION_TOL_UM, "max|Δy| = {dy}");
    assert!(drms <= QUANTISATION_TOL_UM && dmax <= QUANTISATION_TOL_UM);
    // Not identical bit for bit: the wire's quantisation is really there.
    assert!(dy > 0.0);
    // And the loop tracks (a broken chain could agree on a diverged loop): integral
    // action only, at 1 kHz, leaves about 2 µm on a 10 Hz sine.
    assert!(a.metrics.max_abs_error < 2.5, "{:?}", a.metrics);
}

struct Faulted {
    out: hil_daemon::cycle::RunOutcome,
    log: String,
    driver: String,
}

/// A lockstep run of 600 cycles through a chain whose emulator injects `inject`; misses
/// fall back to the safe output.
fn run_faulted(tag: &str, inject: &str, budget_us: u64, peer_lost_after: u32) -> Faulted {
    let rig = rig(tag);
    // Lockstep has no time base: the board's own watchdog (50 ms) would fire whenever the
    // machine is slow, so it is off here and tested in realtime below.
    let mut chain = DaqChain::start(
        &rig,
        Some(PLANT),
        inject,
        |dev| {
            daq_config(&rig, dev, budget_us, 1000)
                .replace("board_watchdog_ms = 50", "board_watchdog_ms = 0")
        },
        false,
    );
    let text = experiment(
        "lockstep",
        0.6,
        &format!(
            "lockstep_timeout_ms = 3000.0\non_missed_sample = \"safe\"\npeer_lost_after = {peer_lost_after}"
        ),
    );
    let exp = Experiment::parse(&text, "test").unwrap();
    let (out, _) = run_over_iceoryx2(&rig, &exp);
    std::thread::sleep(Duration::from_millis(200));
    let log = chain.emulator_log();
    assert!(chain.driver_alive(), "the driver survives every line fault");
    let driver = chain.stop_driver();
    println!(
        "{inject}: end {:?}, {} missed, status seen 0x{:x}\ndriver: {driver}\nemulator log:\n{log}",
        out.end, out.missed_samples, out.io_status_seen
    );
    Faulted { out, log, driver }
}

/// A safe output applied between two live stretches: the fault's own safe state.
fn safe_in_the_middle(log: &str) -> bool {
    let t = emulator_transitions(log);
    t.windows(3).any(|w| !w[0].1 && w[1].1 && !w[2].1)
}

// The emulator's replies: 1 = CONFIGURE at open, 2 = SAFE at start, 3 = CONFIGURE at
// BEGIN, 4 = SAFE, 5 = first sample; from 6 on the loop alternates sample (even) and
// apply (odd).

/// One bad reply at the 102nd: one fault the driver counts as `counter`, one missed
/// sample, the outputs safe in the middle of the run, and the run goes on to its end.
fn one_bad_reply(name: &str, fault: &str, counter: &str) {
    let _one = one_chain_at_a_time();
    let f = run_faulted(name, fault, 200_000, 1000);
    assert_eq!(f.out.end, EndReason::Completed);
    assert_eq!(f.out.missed_samples, 1);
    assert_ne!(f.out.io_status_seen & STATUS_DEVICE_FAULT, 0);
    assert!(safe_in_the_middle(&f.log), "{}", f.log);
    assert!(f.driver.contains(&format!("{counter}: 1")), "{}", f.driver);
}

#[test]
fn a_corrupted_reply_is_a_counted_fault_a_missed_sample_and_a_safe_output() {
    one_bad_reply("daq-corrupt", "corrupt@102", "bad_frames");
}

#[test]
fn a_truncated_reply_is_a_counted_fault_and_a_safe_output() {
    one_bad_reply("daq-trunc", "truncate@102", "timeouts");
}

#[test]
fn a_duplicated_reply_is_counted_and_costs_no_sample() {
    let _one = one_chain_at_a_time();
    let f = run_faulted("daq-dup", "duplicate@102", 200_000, 1000);
    assert_eq!(f.out.end, EndReason::Completed);
    assert_eq!(f.out.missed_samples, 0);
    assert!(f.driver.contains("stale: 1"), "{}", f.driver);
    assert!(f.driver.contains("faults: 1,"), "{}", f.driver);
}

#[test]
fn a_stalled_board_costs_samples_goes_safe_and_the_loop_recovers() {
    let _one = one_chain_at_a_time();
    let f = run_faulted("daq-stall", "stall@102:1500", 200_000, 1000);
    assert_eq!(f.out.end, EndReason::Completed);
    assert!(f.out.missed_samples >= 2, "{}", f.out.missed_samples);
    assert_ne!(f.out.io_status_seen & STATUS_DEVICE_FAULT, 0);
    assert!(safe_in_the_middle(&f.log), "{}", f.log);
}

#[test]
fn a_vanished_port_ends_the_run_safe_and_the_next_start_is_refused_at_once() {
    let _one = one_chain_at_a_time();
    let rig = rig("daq-vanish");
    let mut chain = DaqChain::start(
        &rig,
        Some(PLANT),
        "vanish@102",
        |dev| daq_config(&rig, dev, 200_000, 1000),
        false,
    );
    let text = experiment(
        "lockstep",
        0.6,
        "lockstep_timeout_ms = 3000.0\non_missed_sample = \"safe\"\npeer_lost_after = 5",
    );
    let exp = Experiment::parse(&text, "test").unwrap();
    let (out, _) = run_over_iceoryx2(&rig, &exp);
    assert!(matches!(out.end, EndReason::PeerLost(_)), "{:?}", out.end);
    assert_eq!(
        out.cycles_to_safe,
        Some(0),
        "safe in the very cycle of the first miss"
    );
    assert_ne!(out.io_status_seen & STATUS_DEVICE_FAULT, 0);
    // The board is gone: the next experiment is refused with a fault, not left hanging.
    let mut prep = exp.prepare().unwrap();
    let ep = hil_exchange::Endpoint::new(&rig, "test-daemon-2").unwrap();
    let mut link = hil_exchange::DaemonLink::open_daemon(&ep).unwrap();
    let again = run_with(&mut link, &mut prep, &mut hil_daemon::cycle::NoObserver);
    assert!(
        matches!(again.end, EndReason::IoFault(_)),
        "{:?}",
        again.end
    );
    assert!(chain.driver_alive());
    let driver = chain.stop_driver();
    println!(
        "vanish: {:?} then {:?}\ndriver: {driver}",
        out.end, again.end
    );
    assert!(driver.contains("device_errors: 1"), "{driver}");
}

fn us(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN) / 1000.0
}

/// Realtime 1 kHz for 10 s, once against plant-sim and once through the serial chain,
/// each with the real daemon (SCHED_FIFO where privileged). Prints both exchange
/// latency distributions and the extra latency of the serial hop; compares tracking
/// where neither run lost a sample (a missed sample changes the trajectory).
#[test]
fn realtime_1khz_for_10s_through_the_serial_chain_tracks_like_plant_sim() {
    let _one = one_chain_at_a_time();
    let fifo = may_use_fifo();
    let prio: &[&str] = if fifo { &["--priority", "70"] } else { &[] };
    let text = experiment(
        "realtime",
        10.0,
        "peer_lost_after = 1000\nreply_timeout_fraction = 0.8",
    );
    // Each run's summary, and its manifest, read before the daemon's results go.
    let run = |rig: &str, tag: &str| {
        let mut daemon = DaemonOnce::start(rig, tag, &text, fifo);
        let (code, s, err) = daemon.wait_keeping(Duration::from_secs(120));
        assert_eq!(code, 0, "{tag}: {s}\n{err}");
        assert_eq!(s["end"]["reason"], "completed", "{tag}: {s}");
        let dir = std::path::PathBuf::from(s["output_dir"].as_str().unwrap());
        let manifest: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap())
                .unwrap();
        (s, manifest)
    };
    let rig_sim = rig("rt-sim");
    let sim = SimProcess::start_with(&rig_sim, &sim_config(&rig_sim), prio);
    std::thread::sleep(Duration::from_millis(500));
    let (a, manifest_a) = run(&rig_sim, "sim");
    drop(sim);
    let rig_daq = rig("rt-daq");
    let mut chain = DaqChain::start(
        &rig_daq,
        Some(PLANT),
        "",
        |dev| daq_config(&rig_daq, dev, 700, 100),
        // Driver and emulator at SCHED_OTHER: the pty's data is moved by a kernel worker
        // that is itself SCHED_OTHER, and two SCHED_FIFO processes on its core starve it
        // (bare pty round trip measured on core 0: p50 323 µs with both ends at FIFO 70,
        // 41 µs with both at SCHED_OTHER). A real USB-CDC board goes the same way.
        false,
    );
    std::thread::sleep(Duration::from_millis(500));
    let (b, manifest_b) = run(&rig_daq, "daq");
    let driver = chain.stop_driver();
    println!("driver: {driver}");
    // A run can come back without tracking figures (null: "not measured"), as the serial
    // run did on a loaded machine; the comparison below allows for lost samples, so the
    // printout must too.
    let um = |v: &serde_json::Value| {
        v.as_f64()
            .map_or("not measured".into(), |v| format!("{v:.6} µm"))
    };
    let row = |name: &str, s: &serde_json::Value| {
        let x = &s["timing"]["exchange"];
        println!(
            "{name:<10} exchange p50 {:>8.1} µs  p99 {:>8.1} µs  max {:>8.1} µs | missed {} overruns {} | rms e {}  max|e| {}",
            us(&x["p50"]), us(&x["p99"]), us(&x["max"]),
            s["missed_samples"], s["overruns"],
            um(&s["tracking"]["rms_error"]),
            um(&s["tracking"]["max_abs_error"])
        );
    };
    row("plant-sim", &a);
    row("serial", &b);
    let (xa, xb) = (&a["timing"]["exchange"], &b["timing"]["exchange"]);
    println!(
        "serial hop adds: p50 {:+.1} µs, p99 {:+.1} µs, max {:+.1} µs",
        us(&xb["p50"]) - us(&xa["p50"]),
        us(&xb["p99"]) - us(&xa["p99"]),
        us(&xb["max"]) - us(&xa["max"])
    );
    assert_eq!(
        b["io_source"].as_str().unwrap_or("").split(':').next(),
        Some("serial")
    );
    // Each run's manifest keeps what its I/O process announced at BEGIN: the DAQ's
    // channels with their scaling and calibration, the simulator's plant.
    let daq = &manifest_b["io_config"];
    assert!(
        daq["source"].as_str().unwrap().starts_with("hil-daq"),
        "{daq}"
    );
    assert!(
        daq["origin"].as_str().unwrap().ends_with("daq.toml"),
        "{daq}"
    );
    let set = &daq["settings"];
    assert_eq!(set["input"][0]["um_per_volt"], 10.0, "{daq}");
    assert_eq!(set["input"][0]["name"], "stage_y", "{daq}");
    assert_eq!(set["output"][0]["volts_per_unit"], 1.0, "{daq}");
    assert_eq!(set["output"][0]["max"], 10.0, "{daq}");
    let sim = &manifest_a["io_config"];
    assert!(
        sim["source"].as_str().unwrap().starts_with("hil-plant-sim"),
        "{sim}"
    );
    assert!(sim["settings"]["plant"].is_object(), "{sim}");
    let clean = |s: &serde_json::Value| s["missed_samples"] == 0 && s["overruns"] == 0;
    if clean(&a) && clean(&b) {
        for key in ["rms_error", "max_abs_error"] {
            let (p, q) = (
                a["tracking"][key].as_f64().unwrap(),
                b["tracking"][key].as_f64().unwrap(),
            );
            assert!(
                (p - q).abs() <= QUANTISATION_TOL_UM,
                "{key}: plant-sim {p}, serial {q}"
            );
        }
        println!("tracking equal within {QUANTISATION_TOL_UM} µm");
    } else {
        // A missed sample changes the trajectory, so equality is not expected; the
        // lockstep test above is the exact comparison. On a loaded machine the pty's
        // tail is the kernel's tty flip-buffer worker (SCHED_OTHER) waiting for a CPU.
        println!("tracking not compared sample for sample: a run lost samples or deadlines");
    }
}

/// The daemon killed with SIGKILL under live outputs: the driver's watchdog (50 periods
/// = 50 ms here) drives them safe; a restarted daemon runs again through the same
/// driver process.
#[test]
fn daemon_killed_under_live_outputs_goes_safe_and_a_restarted_daemon_resumes() {
    let _one = one_chain_at_a_time();
    let fifo = may_use_fifo();
    let rig = rig("daq-kill");
    let mut chain = DaqChain::start(
        &rig,
        Some(PLANT),
        "",
        // 50 periods: on a loaded 2-core machine 10 ms gaps in a SCHED_FIFO daemon happen,
        // and a tripped watchdog latches until the next experiment. The board's own
        // watchdog is set longer so the driver's is the one measured.
        |dev| {
            daq_config(&rig, dev, 700, 50)
                .replace("board_watchdog_ms = 50", "board_watchdog_ms = 200")
        },
        fifo,
    );
    let long = experiment(
        "realtime",
        30.0,
        "peer_lost_after = 1000\nreply_timeout_fraction = 0.8",
    );
    let mut daemon = DaemonOnce::start(&rig, "first", &long, fifo);
    let until = Instant::now() + Duration::from_secs(30);
    while !chain.emulator_log().contains("state=live") {
        if Instant::now() > until {
            let (code, s, err) = daemon.wait(Duration::from_secs(1));
            panic!(
                "the loop never started: {}\ndaemon {code}: {s}\n{err}\ndriver: {}",
                chain.emulator_log(),
                chain.stop_driver()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(1000));
    // Kill while the outputs are live (on a loaded machine missed samples make the board
    // go safe and live again; killing in a safe stretch would measure nothing).
    let until = Instant::now() + Duration::from_secs(10);
    while emulator_transitions(&chain.emulator_log())
        .last()
        .is_none_or(|&(_, safe)| safe)
    {
        assert!(
            Instant::now() < until,
            "never live for long: {}",
            chain.emulator_log()
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    let t_kill = hil_rt::monotonic_ns();
    daemon.kill9();
    let until = Instant::now() + Duration::from_secs(10);
    let t_safe = loop {
        let after: Vec<_> = emulator_transitions(&chain.emulator_log())
            .into_iter()
            .filter(|&(t, safe)| safe && t > t_kill)
            .collect();
        if let Some(&(t, _)) = after.first() {
            break t;
        }
        assert!(
            Instant::now() < until,
            "outputs never went safe: {}",
            chain.emulator_log()
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    println!(
        "SIGKILL → safe output on the board: {:.2} ms (watchdog configured at 50 periods = 50 ms)",
        (t_safe - t_kill) as f64 * 1e-6
    );
    let last_live_before = emulator_transitions(&chain.emulator_log())
        .into_iter()
        .filter(|&(t, safe)| !safe && t > t_kill && t < t_safe)
        .count();
    assert_eq!(last_live_before, 0);
    assert!(chain.driver_alive(), "the driver outlives the daemon");

    let short = experiment(
        "realtime",
        2.0,
        "peer_lost_after = 1000\nreply_timeout_fraction = 0.8",
    );
    let (code, s, err) =
        DaemonOnce::start(&rig, "second", &short, fifo).wait(Duration::from_secs(60));
    assert_eq!(code, 0, "{s}\n{err}");
    assert_eq!(s["end"]["reason"], "completed", "{s}");
    assert!(
        emulator_transitions(&chain.emulator_log())
            .iter()
            .any(|&(t, safe)| !safe && t > t_safe),
        "live again after the restart"
    );
    assert!(chain.driver_alive());
    let driver = chain.stop_driver();
    println!(
        "second run: {} cycles, {} missed\ndriver: {driver}",
        s["cycles_done"], s["missed_samples"]
    );
    // At least the kill's; a loaded machine may add one of its own in the second run.
    let trips: u64 = driver
        .split("watchdog_trips: ")
        .nth(1)
        .and_then(|r| r.split(',').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(trips >= 1, "{driver}");
}

/// Starts a long realtime run through `chain` and waits until the board's outputs are live.
fn live_run(chain: &DaqChain, rig: &str, fifo: bool) -> DaemonOnce {
    let long = experiment(
        "realtime",
        30.0,
        "peer_lost_after = 1000\nreply_timeout_fraction = 0.8",
    );
    let daemon = DaemonOnce::start(rig, "live", &long, fifo);
    let until = Instant::now() + Duration::from_secs(30);
    while !chain.emulator_log().contains("state=live") {
        if Instant::now() > until {
            let (code, s, err) = daemon.wait(Duration::from_secs(1));
            panic!(
                "never live: {}\ndaemon {code}: {s}\n{err}",
                chain.emulator_log()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(500));
    daemon
}

/// Waits (at most 10 s) for the board's first safe transition after `t0`; returns it.
fn safe_after(chain: &DaqChain, t0: u64) -> u64 {
    let until = Instant::now() + Duration::from_secs(10);
    loop {
        if let Some(&(t, _)) = emulator_transitions(&chain.emulator_log())
            .iter()
            .find(|&&(t, safe)| safe && t > t0)
        {
            return t;
        }
        assert!(
            Instant::now() < until,
            "never safe: {}",
            chain.emulator_log()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn sigterm_to_the_driver_under_live_outputs_leaves_them_safe() {
    let _one = one_chain_at_a_time();
    let fifo = may_use_fifo();
    let rig = rig("daq-term");
    let mut chain = DaqChain::start(
        &rig,
        Some(PLANT),
        "",
        |dev| daq_config(&rig, dev, 700, 100),
        fifo,
    );
    let _daemon = live_run(&chain, &rig, fifo);
    let t0 = hil_rt::monotonic_ns();
    let driver = chain.stop_driver();
    let t = safe_after(&chain, t0);
    println!("SIGTERM → safe: {:.2} ms\n{driver}", (t - t0) as f64 * 1e-6);
    assert!(driver.contains("stopped by SIGTERM"), "{driver}");
    assert!(driver.trim_end().ends_with("outputs safe"), "{driver}");
}

#[test]
fn a_driver_killed_under_live_outputs_is_covered_by_the_board_watchdog() {
    let _one = one_chain_at_a_time();
    let fifo = may_use_fifo();
    let rig = rig("daq-kill9");
    let mut chain = DaqChain::start(
        &rig,
        Some(PLANT),
        "",
        |dev| daq_config(&rig, dev, 700, 100),
        fifo,
    );
    let _daemon = live_run(&chain, &rig, fifo);
    let t0 = hil_rt::monotonic_ns();
    chain.kill_driver9();
    let t = safe_after(&chain, t0);
    let log = chain.emulator_log();
    println!(
        "SIGKILL of hil-daq → safe by the board's watchdog (50 ms configured): {:.2} ms",
        (t - t0) as f64 * 1e-6
    );
    let line = log
        .lines()
        .find(|l| l.starts_with(&format!("t_ns={t} ")))
        .unwrap();
    assert!(line.contains("why=Watchdog"), "{log}");
}
