//! The driver's own discipline, over a fake card and over the emulated serial board:
//! safe at start and drop, clamping whatever the daemon asks, the watchdog (silence and a
//! dead daemon node), faults reported over the contract, and no allocation per cycle.
use std::process::{Command as Proc, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use hil_daq::config::{InputMap, OutputMap};
use hil_daq::serial::{SerialBackend, SerialSettings};
use hil_daq::*;
use hil_exchange::IoHandler;
use hil_test_support::alloc_counter::{count_in_this_thread, is_installed, CountingAllocator};
use shm_schema::*;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator::new();

#[derive(Default)]
struct Fake {
    written: Vec<f64>,
    safe_writes: u32,
    input_v: f64,
    fail_next: Option<BackendError>,
    // Every operation fails (a dead card).
    dead: bool,
}

struct FakeCard(std::rc::Rc<std::cell::RefCell<Fake>>);

impl Backend for FakeCard {
    fn name(&self) -> &str {
        "fake:card"
    }
    fn channels(&self) -> ChannelCounts {
        ChannelCounts {
            outputs: 1,
            inputs: 1,
        }
    }
    fn cycle(&mut self, outputs: &[f64], inputs: &mut [f64]) -> Result<CycleStamp, BackendError> {
        let mut f = self.0.borrow_mut();
        if let Some(e) = f.fail_next.take() {
            return Err(e);
        }
        if f.dead {
            return Err(BackendError::Timeout { budget_us: 400 });
        }
        f.written = outputs.to_vec();
        inputs[0] = f.input_v;
        Ok(CycleStamp::default())
    }
    fn write_safe(&mut self) -> Result<(), BackendError> {
        let mut f = self.0.borrow_mut();
        f.safe_writes += 1;
        if f.dead {
            return Err(BackendError::Gone("test: dead card"));
        }
        Ok(())
    }
}

fn settings() -> DriverSettings {
    DriverSettings {
        outputs: vec![OutputMap {
            channel: 0,
            volts_per_unit: 0.5,
            offset_v: 0.1,
            min: -2.0,
            max: 8.0,
            safe: 1.0,
            info: ChannelInfo::new(ROLE_DRIVE, UNIT_VOLT, "ao0"),
        }],
        inputs: vec![InputMap {
            channel: 0,
            um_per_volt: 10.0,
            offset_um: -3.0,
            info: ChannelInfo::new(ROLE_POSITION, UNIT_MICROMETRE, "ai0"),
        }],
        watchdog_cycles: 10,
        device_dead_after_ms: 0,
    }
}

fn frame(kind: u32, seq: u64, u: &[f64]) -> Downlink {
    let mut f = Downlink::new(kind, Header::new(seq, 0, 0), u);
    if kind == DOWNLINK_BEGIN {
        f.period_ns = 1_000_000;
    }
    f
}

const MS: u64 = 1_000_000;

fn fake_driver() -> (Driver<FakeCard>, std::rc::Rc<std::cell::RefCell<Fake>>) {
    let state = std::rc::Rc::new(std::cell::RefCell::new(Fake {
        input_v: 1.5,
        ..Default::default()
    }));
    let d = Driver::new(settings(), FakeCard(state.clone())).unwrap();
    (d, state)
}

#[test]
fn outputs_are_safe_at_start_and_on_drop() {
    let (d, state) = fake_driver();
    assert_eq!(state.borrow().safe_writes, 1);
    assert!(d.outputs_safe());
    drop(d);
    assert_eq!(state.borrow().safe_writes, 2);
}

#[test]
fn scaling_and_clamping_apply_whatever_the_daemon_asks() {
    let (mut d, state) = fake_driver();
    let ready = d.handle(&frame(DOWNLINK_BEGIN, 0, &[0.0]), 0).unwrap();
    assert_eq!(ready.kind, UPLINK_READY);
    assert_eq!(ready.inputs(), &[1.5 * 10.0 - 3.0]);
    assert!(d
        .handle(&frame(DOWNLINK_ACTUATE, 0, &[100.0]), MS)
        .is_none());
    // Clamped to 8 (daemon units), then 8 × 0.5 + 0.1 V at the card.
    assert_eq!(state.borrow().written, vec![4.1]);
    let up = d.handle(&frame(DOWNLINK_SAMPLE, 1, &[]), 2 * MS).unwrap();
    assert_eq!(up.kind, UPLINK_SAMPLE);
    assert_ne!(up.status & STATUS_OUTPUT_CLAMPED, 0);
    assert_eq!(up.status & STATUS_OUTPUTS_SAFE, 0);
    assert_eq!(up.outputs_applied[0], 8.0);
    d.handle(&frame(DOWNLINK_ACTUATE, 1, &[-5.0]), 3 * MS);
    assert_eq!(state.borrow().written, vec![-0.9]);
    d.handle(&frame(DOWNLINK_ACTUATE, 2, &[3.0]), 4 * MS);
    let up = d.handle(&frame(DOWNLINK_SAMPLE, 3, &[]), 5 * MS).unwrap();
    // Cycle 1's clamp had not been reported yet: it is now, and only now.
    assert_ne!(up.status & STATUS_OUTPUT_CLAMPED, 0);
    d.handle(&frame(DOWNLINK_ACTUATE, 3, &[3.0]), 6 * MS);
    let up = d.handle(&frame(DOWNLINK_SAMPLE, 4, &[]), 7 * MS).unwrap();
    assert_eq!(up.status & STATUS_OUTPUT_CLAMPED, 0);
}

#[test]
fn silence_for_the_watchdog_time_drives_outputs_safe_and_latches_until_begin() {
    let (mut d, state) = fake_driver();
    d.handle(&frame(DOWNLINK_BEGIN, 0, &[0.0]), 0);
    d.handle(&frame(DOWNLINK_SAMPLE, 0, &[]), MS);
    d.handle(&frame(DOWNLINK_ACTUATE, 0, &[2.0]), MS);
    let before = state.borrow().safe_writes;
    assert!(d.idle(MS + 9 * MS).is_none(), "9 periods: not yet");
    let up = d
        .idle(MS + 10 * MS + 1)
        .expect("10 periods: tripped, and said so");
    assert_eq!(up.kind, UPLINK_STATUS);
    assert_ne!(up.status & STATUS_WATCHDOG_TRIPPED, 0);
    assert_ne!(up.status & STATUS_OUTPUTS_SAFE, 0);
    assert_eq!(up.outputs_applied[0], 1.0);
    assert_eq!(state.borrow().safe_writes, before + 1);
    assert!(d.idle(MS + 20 * MS).is_none(), "once");
    assert_eq!(d.stats().watchdog_trips, 1);
    // A daemon that was only late gets faults until it begins again.
    let up = d.handle(&frame(DOWNLINK_SAMPLE, 1, &[]), 30 * MS).unwrap();
    assert_eq!(up.kind, UPLINK_STATUS);
    assert_ne!(up.status & STATUS_DEVICE_FAULT, 0);
    let ready = d
        .handle(&frame(DOWNLINK_BEGIN, 0, &[0.0]), 40 * MS)
        .unwrap();
    assert_eq!(ready.kind, UPLINK_READY);
}

#[test]
fn a_dead_daemon_node_trips_the_watchdog_once_its_frames_stop() {
    let (mut d, _state) = fake_driver();
    let dead = Arc::new(AtomicBool::new(false));
    d.watch_daemon(dead.clone());
    d.handle(&frame(DOWNLINK_BEGIN, 0, &[0.0]), 0);
    d.handle(&frame(DOWNLINK_ACTUATE, 0, &[2.0]), MS);
    assert!(d.idle(MS + 1).is_none());
    dead.store(true, Ordering::Relaxed);
    // Two periods without a frame, far short of the 10-period watchdog.
    let up = d.idle(MS + 3 * MS).unwrap();
    assert_ne!(up.status & STATUS_WATCHDOG_TRIPPED, 0);
    assert!(d.outputs_safe());
}

#[test]
fn a_death_reported_late_does_not_trip_the_daemon_that_replaced_it() {
    // The watcher's listing can lag: the old daemon's death is reported after the new
    // one began. Its frames keep coming, so the loop goes on.
    let (mut d, _state) = fake_driver();
    let dead = Arc::new(AtomicBool::new(true));
    d.watch_daemon(dead.clone());
    d.handle(&frame(DOWNLINK_BEGIN, 0, &[0.0]), 0);
    for k in 0..20u64 {
        let t = (k + 1) * MS;
        let up = d.handle(&frame(DOWNLINK_SAMPLE, k, &[]), t).unwrap();
        assert_eq!(up.kind, UPLINK_SAMPLE, "cycle {k}");
        d.handle(&frame(DOWNLINK_ACTUATE, k, &[2.0]), t + 100_000);
        assert!(d.idle(t + 500_000).is_none(), "cycle {k}");
    }
    assert!(!d.outputs_safe());
    assert_eq!(d.stats().watchdog_trips, 0);
}

#[test]
fn a_card_fault_in_the_loop_is_answered_counted_and_the_output_held() {
    let (mut d, state) = fake_driver();
    d.handle(&frame(DOWNLINK_BEGIN, 0, &[0.0]), 0);
    d.handle(&frame(DOWNLINK_ACTUATE, 0, &[2.0]), MS);
    let safe_before = state.borrow().safe_writes;
    state.borrow_mut().fail_next = Some(BackendError::Timeout { budget_us: 400 });
    let up = d.handle(&frame(DOWNLINK_SAMPLE, 1, &[]), 2 * MS).unwrap();
    assert_eq!(up.kind, UPLINK_STATUS);
    assert_eq!(up.header.seq, 1);
    assert_ne!(up.status & STATUS_DEVICE_FAULT, 0);
    assert_eq!(up.faults, 1);
    // A missed cycle holds the output: no SAFE command, and the uplink says so. Going
    // safe on each miss would step the amplifier to the safe value and back ("hold").
    assert_eq!(state.borrow().safe_writes, safe_before);
    assert_eq!(up.status & STATUS_OUTPUTS_SAFE, 0, "{:#x}", up.status);
    assert!(!d.outputs_safe());
    assert_eq!(up.outputs_applied[0], 2.0);
    // A failed actuation also holds, and reports the last confirmed output.
    state.borrow_mut().fail_next = Some(BackendError::Timeout { budget_us: 400 });
    d.handle(&frame(DOWNLINK_ACTUATE, 1, &[3.0]), 2 * MS);
    assert!(!d.outputs_safe());
    assert_eq!(state.borrow().safe_writes, safe_before);
    state.borrow_mut().fail_next = Some(BackendError::OutOfRange { channel: 0 });
    let up = d.handle(&frame(DOWNLINK_SAMPLE, 2, &[]), 3 * MS).unwrap();
    assert_ne!(up.status & STATUS_INPUT_OUT_OF_RANGE, 0);
    assert_eq!(up.faults, 3);
    assert_eq!(up.outputs_applied[0], 2.0);
    // The loop goes on: the next actuation applies again.
    d.handle(&frame(DOWNLINK_ACTUATE, 2, &[2.5]), 3 * MS);
    assert!(!d.outputs_safe());
    assert_eq!(state.borrow().written, vec![2.5 * 0.5 + 0.1]);
    // The daemon's SAFE (end of the run) is what makes the outputs safe.
    d.handle(&frame(DOWNLINK_SAFE, 3, &[0.0]), 4 * MS);
    assert!(d.outputs_safe());
    assert_eq!(state.borrow().safe_writes, safe_before + 1);
    let c = d.fault_counters();
    assert_eq!(c.count(FaultKind::NoReply), 2);
    assert_eq!(c.count(FaultKind::InputOutOfRange), 1);
}

#[test]
fn a_card_dead_for_the_configured_time_makes_the_driver_give_up() {
    static STOP: AtomicBool = AtomicBool::new(false);
    let state = std::rc::Rc::new(std::cell::RefCell::new(Fake::default()));
    let mut s = settings();
    s.device_dead_after_ms = 1000;
    let mut d = Driver::new(s, FakeCard(state.clone())).unwrap();
    d.stop_on_give_up(&STOP);
    state.borrow_mut().dead = true;
    // A heartbeat fails: the clock starts.
    d.handle(&frame(DOWNLINK_SAFE, 1, &[0.0]), 0);
    let writes = state.borrow().safe_writes;
    // Idle and quiet: the dead card is probed, and given up on at the configured time.
    assert!(d.idle(300 * MS).is_none());
    assert!(state.borrow().safe_writes > writes, "probed while idle");
    assert!(d.idle(900 * MS).is_none());
    assert!(d.gave_up().is_none());
    assert!(!STOP.load(Ordering::Relaxed));
    assert!(d.idle(1000 * MS).is_none());
    let g = d.gave_up().expect("gave up");
    assert!(STOP.load(Ordering::Relaxed));
    let text = g.to_string();
    assert!(text.contains("failed for 1.0 s"), "{text}");
    assert!(text.contains("went away"), "{text}");

    // A card that answers again before the time stops the clock.
    let state = std::rc::Rc::new(std::cell::RefCell::new(Fake::default()));
    let mut s = settings();
    s.device_dead_after_ms = 1000;
    let mut d = Driver::new(s, FakeCard(state.clone())).unwrap();
    state.borrow_mut().dead = true;
    d.handle(&frame(DOWNLINK_SAFE, 1, &[0.0]), 0);
    state.borrow_mut().dead = false;
    assert!(d.idle(300 * MS).is_none(), "the probe succeeds");
    assert!(d.idle(5000 * MS).is_none());
    assert!(d.gave_up().is_none());
}

#[test]
fn no_allocation_per_cycle_over_the_serial_board() {
    assert!(
        is_installed(),
        "the counting allocator must be this test's global allocator"
    );
    let dir = std::env::temp_dir();
    let link = dir.join(format!("hil-daq-alloc-{}.tty", std::process::id()));
    let _ = std::fs::remove_file(&link);
    let mut emu = Proc::new(env!("CARGO_BIN_EXE_hil-daq-emulator"))
        .arg("--link")
        .arg(&link)
        .stdin(Stdio::null())
        .spawn()
        .unwrap();
    let until = Instant::now() + Duration::from_secs(20);
    while !link.exists() {
        assert!(Instant::now() < until, "no link");
        std::thread::sleep(Duration::from_millis(10));
    }
    let backend = SerialBackend::open(SerialSettings {
        device: link.display().to_string(),
        baud: 115_200,
        reply_timeout_us: 200_000,
        configure_timeout_ms: 5_000,
        board_watchdog_ms: 0,
        safe_volts: vec![0.0],
        inputs: 1,
    })
    .unwrap();
    let mut s = settings();
    s.outputs[0].safe = 0.0;
    s.outputs[0].offset_v = 0.0;
    let mut d = Driver::new(s, backend).unwrap();
    d.handle(&frame(DOWNLINK_BEGIN, 0, &[0.0]), 0);
    let cycle = |k: u64, d: &mut Driver<SerialBackend>| {
        let up = d.handle(&frame(DOWNLINK_SAMPLE, k, &[]), k * MS).unwrap();
        assert_eq!(up.kind, UPLINK_SAMPLE, "cycle {k}: 0x{:x}", up.status);
        d.handle(&frame(DOWNLINK_ACTUATE, k, &[1.0]), k * MS);
        d.idle(k * MS + 1);
    };
    for k in 0..20 {
        cycle(k, &mut d);
    }
    let ((), counts) = count_in_this_thread(|| {
        for k in 20..220 {
            cycle(k, &mut d);
        }
    });
    let _ = emu.kill();
    let _ = emu.wait();
    let _ = std::fs::remove_file(&link);
    assert!(counts.is_zero(), "200 cycles allocated: {counts:?}");
}
