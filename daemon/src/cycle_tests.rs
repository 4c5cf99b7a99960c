//! The cycle in virtual time: a clock that moves only when read or slept on, and a port
//! whose peer is a script, so every path of the cycle runs deterministically.
use std::cell::{Cell, RefCell};
use std::collections::VecDeque;
use std::rc::Rc;

use super::*;
use crate::experiment::Experiment;
use hil_exchange::ExchangeError;

/// Virtual CLOCK_MONOTONIC: each read advances it by `tick`; a sleep jumps to its deadline
/// plus the next scripted lateness.
struct VClock {
    t: Cell<u64>,
    tick: u64,
    late: RefCell<VecDeque<u64>>,
    sleeps: Cell<u64>,
}

impl VClock {
    fn new() -> Rc<Self> {
        Rc::new(Self {
            t: Cell::new(1_000_000_000),
            tick: 100,
            late: RefCell::new(VecDeque::new()),
            sleeps: Cell::new(0),
        })
    }
}

impl CycleClock for Rc<VClock> {
    fn now(&self) -> u64 {
        let t = self.t.get() + self.tick;
        self.t.set(t);
        t
    }
    fn sleep_until(&self, deadline_ns: u64) {
        self.sleeps.set(self.sleeps.get() + 1);
        let late = self.late.borrow_mut().pop_front().unwrap_or(0);
        if deadline_ns + late > self.t.get() {
            self.t.set(deadline_ns + late);
        }
    }
}

/// What the scripted peer does with the sample request of one cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Answer {
    /// Answers after `delay` ns with y = the last output it got.
    After(u64),
    /// Never answers.
    Silent,
    /// Answers that it could not sample (device fault).
    Fault,
    /// A SAMPLE without inputs.
    Empty,
    /// A SAMPLE that fails validation (NaN input).
    Garbage,
    /// Answers for this cycle and, first, a stale one for an earlier cycle.
    LateThenOnTime,
}

/// A peer driven by a script: per cycle (by sequence number) what to answer, and how it
/// answers BEGIN.
struct Script {
    clock: Rc<VClock>,
    begin: Begin,
    answers: Box<dyn Fn(u64) -> Answer>,
    queue: VecDeque<(u64, Uplink)>,
    last_u: f64,
    sent: Vec<Downlink>,
    status: u32,
    layout: Layout,
}

/// The channels the scripted peer declares in READY and sends in each SAMPLE.
#[derive(Clone, Copy, PartialEq)]
enum Layout {
    /// Position only.
    Position,
    /// A velocity (always 999) before the position.
    VelocityFirst,
    /// The position, then a monitor input (always 5) that is no velocity.
    MonitorSecond,
    /// One monitor input and no position.
    NoPosition,
}

#[derive(Clone, Copy, PartialEq)]
enum Begin {
    Ready,
    Fault,
    Nothing,
    /// A READY for another BEGIN first, then the right one.
    StaleThenReady,
    /// A device fault for the first BEGIN, a READY for the next.
    FaultThenReady,
}

impl Script {
    fn new(clock: &Rc<VClock>, begin: Begin, answers: impl Fn(u64) -> Answer + 'static) -> Self {
        Self {
            clock: clock.clone(),
            begin,
            answers: Box::new(answers),
            queue: VecDeque::new(),
            last_u: 0.0,
            sent: Vec::new(),
            status: 0,
            layout: Layout::Position,
        }
    }

    fn with_layout(mut self, layout: Layout) -> Self {
        self.layout = layout;
        self
    }

    fn ready(&self, seq: u64) -> Uplink {
        let mut up = self.up(UPLINK_READY, seq);
        let y = ChannelInfo::new(ROLE_POSITION, UNIT_MICROMETRE, "y");
        let v = ChannelInfo::new(ROLE_VELOCITY, UNIT_MICROMETRE_PER_S, "v");
        let mon = ChannelInfo::new(ROLE_MONITOR, UNIT_VOLT, "ai1");
        let inputs: &[ChannelInfo] = match self.layout {
            Layout::Position => &[y],
            Layout::VelocityFirst => &[v, y],
            Layout::MonitorSecond => &[y, mon],
            Layout::NoPosition => &[mon],
        };
        up.set_inputs(&[0.0; MAX_CHANNELS][..inputs.len()]);
        up.set_outputs_applied(&[0.0]);
        up.declare(inputs, &[ChannelInfo::new(ROLE_DRIVE, UNIT_VOLT, "u")]);
        up
    }

