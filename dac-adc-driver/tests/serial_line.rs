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

    /// The log once it satisfies `done` (or after a bound, for the assertion to show). The
    /// emulator logs a change after the reply has gone, so a host that has its answer may
    /// read the log a moment too early.
    fn log_once(&self, done: impl Fn(&str) -> bool) -> String {
        let until = Instant::now() + Duration::from_secs(10);
        loop {
            let text = self.log_text();
            if done(&text) || Instant::now() >= until {
                return text;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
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
    let back_to_safe = |log: &str| {
        log.contains("state=live") && log.lines().last().is_some_and(|l| l.contains("state=safe"))
    };
    let log = emu.log_once(back_to_safe);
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

/// Runs `f` on a thread and fails if it has not finished within `limit`: a blocked
/// write or read then fails the test instead of hanging it. The limit only catches a
/// hang; nothing is asserted about how long `f` took.
fn within<T: Send + 'static>(
    limit: Duration,
    what: &str,
    f: impl FnOnce() -> T + Send + 'static,
) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(limit)
        .unwrap_or_else(|_| panic!("{what}: still blocked after {limit:?}"))
}

fn short_budget(emu: &Emulator) -> SerialBackend {
    SerialBackend::open(SerialSettings {
        device: emu.link.display().to_string(),
        baud: 115_200,
        reply_timeout_us: 20_000,
        configure_timeout_ms: 100,
        board_watchdog_ms: 0,
        safe_volts: vec![0.25],
        inputs: 1,
    })
    .expect("open the emulated board")
}

#[test]
fn after_a_stall_safe_commands_read_their_replies_and_the_line_never_jams() {
    // Reply 1 answers CONFIGURE at open, 2 the CONFIGURE of begin, 3 a sample; the SAFE
    // that reply 4 would answer meets a board that reads nothing for 1.5 s.
    let emu = Emulator::start("jam", "stall@4:1500");
    let mut b = short_budget(&emu);
    b.begin(1_000_000, 1).unwrap();
    let mut y = [0.0];
    b.sample(&[0.25], &mut y).unwrap();
    let (b, first, failed) = within(Duration::from_secs(120), "safe commands", move || {
        let first = b.write_safe().map_err(|e| e.to_string());
        assert!(!b.healthy());
        // Idle heartbeats, as the daemon sends them: far more bytes than a pty holds.
        // A driver that only sends would fill the line until the board, and then its
        // own write, block.
        let mut failed = 0;
        for _ in 0..20_000 {
            if b.write_safe().is_err() {
                failed += 1;
            }
        }
        (b, first, failed)
    });
    let mut b = b;
    assert!(
        first.as_ref().unwrap_err().contains("no reply"),
        "{first:?}"
    );
    println!("{failed} of 20000 SAFE commands failed while the board was stalled");
    assert!(b.healthy(), "a good reply makes the line healthy again");
    assert!(failed < 20_000, "the line came back");
    // The board is answering in step again: an exchange works at once.
    b.begin(1_000_000, 1).unwrap();
    b.sample(&[0.25], &mut y).unwrap();
    for _ in 0..10 {
        b.cycle(&[1.0], &mut y).unwrap();
    }
    assert!(b.healthy());
}

#[test]
fn the_emulator_ends_on_sigterm_while_its_host_reads_nothing() {
    use hil_daq::protocol::*;
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let mut emu = Emulator::start("deaf-host", "");
    let mut tty = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NONBLOCK | libc::O_NOCTTY)
        .open(&emu.link)
        .unwrap();
    // Commands until the line takes no more: the board's replies pile up unread.
    let mut wire = [0u8; MAX_WIRE];
    let mut sent = 0u32;
    let mut refused_in_a_row = 0;
    while refused_in_a_row < 200 && sent < 200_000 {
        let n = encode_command(&Command::new(CMD_SAFE, sent + 1, 1, 1), &mut wire);
        // A partial write leaves half a command, which the board refuses as one bad
        // frame and answers nothing: harmless here.
        match tty.write(&wire[..n]) {
            Ok(_written) => {
                sent += 1;
                refused_in_a_row = 0;
            }
            Err(_) => {
                refused_in_a_row += 1;
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
    println!("{sent} commands written, none of the replies read");
    assert!(sent > 1000, "the line took only {sent} commands");
    // SAFETY: kill(2) of our own child.
    unsafe { libc::kill(emu.child.id() as i32, libc::SIGTERM) };
    let until = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(s) = emu.child.try_wait().unwrap() {
            break s;
        }
        assert!(
            Instant::now() < until,
            "the emulator ignored SIGTERM while its host was not reading"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status:?}");
    drop(tty);
}
