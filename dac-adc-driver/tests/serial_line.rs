//! The serial backend against the board emulator over a real pseudo-terminal pair, with
//! faults injected by the emulator. Every wait has a bound, so a hang fails the test
//! instead of stalling it.
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use hil_daq::serial::{SerialBackend, SerialSettings};
use hil_daq::{Backend, BackendError};

struct Emulator {
    child: Child,
    link: PathBuf,
    log: PathBuf,
}

impl Emulator {
    fn start(tag: &str, inject: &str) -> Self {
        let dir = std::env::temp_dir();
        let link = dir.join(format!("hil-daq-{tag}-{}.tty", std::process::id()));
        let log = dir.join(format!("hil-daq-{tag}-{}.log", std::process::id()));
        let _ = std::fs::remove_file(&link);
        let child = Command::new(env!("CARGO_BIN_EXE_hil-daq-emulator"))
            .arg("--link")
            .arg(&link)
            .arg("--log")
            .arg(&log)
            .arg("--inject")
            .arg(inject)
            .stdin(Stdio::null())
            .spawn()
            .expect("spawn emulator");
        let until = Instant::now() + Duration::from_secs(20);
        while !link.exists() {
            assert!(Instant::now() < until, "emulator did not create its link");
            std::thread::sleep(Duration::from_millis(10));
        }
        Self { child, link, log }
    }

    fn backend(&self) -> SerialBackend {
        SerialBackend::open(SerialSettings {
            device: self.link.display().to_string(),
            baud: 115_200,
            reply_timeout_us: 20_000,
            configure_timeout_ms: 5_000,
            board_watchdog_ms: 0,
            safe_volts: vec![0.25],
            inputs: 1,
        })
        .expect("open the emulated board")
    }

    fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_file(&self.link);
        let _ = std::fs::remove_file(&self.log);
    }
}

#[test]
fn exchanges_round_trip_and_the_plant_moves_once_per_apply() {
    let emu = Emulator::start("basic", "");
    let mut b = emu.backend();
    b.begin(1_000_000, 1).unwrap();
    b.write_safe().unwrap();
    let mut y = [0.0];
    let t0 = Instant::now();
    let s0 = b.sample(&[0.25], &mut y).unwrap();
    println!("first sample {:?} after {:?}", y, t0.elapsed());
    let mut last = s0.card_cycle;
    for k in 0..200 {
        let u = 5.0; // V at the DAC, ~47 um
        let tc = Instant::now();
        let st = b.cycle(&[u], &mut y).unwrap();
        if k < 5 {
            println!("apply {k}: {:?}", tc.elapsed());
        }
        assert_eq!(
            st.card_cycle,
            last + 1,
            "one plant step per apply (k = {k})"
        );
        last = st.card_cycle;
        let st = b.sample(&[u], &mut y).unwrap();
        assert_eq!(st.card_cycle, last, "a sample does not step the plant");
    }
    assert!(y[0] > 0.5, "the stage moved under 5 V: sensor {} V", y[0]);
    b.write_safe().unwrap();
    assert_eq!(
        b.stats().timeouts + b.stats().bad_frames + b.stats().stale,
        0
    );
    let log = emu.log_text();
    assert!(log.contains("state=live"), "{log}");
    assert!(log.lines().last().unwrap().contains("state=safe"), "{log}");
}

fn faulted_exchange(inject: &str) -> (Vec<Result<(), String>>, SerialBackend, Emulator) {
    let emu = Emulator::start(&inject.replace([',', '@', ':'], "-"), inject);
    let mut b = emu.backend();
    b.begin(1_000_000, 1).unwrap();
    let mut y = [0.0];
    let mut results = Vec::new();
    // Replies 1 (open), 2 (begin) are spent; the injections count from there.
    for _ in 0..20 {
        let r = b
            .cycle(&[1.0], &mut y)
            .map(|_| ())
            .map_err(|e| e.to_string());
        results.push(r);
    }
    (results, b, emu)
}

#[test]
fn a_corrupted_reply_is_one_missed_sample_and_the_line_recovers() {
    let (r, b, _emu) = faulted_exchange("corrupt@6");
    let bad: Vec<_> = r.iter().enumerate().filter(|(_, r)| r.is_err()).collect();
    assert_eq!(bad.len(), 1, "{r:?}");
    assert_eq!(bad[0].0, 3, "{r:?}");
    assert!(r[4..].iter().all(|x| x.is_ok()), "{r:?}");
    assert_eq!(b.stats().bad_frames, 1);
}

#[test]
fn a_truncated_reply_times_out_once_and_does_not_poison_the_next() {
    let (r, b, _emu) = faulted_exchange("truncate@6");
    let bad: Vec<_> = r.iter().filter(|r| r.is_err()).collect();
    assert_eq!(bad.len(), 1, "{r:?}");
    assert!(bad[0].as_ref().unwrap_err().contains("no reply"), "{r:?}");
    assert_eq!(b.stats().timeouts, 1);
    assert!(r[4..].iter().all(|x| x.is_ok()), "{r:?}");
}

#[test]
fn a_duplicated_reply_is_counted_and_discarded() {
    let (r, mut b, _emu) = faulted_exchange("duplicate@6");
    assert!(r.iter().all(|x| x.is_ok()), "{r:?}");
    assert_eq!(b.stats().stale, 1);
    assert_eq!(b.take_events().faults, 1);
}

#[test]
fn a_stalled_board_costs_samples_then_answers_again() {
    let (r, b, _emu) = faulted_exchange("stall@6:150");
    let bad = r.iter().filter(|r| r.is_err()).count();
    assert!(bad >= 1, "{r:?}");
    assert!(
        r.last().unwrap().is_ok(),
        "the board is back after the stall: {r:?}"
    );
    assert!(b.stats().timeouts >= 1);
}

#[test]
fn a_vanished_port_is_a_device_error_and_every_later_call_fails_fast() {
    let (r, mut b, _emu) = faulted_exchange("vanish@6");
    let first_bad = r.iter().position(|x| x.is_err()).expect("some call fails");
    assert!(r[first_bad..].iter().all(|x| x.is_err()), "{r:?}");
    assert!(
        r[first_bad..]
            .iter()
            .any(|x| x.as_ref().unwrap_err().contains("device lost")),
        "{r:?}"
    );
    assert!(matches!(b.write_safe(), Err(BackendError::Gone(_))));
    assert!(b.stats().device_errors >= 1);
    // Reopening a vanished device fails with a clear error instead of hanging.
    assert!(matches!(
        b.begin(1_000_000, 1),
        Err(BackendError::Open { .. })
    ));
}