    fn sample_inputs(&self, y: f64) -> ([f64; MAX_CHANNELS], usize) {
        match self.layout {
            Layout::Position | Layout::NoPosition => ([y, 0.0, 0.0, 0.0], 1),
            Layout::VelocityFirst => ([999.0, y, 0.0, 0.0], 2),
            Layout::MonitorSecond => ([y, 5.0, 0.0, 0.0], 2),
        }
    }

    fn up(&self, kind: u32, seq: u64) -> Uplink {
        let now = self.clock.t.get();
        let mut up = Uplink::new(kind, Header::new(seq, now, now));
        up.status = self.status;
        up.set_source("script");
        up
    }

    fn deliver(&mut self, at: u64, up: Uplink) {
        self.queue.push_back((at, up));
    }

    fn sent_kinds(&self, kind: u32) -> Vec<&Downlink> {
        self.sent.iter().filter(|d| d.kind == kind).collect()
    }
}

impl DaemonPort for Script {
    fn send(&mut self, frame: &Downlink) -> Result<(), ExchangeError> {
        self.sent.push(*frame);
        let now = self.clock.t.get();
        match frame.kind {
            DOWNLINK_BEGIN => match self.begin {
                Begin::Ready => self.deliver(now, self.ready(frame.header.seq)),
                Begin::Fault => {
                    let mut up = self.up(UPLINK_STATUS, frame.header.seq);
                    up.status |= STATUS_DEVICE_FAULT;
                    self.deliver(now, up);
                }
                Begin::Nothing => {}
                Begin::FaultThenReady => {
                    let mut up = self.up(UPLINK_STATUS, frame.header.seq);
                    up.status |= STATUS_DEVICE_FAULT;
                    self.deliver(now, up);
                    self.begin = Begin::Ready;
                }
                Begin::StaleThenReady => {
                    let mut stale = self.ready(frame.header.seq ^ 2);
                    stale.status = STATUS_WATCHDOG_TRIPPED;
                    self.deliver(now, stale);
                    self.deliver(now + 1000, self.ready(frame.header.seq));
                }
            },
            DOWNLINK_SAMPLE => {
                let k = frame.header.seq;
                let mut sample = self.up(UPLINK_SAMPLE, k);
                let (inputs, n) = self.sample_inputs(self.last_u);
                sample.set_inputs(&inputs[..n]);
                match (self.answers)(k) {
                    Answer::After(d) => self.deliver(now + d, sample),
                    Answer::Silent => {}
                    Answer::Fault => {
                        let mut up = self.up(UPLINK_STATUS, k);
                        up.status |= STATUS_DEVICE_FAULT;
                        self.deliver(now, up);
                    }
                    Answer::Empty => {
                        sample.n_inputs = 0;
                        self.deliver(now, sample);
                    }
                    Answer::Garbage => {
                        sample.inputs[0] = f64::NAN;
                        sample.status |= STATUS_INPUT_OUT_OF_RANGE;
                        self.deliver(now, sample);
                    }
                    Answer::LateThenOnTime => {
                        let mut old = self.up(UPLINK_SAMPLE, k.saturating_sub(1));
                        old.set_inputs(&inputs[..n]);
                        old.inputs[0] = 0.0;
                        self.deliver(now, old);
                        self.deliver(now + 500, sample);
                    }
                }
            }
            DOWNLINK_ACTUATE => self.last_u = frame.outputs()[0],
            _ => {}
        }
        Ok(())
    }

    fn try_recv(&mut self) -> Result<Option<Uplink>, ExchangeError> {
        let now = self.clock.t.get();
        match self.queue.front() {
            Some((at, _)) if *at <= now => Ok(self.queue.pop_front().map(|(_, u)| u)),
            _ => Ok(None),
        }
    }
}

fn experiment(mode: &str, rate_hz: f64, cycles: u64, extra: &str) -> Prepared {
    let limits = if extra.contains("[limits]") {
        ""
    } else {
        "[limits]\nsafe_output = 0.5\noutput_min = -10.0\noutput_max = 10.0\n"
    };
    let text = format!(
        r#"
name = "virtual"
mode = "{mode}"
rate_hz = {rate_hz:.1}
duration_s = {}
{extra}
{limits}
[reference]
kind = "constant"
value = 1.0
[controller]
kind = "pi-ff"
kp = 0.5
ki = 0.0
g = 0.0
"#,
        cycles as f64 / rate_hz
    );
    Experiment::parse(&text, "test").unwrap().prepare().unwrap()
}

