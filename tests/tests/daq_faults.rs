//! Line faults of the serial DAQ chain across processes: a board that stalls while the
//! rig is idle, a line that stays stalled (SIGTERM, giving up), and missed samples under
//! `on_missed_sample = "hold"`. The daemon's idle heartbeat is sent by the test itself,
//! faster than the daemon's default, so that what took minutes on a lab PC (a line
//! filled by unread replies) happens within seconds. Every wait has a limit that only
//! catches a hang; no assertion is about wall-clock time.
use std::process::Child;
use std::time::{Duration, Instant};

use hil_daemon::cycle::{EndReason, Recorder, RunOutcome};
use hil_daemon::experiment::Experiment;
use hil_exchange::{DaemonLink, DaemonPort, Endpoint};
use hil_tests::fault_matrix::{self, Row};
use hil_tests::*;
use shm_schema::{Downlink, Header, DOWNLINK_SAFE};

const PLANT: &str = r#"
[plant]
kind = "nano-op65"
weight_perturbation = 0.15
convention = "full-width"
"#;

fn experiment(extra: &str) -> Experiment {
    let text = PiFfSine::new("daq-faults", "lockstep", 1000.0, 0.6)
        .kp(0.0)
        .output_range(-10.0, 10.0)
        .safe_output(0.0)
        .set(format!("seed = 7\nlockstep_timeout_ms = 3000.0\n{extra}"))
        .text();
    Experiment::parse(&text, "test").unwrap()
}

/// The chain's driver configuration: a 200 ms reply budget, no board watchdog (lockstep
/// has no time base), and `dead_ms` as the give-up time.
fn chain(rig: &str, inject: &str, dead_ms: u64) -> DaqChain {
    DaqChain::start(
        rig,
        Some(PLANT),
        inject,
        |dev| {
            daq_config(rig, dev, 200_000, 1000)
                .replace("board_watchdog_ms = 50", "board_watchdog_ms = 0")
                .replace(
                    "device_dead_after_ms = 10000",
                    &format!("device_dead_after_ms = {dead_ms}"),
                )
        },
        false,
    )
}

/// Sends `n` idle heartbeats (SAFE frames) one every `every`, reading whatever comes
/// back, and stops early when `until_exit` is given and that process has ended.
fn heartbeats(
    link: &mut DaemonLink,
    n: u64,
    every: Duration,
    mut until_exit: Option<&mut Child>,
) -> u64 {
    let mut sent = 0;
    for seq in 1..=n {
        let now = hil_rt::monotonic_ns();
        link.send(&Downlink::new(
            DOWNLINK_SAFE,
            Header::new(seq, now, now),
            &[0.0],
        ))
        .unwrap();
        sent += 1;
        while let Ok(Some(_)) = link.try_recv() {}
        if let Some(c) = until_exit.as_deref_mut() {
            if c.try_wait().unwrap().is_some() {
                break;
            }
        }
        std::thread::sleep(every);
    }
    sent
}