struct Ran {
    out: RunOutcome,
    rec: Recorder,
    port: Script,
    clock: Rc<VClock>,
}

fn go(prep: &mut Prepared, clock: Rc<VClock>, port: Script) -> Ran {
    go_with(
        prep,
        clock,
        port,
        &RunControl::default(),
        &AtomicBool::new(false),
    )
}

fn go_with(
    prep: &mut Prepared,
    clock: Rc<VClock>,
    mut port: Script,
    ctl: &RunControl,
    shutdown: &AtomicBool,
) -> Ran {
    let mut rec = Recorder::with_capacity(prep.experiment.cycles as usize);
    let out = run(&mut port, prep, &mut rec, ctl, shutdown, &clock);
    Ran {
        out,
        rec,
        port,
        clock,
    }
}

fn ends_safe(r: &Ran) {
    let last = r.port.sent.last().unwrap();
    assert_eq!(
        last.kind, DOWNLINK_SAFE,
        "the last frame puts the outputs safe"
    );
    assert_eq!(last.outputs()[0], 0.5);
}

#[test]
fn a_clean_realtime_run_completes_on_its_deadlines() {
    let clock = VClock::new();
    let mut prep = experiment("realtime", 10_000.0, 100, "");
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |_| Answer::After(2_000)),
    );
    assert_eq!(r.out.end, EndReason::Completed);
    assert_eq!(r.out.cycles_done, 100);
    assert_eq!((r.out.missed_samples, r.out.overruns), (0, 0));
    assert_eq!(r.out.io_source, "script");
    // Every cycle starts on its own deadline, 100 µs apart.
    let d: Vec<u64> = r.rec.records.iter().map(|t| t.header.t_ref_ns).collect();
    assert!(d.windows(2).all(|w| w[1] - w[0] == 100_000));
    // The actuation follows the sample of the same cycle (y = last u, r = 1, kp = 0.5).
    let acts = r.port.sent_kinds(DOWNLINK_ACTUATE);
    assert_eq!(acts.len(), 100);
    assert_eq!(acts[0].outputs()[0], 0.5 * (1.0 - 0.0));
    assert_eq!(acts[1].outputs()[0], 0.5 * (1.0 - 0.5));
    ends_safe(&r);
    assert_eq!(r.out.timing.exchange.percentiles().count, 100);
}

#[test]
fn a_deadline_passed_by_whole_periods_is_skipped_and_counted() {
    let clock = VClock::new();
    // The 11th sleep (cycle 10) wakes 350 µs late: cycles 10, 11 and 12 are overrun and
    // skipped, and the loop goes on with cycle 13.
    clock.late.borrow_mut().extend([0; 10]);
    clock.late.borrow_mut().push_back(350_000);
    let mut prep = experiment("realtime", 10_000.0, 40, "");
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |_| Answer::After(1_000)),
    );
    assert_eq!(r.out.end, EndReason::Completed);
    assert_eq!(r.out.overruns, 3);
    assert_eq!(r.out.cycles_done, 37);
    let seqs: Vec<u64> = r.rec.records.iter().map(|t| t.header.seq).collect();
    assert!(seqs.contains(&9) && !seqs.contains(&10) && !seqs.contains(&12) && seqs.contains(&13));
    let skipped = r.rec.records.iter().find(|t| t.header.seq == 13).unwrap();
    assert_ne!(skipped.flags & TELEMETRY_OVERRUN, 0);
    assert!(skipped.wake_latency_ns >= 350_000);
    // The request after the skip names the cycle it is for, so a simulator catches up.
    assert!(r
        .port
        .sent_kinds(DOWNLINK_SAMPLE)
        .iter()
        .any(|f| f.header.seq == 14));
}

#[test]
fn spin_wait_sleeps_to_the_margin_then_spins() {
    let clock = VClock::new();
    clock.late.borrow_mut().extend([30_000; 50]);
    let mut prep = experiment("realtime", 10_000.0, 50, "");
    prep.wake_spin_ns = 40_000;
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |_| Answer::After(1_000)),
    );
    assert_eq!(r.out.end, EndReason::Completed);
    // Woken 30 µs late against a 40 µs margin: every deadline is still met by spinning.
    assert_eq!(r.out.overruns, 0);
    assert!(r.out.timing.wake_latency.percentiles().max < 1_000);
    assert_eq!(r.clock.sleeps.get(), 50);
}

#[test]
fn plain_sleep_shows_the_timers_lateness() {
    let clock = VClock::new();
    clock.late.borrow_mut().extend([30_000; 50]);
    let mut prep = experiment("realtime", 10_000.0, 50, "");
    prep.wake_spin_ns = 0;
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |_| Answer::After(1_000)),
    );
    assert!(r.out.timing.wake_latency.percentiles().p50 >= 30_000);
}

#[test]
fn a_reply_after_the_budget_is_a_missed_sample_and_hold_keeps_the_output() {
    let clock = VClock::new();
    // Budget: 0.8 of 100 µs. Cycle 5 answers after 90 µs.
    let mut prep = experiment("realtime", 10_000.0, 20, "on_missed_sample = \"hold\"");
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |k| {
            if k == 5 {
                Answer::After(90_000)
            } else {
                Answer::After(1_000)
            }
        }),
    );
    assert_eq!(r.out.end, EndReason::Completed);
    assert_eq!(r.out.missed_samples, 1);
    assert_eq!(
        r.out.late_replies, 1,
        "the late answer is seen and counted next cycle"
    );
    let acts = r.port.sent_kinds(DOWNLINK_ACTUATE);
    assert_eq!(acts[5].outputs()[0], acts[4].outputs()[0], "hold");
    let rec5 = &r.rec.records[5];
    assert!(rec5.y.is_nan());
    assert_ne!(rec5.flags & TELEMETRY_MISSED_SAMPLE, 0);
    assert_eq!(r.out.timing.exchange.percentiles().count, 19);
}

#[test]
fn the_safe_fallback_sends_the_safe_output_for_the_missed_cycle() {
    let clock = VClock::new();
    let mut prep = experiment("realtime", 10_000.0, 20, "on_missed_sample = \"safe\"");
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |k| {
            if k == 7 {
                Answer::Silent
            } else {
                Answer::After(1_000)
            }
        }),
    );
    assert_eq!(r.out.missed_samples, 1);
    let acts = r.port.sent_kinds(DOWNLINK_ACTUATE);
    assert_eq!(acts[7].outputs()[0], 0.5);
    assert_ne!(acts[8].outputs()[0], 0.5, "live again after the outage");
    assert_eq!(r.out.cycles_to_safe, None, "the outage closed");
}

#[test]
fn consecutive_misses_end_the_run_as_a_lost_peer_in_the_safe_state() {
    let clock = VClock::new();
    let mut prep = experiment(
        "realtime",
        10_000.0,
        100,
        "on_missed_sample = \"hold\"\npeer_lost_after = 4",
    );
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |k| {
            if k >= 10 {
                Answer::Silent
            } else {
                Answer::After(1_000)
            }
        }),
    );
    let EndReason::PeerLost(why) = &r.out.end else {
        panic!("{:?}", r.out.end)
    };
    assert!(
        why.contains("4 consecutive samples missed (from cycle 10)"),
        "{why}"
    );
    assert_eq!(r.out.missed_samples, 4);
    assert_eq!(r.out.cycles_done, 14);
    // Held for 3 cycles, safe on the 4th, which ends the run.
    let acts = r.port.sent_kinds(DOWNLINK_ACTUATE);
    assert_eq!(acts[12].outputs()[0], acts[9].outputs()[0]);
    assert_eq!(acts[13].outputs()[0], 0.5);
    assert_eq!(r.out.cycles_to_safe, Some(3));
    assert!(r.out.end.is_fault());
    ends_safe(&r);
}

#[test]
fn an_error_beyond_abort_error_ends_the_run() {
    let clock = VClock::new();
    let mut prep = experiment(
        "realtime",
        10_000.0,
        100,
        "[limits]\nsafe_output = 0.5\noutput_min = -10.0\noutput_max = 10.0\nabort_error = 0.9",
    );
    let mut script = Script::new(&clock, Begin::Ready, |_| Answer::After(1_000));
    // The first sample reads 0 against r = 1 : |e| = 1 > 0.9.
    script.last_u = 0.0;
    let r = go(&mut prep, clock.clone(), script);
    let EndReason::ErrorLimit(why) = &r.out.end else {
        panic!("{:?}", r.out.end)
    };
    assert!(why.contains("limits.abort_error = 0.9"), "{why}");
    assert_eq!(r.out.cycles_done, 1);
    ends_safe(&r);
}