/// Reads answers until none has come for `quiet` (at most 20 s): the driver has worked
/// through the heartbeats and the next experiment starts on an empty link.
fn settle(link: &mut DaemonLink, quiet: Duration) {
    let until = Instant::now() + Duration::from_secs(20);
    let mut last = Instant::now();
    while last.elapsed() < quiet && Instant::now() < until {
        if let Ok(Some(_)) = link.try_recv() {
            last = Instant::now();
        } else {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

fn run_on(link: &mut DaemonLink, exp: &Experiment) -> (RunOutcome, Recorder) {
    let mut rec = Recorder::with_capacity(exp.cycles as usize);
    let mut prep = exp.prepare().unwrap();
    let out = run_with(link, &mut prep, &mut rec);
    (out, rec)
}

/// Waits (at most `limit`) for `child` to end; None if it did not.
fn wait_exit(child: &mut Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let until = Instant::now() + limit;
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return Some(s);
        }
        if Instant::now() > until {
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

// The emulator's replies: 1 = CONFIGURE at open, 2 = SAFE at start, 3 = the first
// heartbeat's SAFE.

#[test]
fn a_stall_while_idle_under_heartbeats_is_resynchronised_and_the_next_run_completes() {
    let _one = one_chain_at_a_time();
    let rig = rig("stall-idle");
    let mut chain = chain(&rig, "stall@3:1500", 10_000);
    std::thread::sleep(Duration::from_millis(300));
    let ep = Endpoint::new(&rig, "test-daemon").unwrap();
    let mut link = DaemonLink::open_daemon(&ep).unwrap();
    // Thousands of heartbeats after the stall: a driver that stopped reading replies
    // after the fault fills the line and blocks.
    let sent = heartbeats(&mut link, 6000, Duration::from_millis(1), None);
    settle(&mut link, Duration::from_millis(500));
    let exp = experiment("on_missed_sample = \"safe\"\npeer_lost_after = 50");
    let (out, rec) = run_on(&mut link, &exp);
    let driver_alive = chain.driver_alive();
    let driver = chain.stop_driver();
    println!(
        "{sent} heartbeats, then {:?}: {} cycles, {} missed\ndriver: {driver}",
        out.end, out.cycles_done, out.missed_samples
    );
    assert!(driver_alive, "the driver survived the stall: {driver}");
    assert_eq!(out.end, EndReason::Completed, "{driver}");
    assert_eq!(out.missed_samples, 0);
    assert_eq!(rec.records.len() as u64, out.cycles_done);
    assert!(
        driver.contains("fault: no reply from the card within 200000 µs"),
        "the stall is logged when it happens: {driver}"
    );
    fault_matrix::record(
        "a_stall_while_idle_under_heartbeats_is_resynchronised_and_the_next_run_completes",
        &[Row {
            fault: "serial board stalls 1.5 s while the rig is idle (heartbeats at 1 kHz)".into(),
            injected: "hil-daq-emulator --inject stall@3:1500".into(),
            outcome: format!(
                "fault logged; line resynchronised; next run completed, {} missed samples",
                out.missed_samples
            ),
            time_to_safe_ms: None,
            records_lost: Some(out.cycles_done - rec.records.len() as u64),
        }],
    );
}

#[test]
fn sigterm_ends_a_driver_whose_line_is_stalled() {
    let _one = one_chain_at_a_time();
    let rig = rig("stall-term");
    // Stalled for longer than the test; the driver never gives up by itself here.
    let mut chain = chain(&rig, "stall@3:600000", 0);
    std::thread::sleep(Duration::from_millis(300));
    let ep = Endpoint::new(&rig, "test-daemon").unwrap();
    let mut link = DaemonLink::open_daemon(&ep).unwrap();
    let sent = heartbeats(&mut link, 6000, Duration::from_millis(1), None);
    let mut driver = chain.driver.take().expect("driver running");
    assert!(
        driver.try_wait().unwrap().is_none(),
        "the driver is still serving"
    );
    // SAFETY: kill(2) of our own child.
    unsafe { libc::kill(driver.id() as i32, libc::SIGTERM) };
    // Only a hang fails this: every wait of the driver has a budget (here 200 ms).
    let status = wait_exit(&mut driver, Duration::from_secs(30));
    if status.is_none() {
        let _ = driver.kill();
    }
    let _ = driver.wait();
    let log = std::fs::read_to_string(&chain.driver_log).unwrap_or_default();
    println!("{sent} heartbeats; driver: {status:?}\n{log}");
    let status = status.expect("hil-daq ignored SIGTERM on a stalled line");
    assert!(log.contains("stopped by SIGTERM"), "{log}");
    assert!(
        log.contains("NOT confirmed safe"),
        "the stalled board cannot confirm: {log}"
    );
    assert!(status.success(), "{status:?}");
    fault_matrix::record(
        "sigterm_ends_a_driver_whose_line_is_stalled",
        &[Row {
            fault: "SIGTERM to hil-daq while its serial board is stalled".into(),
            injected: "hil-daq-emulator --inject stall@3:600000, heartbeats at 1 kHz, SIGTERM"
                .into(),
            outcome: "hil-daq exits 0 after its current poll budget; outputs unconfirmed, the board's watchdog covers them".into(),
            time_to_safe_ms: None,
            records_lost: None,
        }],
    );
}

#[test]
fn a_line_dead_for_the_configured_time_ends_the_driver_non_zero_with_the_reason() {
    let _one = one_chain_at_a_time();
    let rig = rig("stall-dead");
    let mut chain = chain(&rig, "stall@3:600000", 1500);
    std::thread::sleep(Duration::from_millis(300));
    let ep = Endpoint::new(&rig, "test-daemon").unwrap();
    let mut link = DaemonLink::open_daemon(&ep).unwrap();
    let mut driver = chain.driver.take().expect("driver running");
    // Heartbeats every 10 ms until the driver ends (at most 60 s of them).
    heartbeats(
        &mut link,
        6000,
        Duration::from_millis(10),
        Some(&mut driver),
    );
    let status = wait_exit(&mut driver, Duration::from_secs(10));
    if status.is_none() {
        let _ = driver.kill();
    }
    let _ = driver.wait();
    let log = std::fs::read_to_string(&chain.driver_log).unwrap_or_default();
    println!("driver: {status:?}\n{log}");
    let status = status.expect("hil-daq kept serving a dead line");
    assert!(
        !status.success(),
        "non-zero, for systemd to restart it: {status:?}"
    );
    assert!(log.contains("stopped by a dead card"), "{log}");
    assert!(log.contains("giving up"), "{log}");
    assert!(
        log.contains("no reply from the card"),
        "the reason in words: {log}"
    );
    fault_matrix::record(
        "a_line_dead_for_the_configured_time_ends_the_driver_non_zero_with_the_reason",
        &[Row {
            fault: "serial line dead for longer than watchdog.device_dead_after_ms".into(),
            injected: "hil-daq-emulator --inject stall@3:600000, device_dead_after_ms = 1500"
                .into(),
            outcome: "hil-daq logs why and exits 1 (systemd restarts it)".into(),
            time_to_safe_ms: None,
            records_lost: None,
        }],
    );
}

/// Entries of the emulator log with their cause: (ns, outputs safe, why).
fn transitions_with_cause(log: &str) -> Vec<(u64, bool, String)> {
    log.lines()
        .filter_map(|l| {
            let t = l.strip_prefix("t_ns=")?.split(' ').next()?.parse().ok()?;
            let state = l.split(' ').find_map(|w| w.strip_prefix("state="))?;
            let why = l.split(' ').find_map(|w| w.strip_prefix("why="))?;
            Some((t, state == "safe", why.to_owned()))
        })
        .collect()
}

#[test]
fn under_hold_missed_samples_keep_the_output_and_only_the_end_of_the_run_makes_it_safe() {
    let _one = one_chain_at_a_time();
    let rig = rig("hold");
    // Replies from 6 on alternate sample (even) and apply (odd): corrupt and truncate
    // samples and applies, and stall the board once.
    let inject = "corrupt@102,truncate@161,corrupt@230,truncate@300,stall@402:300";
    let mut chain = chain(&rig, inject, 10_000);
    let exp = experiment("on_missed_sample = \"hold\"\npeer_lost_after = 1000");
    let ep = Endpoint::new(&rig, "test-daemon").unwrap();
    let mut link = DaemonLink::open_daemon(&ep).unwrap();
    let until = Instant::now() + Duration::from_secs(10);
    let (out, rec) = loop {
        let r = run_on(&mut link, &exp);
        if !matches!(r.0.end, EndReason::NoPeer(_)) || Instant::now() > until {
            break r;
        }
    };
    std::thread::sleep(Duration::from_millis(200));
    let log = chain.emulator_log();
    let driver = chain.stop_driver();
    let t = transitions_with_cause(&log);
    let to_safe: Vec<_> = t
        .iter()
        .filter(|(_, safe, why)| *safe && why != "Configured")
        .collect();
    println!(
        "{:?}: {} cycles, {} missed\nboard transitions to safe: {to_safe:?}\ndriver: {driver}\nlog:\n{log}",
        out.end, out.cycles_done, out.missed_samples
    );
    assert_eq!(out.end, EndReason::Completed);
    assert!(out.missed_samples >= 4, "{}", out.missed_samples);
    assert!(
        t.iter().any(|(_, safe, _)| !safe),
        "the outputs went live: {log}"
    );
    // One step to the safe value: the SAFE that ends the run, as the last change.
    assert_eq!(to_safe.len(), 1, "{log}");
    assert_eq!(to_safe[0].2, "SafeCommand", "{log}");
    assert_eq!(t.last().map(|x| x.1), Some(true), "{log}");
    fault_matrix::record(
        "under_hold_missed_samples_keep_the_output_and_only_the_end_of_the_run_makes_it_safe",
        &[Row {
            fault: "corrupt, truncated and stalled replies under on_missed_sample = \"hold\""
                .into(),
            injected: format!("hil-daq-emulator --inject {inject}"),
            outcome: format!(
                "run completed; {} missed samples held; outputs safe once, at the end",
                out.missed_samples
            ),
            time_to_safe_ms: None,
            records_lost: Some(out.cycles_done - rec.records.len() as u64),
        }],
    );
}