#[test]
fn a_stop_request_ends_the_run_at_a_cycle_boundary() {
    let clock = VClock::new();
    let mut prep = experiment("realtime", 10_000.0, 100, "");
    let ctl = RunControl::default();
    ctl.stop.store(true, Ordering::Relaxed);
    let r = go_with(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |_| Answer::After(1_000)),
        &ctl,
        &AtomicBool::new(false),
    );
    assert_eq!(r.out.end, EndReason::Stopped);
    assert!(!r.out.end.is_fault());
    assert_eq!(r.out.cycles_done, 0);
    ends_safe(&r);
}

#[test]
fn a_signal_ends_the_run_safe() {
    let clock = VClock::new();
    let mut prep = experiment("lockstep", 10_000.0, 100, "");
    let r = go_with(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |_| Answer::After(1_000)),
        &RunControl::default(),
        &AtomicBool::new(true),
    );
    // The shutdown flag also ends the handshake wait: the peer answered, so the run
    // starts and stops at once.
    assert_eq!(r.out.end, EndReason::Signal);
    ends_safe(&r);
}

#[test]
fn a_recording_failure_stops_the_run_as_a_fault() {
    let clock = VClock::new();
    let mut prep = experiment("lockstep", 10_000.0, 100, "");
    let ctl = RunControl::default();
    ctl.recording_failed.store(true, Ordering::Relaxed);
    let r = go_with(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |_| Answer::After(1_000)),
        &ctl,
        &AtomicBool::new(false),
    );
    assert!(matches!(r.out.end, EndReason::RecordingFailed(_)));
    assert!(r.out.end.is_fault());
    ends_safe(&r);
}

#[test]
fn refused_and_empty_replies_are_missed_samples() {
    let clock = VClock::new();
    let mut prep = experiment("realtime", 10_000.0, 20, "on_missed_sample = \"safe\"");
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |k| match k {
            3 => Answer::Fault,
            6 => Answer::Empty,
            9 => Answer::Garbage,
            _ => Answer::After(1_000),
        }),
    );
    assert_eq!(r.out.end, EndReason::Completed);
    assert_eq!(r.out.missed_samples, 3);
    // The fault and the empty sample answered for their cycle; the garbage frame was
    // refused by validation and its cycle timed out.
    assert_eq!(r.out.refused_replies, 3);
    assert_ne!(r.out.io_status_seen & STATUS_DEVICE_FAULT, 0);
    // A frame that failed validation contributes no status bits.
    assert_eq!(r.out.io_status_seen & STATUS_INPUT_OUT_OF_RANGE, 0);
    for k in [3, 6, 9] {
        assert!(r.rec.records[k].y.is_nan(), "cycle {k}");
        assert_eq!(r.port.sent_kinds(DOWNLINK_ACTUATE)[k].outputs()[0], 0.5);
    }
}

#[test]
fn a_stale_answer_for_an_earlier_cycle_is_counted_late_and_ignored() {
    let clock = VClock::new();
    let mut prep = experiment("realtime", 10_000.0, 10, "");
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |k| {
            if k == 4 {
                Answer::LateThenOnTime
            } else {
                Answer::After(1_000)
            }
        }),
    );
    assert_eq!(r.out.late_replies, 1);
    assert_eq!(r.out.missed_samples, 0);
    assert!(!r.rec.records[4].y.is_nan());
}

#[test]
fn lockstep_waits_for_a_slow_reply_and_never_falls_back() {
    let clock = VClock::new();
    // 2 s of silence is far beyond any realtime budget, but within lockstep's timeout.
    let mut prep = experiment("lockstep", 10_000.0, 20, "lockstep_timeout_ms = 5000.0");
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |k| {
            if k == 5 {
                Answer::After(2_000_000_000)
            } else {
                Answer::After(1_000)
            }
        }),
    );
    assert_eq!(r.out.end, EndReason::Completed);
    assert_eq!(r.out.missed_samples, 0);
    assert!(r.rec.records.iter().all(|t| !t.y.is_nan()));
    assert_eq!(r.clock.sleeps.get(), 0, "lockstep never sleeps");
}

#[test]
fn lockstep_declares_a_silent_peer_lost_after_its_timeout() {
    let clock = VClock::new();
    let mut prep = experiment("lockstep", 10_000.0, 20, "lockstep_timeout_ms = 50.0");
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |k| {
            if k == 5 {
                Answer::Silent
            } else {
                Answer::After(1_000)
            }
        }),
    );
    let EndReason::PeerLost(why) = &r.out.end else {
        panic!("{:?}", r.out.end)
    };
    assert!(
        why.contains("cycle 5") && why.contains("lockstep_timeout_ms = 50"),
        "{why}"
    );
    assert_eq!(r.out.cycles_done, 5);
    assert_eq!(r.out.missed_samples, 1);
    assert_eq!(r.out.cycles_to_safe, Some(0));
    ends_safe(&r);
}

#[test]
fn no_answer_to_begin_is_no_peer() {
    let clock = VClock::new();
    let mut prep = experiment("realtime", 10_000.0, 20, "");
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Nothing, |_| Answer::After(1_000)),
    );
    let EndReason::NoPeer(why) = &r.out.end else {
        panic!("{:?}", r.out.end)
    };
    assert!(why.contains("within 2 s"), "{why}");
    assert_eq!(r.out.cycles_done, 0);
    // Repeated for a peer that starts late, about every 100 ms.
    let begins = r.port.sent_kinds(DOWNLINK_BEGIN).len();
    assert!((19..=21).contains(&begins), "{begins} BEGIN frames in 2 s");
    assert!(r.port.sent_kinds(DOWNLINK_SAMPLE).is_empty());
}

#[test]
fn a_fault_status_at_the_handshake_is_an_io_fault_in_words() {
    let clock = VClock::new();
    let mut prep = experiment("realtime", 10_000.0, 20, "");
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Fault, |_| Answer::After(1_000)),
    );
    let EndReason::IoFault(why) = &r.out.end else {
        panic!("{:?}", r.out.end)
    };
    assert!(why.contains("device fault"), "{why}");
    assert!(!why.contains("0x"), "status bits by name, not hex: {why}");
}

#[test]
fn a_fault_at_the_first_begin_is_asked_again_and_a_ready_then_runs() {
    let clock = VClock::new();
    let mut prep = experiment("realtime", 10_000.0, 20, "");
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::FaultThenReady, |_| Answer::After(1_000)),
    );
    assert_eq!(r.out.end, EndReason::Completed);
    assert_eq!(r.port.sent_kinds(DOWNLINK_BEGIN).len(), 2);
    assert_ne!(
        r.out.io_status_seen & STATUS_DEVICE_FAULT,
        0,
        "the fault stays on record"
    );
}

#[test]
fn only_the_ready_that_answers_this_begin_counts() {
    let clock = VClock::new();
    let mut prep = experiment("realtime", 10_000.0, 5, "");
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::StaleThenReady, |_| Answer::After(1_000)),
    );
    assert_eq!(r.out.end, EndReason::Completed);
    // The stale READY's watchdog bit is not this run's.
    assert_eq!(r.out.io_status_seen & STATUS_WATCHDOG_TRIPPED, 0);
}

#[test]
fn the_clamp_limits_the_output_and_flags_it() {
    let clock = VClock::new();
    let mut prep = experiment(
        "lockstep",
        10_000.0,
        5,
        "[limits]\nsafe_output = 0.0\noutput_min = -0.1\noutput_max = 0.1",
    );
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |_| Answer::After(1_000)),
    );
    let acts = r.port.sent_kinds(DOWNLINK_ACTUATE);
    assert!(acts.iter().all(|a| a.outputs()[0] <= 0.1));
    assert!(r
        .rec
        .records
        .iter()
        .all(|t| t.flags & TELEMETRY_LIMITED != 0));
}

#[test]
fn status_words_name_every_bit() {
    assert_eq!(status_words(0), "no status bits");
    assert_eq!(
        status_words(STATUS_DEVICE_FAULT | STATUS_OUTPUTS_SAFE),
        "outputs safe, device fault"
    );
}

#[test]
fn the_outcome_measures_its_wall_time() {
    let clock = VClock::new();
    let mut prep = experiment("lockstep", 10_000.0, 1000, "");
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |_| Answer::After(1_000)),
    );
    assert!(r.out.elapsed_ns >= 1000 * 1000, "{}", r.out.elapsed_ns);
}

/// A controller that records the velocities it is offered.
#[derive(Default)]
struct VelocitySpy {
    seen: std::sync::Arc<std::sync::Mutex<Vec<f64>>>,
}

impl hil_control::Controller for VelocitySpy {
    fn name(&self) -> &'static str {
        "spy"
    }
    fn sample_period(&self) -> f64 {
        1e-4
    }
    fn step(&mut self, input: &CycleInput) -> f64 {
        0.1 * (input.r - input.y)
    }
    fn velocity(&mut self, v: f64) {
        self.seen.lock().unwrap().push(v);
    }
    fn reset(&mut self) {}
}

#[test]
fn position_and_velocity_come_from_the_declared_channels() {
    let clock = VClock::new();
    let mut prep = experiment("lockstep", 10_000.0, 20, "");
    let spy = VelocitySpy::default();
    let seen = spy.seen.clone();
    prep.controller = Box::new(spy);
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |_| Answer::After(1_000))
            .with_layout(Layout::VelocityFirst),
    );
    assert_eq!(r.out.end, EndReason::Completed);
    let map = r.out.io_channels.expect("the READY's declaration is kept");
    assert_eq!((map.position, map.velocity), (1, Some(0)));
    // y is the last output echoed back (channel 1), never the velocity's 999.
    assert!(r.rec.records.iter().all(|t| t.y != 999.0));
    assert_eq!(
        r.rec.records[1].y,
        r.port.sent_kinds(DOWNLINK_ACTUATE)[0].outputs()[0]
    );
    assert_eq!(seen.lock().unwrap().len(), 20);
    assert!(seen.lock().unwrap().iter().all(|&v| v == 999.0));
}

#[test]
fn a_second_input_that_is_no_velocity_is_never_offered_as_one() {
    let clock = VClock::new();
    let mut prep = experiment("lockstep", 10_000.0, 20, "");
    let spy = VelocitySpy::default();
    let seen = spy.seen.clone();
    prep.controller = Box::new(spy);
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |_| Answer::After(1_000))
            .with_layout(Layout::MonitorSecond),
    );
    assert_eq!(r.out.end, EndReason::Completed);
    assert_eq!(r.out.missed_samples, 0);
    assert!(
        seen.lock().unwrap().is_empty(),
        "offered {:?}",
        seen.lock().unwrap()
    );
}

#[test]
fn a_ready_without_a_position_input_is_refused_at_the_handshake() {
    let clock = VClock::new();
    let mut prep = experiment("lockstep", 10_000.0, 20, "");
    let r = go(
        &mut prep,
        clock.clone(),
        Script::new(&clock, Begin::Ready, |_| Answer::After(1_000)).with_layout(Layout::NoPosition),
    );
    match &r.out.end {
        EndReason::IoFault(m) => assert!(
            m.contains("declared channels") && m.contains("no input declared as the position"),
            "{m}"
        ),
        other => panic!("expected an I/O fault, got {other:?}"),
    }
    assert!(r.port.sent_kinds(DOWNLINK_SAMPLE).is_empty());
    ends_safe(&r);
}

#[test]
fn a_sample_of_another_shape_than_declared_is_refused() {
    let clock = VClock::new();
    let mut prep = experiment("realtime", 10_000.0, 10, "");
    // READY declares two inputs; every SAMPLE carries one.
    let mut script = Script::new(&clock, Begin::Ready, |_| Answer::After(1_000));
    script.layout = Layout::MonitorSecond;
    let mut port = ShapeShifter(script);
    let mut rec = Recorder::with_capacity(10);
    let out = run(
        &mut port,
        &mut prep,
        &mut rec,
        &RunControl::default(),
        &AtomicBool::new(false),
        &clock,
    );
    assert!(out.missed_samples >= 1, "{}", out.missed_samples);
    assert!(out.refused_replies >= 1);
}

/// Passes a script through, cutting every SAMPLE to one input.
struct ShapeShifter(Script);

impl DaemonPort for ShapeShifter {
    fn send(&mut self, frame: &Downlink) -> Result<(), ExchangeError> {
        self.0.send(frame)
    }
    fn try_recv(&mut self) -> Result<Option<Uplink>, ExchangeError> {
        Ok(self.0.try_recv()?.map(|mut up| {
            if up.kind == UPLINK_SAMPLE {
                up.n_inputs = 1;
            }
            up
        }))
    }
}
