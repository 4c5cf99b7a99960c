//! `hil-jitter ipc`: what one exchange of the real payloads costs on this machine. The
//! measuring process plays the daemon (`DaemonLink`, one `Downlink` sample request and
//! one actuation per period, absolute deadlines), a pinned peer process plays the I/O
//! side (`IoLink`), and the round trip request-sent → answer-received is recorded.
//!
//! Two ways of waiting are compared: busy-polling (what piezo-hil does: the peer runs the
//! same `serve` loop as the simulator and DAQ driver) and event-driven (both sides block
//! on an iceoryx2 event listener and are woken by a notifier after each send).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use hil_exchange::{serve, DaemonLink, Endpoint, IoHandler, IoLink, PollPolicy};
use hil_latency::LatencyHistogram;
use hil_rt::{apply_current_thread, monotonic_ns, sleep_until, PeriodicClock, RtRequest};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use shm_schema::*;

/// How both sides wait for the other's frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Wait {
    /// Spin on `try_recv` (piezo-hil's way).
    Busy,
    /// Block on an iceoryx2 event listener; the sender notifies after each frame.
    Event,
}

impl Wait {
    /// Name used in file names and arguments.
    pub fn name(self) -> &'static str {
        match self {
            Wait::Busy => "busy",
            Wait::Event => "event",
        }
    }
}

/// Options of one measured mode.
#[derive(Debug, Clone)]
pub struct IpcOptions {
    /// How to wait.
    pub wait: Wait,
    /// Period between round trips, ns.
    pub period_ns: u64,
    /// Round trips to measure.
    pub loops: u64,
    /// Measuring side's real-time setup.
    pub rt: RtRequest,
    /// Peer's core and priority.
    pub peer_cpu: Option<usize>,
    /// Peer's SCHED_FIFO priority.
    pub peer_priority: Option<i32>,
}

/// One mode's result.
#[derive(Debug, Clone)]
pub struct IpcRun {
    /// How it waited.
    pub wait: Wait,
    /// Round trips, ns.
    pub hist: LatencyHistogram,
    /// Requests whose answer did not come within the timeout.
    pub lost: u64,
    /// Deadlines skipped because a round trip overran the period.
    pub missed_deadlines: u64,
    /// Stopped by Ctrl-C.
    pub interrupted: bool,
}

fn event_name(rig: &str, to: &str) -> Result<ServiceName> {
    let s = format!("piezo-hil/{rig}/jitter/wake-{to}");
    s.as_str()
        .try_into()
        .map_err(|e| anyhow::anyhow!("event service name {s}: {e:?}"))
}

/// The wake-up side channel of event mode.
struct Events {
    notifier: Notifier<ipc::Service>,
    listener: Listener<ipc::Service>,
}

impl Events {
    fn open(ep: &Endpoint, me: &str, peer: &str) -> Result<Self> {
        let rig = ep.names().rig().to_owned();
        let open = |to: &str| -> Result<_> {
            ep.node()
                .service_builder(&event_name(&rig, to)?)
                .event()
                .open_or_create()
                .map_err(|e| anyhow::anyhow!("event service to {to}: {e:?}"))
        };
        let tx = open(peer)?;
        let rx = open(me)?;
        Ok(Self {
            notifier: tx
                .notifier_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("notifier: {e:?}"))?,
            listener: rx
                .listener_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("listener: {e:?}"))?,
        })
    }

    fn notify(&self) {
        let _ = self.notifier.notify();
    }

    /// Blocks until woken or `timeout`, then forgets every pending event.
    fn wait(&self, timeout: Duration) {
        let _ = self.listener.timed_wait_one(timeout);
        let _ = self.listener.try_wait_all(|_| {});
    }
}

/// The peer's answers: what any I/O process answers, with no device behind it.
struct Echo;

impl IoHandler for Echo {
    fn handle(&mut self, frame: &Downlink, now_ns: u64) -> Option<Uplink> {
        let header = Header::new(frame.header.seq, now_ns, now_ns);
        let kind = match frame.kind {
            DOWNLINK_BEGIN => UPLINK_READY,
            DOWNLINK_SAMPLE => UPLINK_SAMPLE,
            DOWNLINK_SAFE => UPLINK_STATUS,
            _ => return None,
        };
        let mut up = Uplink::new(kind, header);
        up.set_inputs(&[0.0]);
        up.set_outputs_applied(frame.outputs());
        up.status = STATUS_OUTPUTS_SAFE * u32::from(frame.kind == DOWNLINK_SAFE);
        up.set_source("hil-jitter-ipc-peer");
        Some(up)
    }
}

/// The peer process (`hil-jitter ipc-peer`): answers until SIGTERM.
pub fn peer(rig: &str, wait: Wait, cpu: Option<usize>, priority: Option<i32>) -> Result<()> {
    let stop = hil_rt::shutdown::install().context("installing signal handlers")?;
    apply_current_thread(&RtRequest {
        lock_memory: priority.is_some(),
        cpu,
        priority,
        ..RtRequest::default()
    })
    .context("peer real-time setup")?;
    let ep = Endpoint::new(rig, "hil-jitter-ipc-peer")?;
    let link = IoLink::open_io(&ep)?;
    match wait {
        Wait::Busy => {
            // The raw round trip: the peer busy-polls through every period, no pacing.
            let policy = PollPolicy {
                wake_guard: None,
                spin_for: Duration::from_secs(3600),
                ..PollPolicy::default()
            };
            serve(&link, &mut Echo, stop, policy, monotonic_ns)?;
        }
        Wait::Event => {
            let ev = Events::open(&ep, "io", "daemon")?;
            let mut echo = Echo;
            while !stop.load(Ordering::Relaxed) {
                ev.wait(Duration::from_millis(100));
                while let Some(frame) = link.try_recv()? {
                    let now = monotonic_ns();
                    let answer = match frame.validate() {
                        Ok(()) => echo.handle(&frame, now),
                        Err(_) => echo.refused(&frame, now),
                    };
                    if let Some(mut up) = answer {
                        up.header.t_sent_ns = monotonic_ns();
                        let _ = link.send(&up);
                        ev.notify();
                    }
                }
            }
        }
    }
    Ok(())
}

/// Progress counters for the printing thread.
#[derive(Debug, Default)]
pub struct IpcProgress {
    /// Round trips done.
    pub done: AtomicU64,
    /// Answers lost.
    pub lost: AtomicU64,
    /// Largest round trip so far, ns.
    pub max_ns: AtomicU64,
    /// Measurement over.
    pub finished: AtomicBool,
}

/// Kills the peer on every way out.
struct PeerGuard(std::process::Child);

impl Drop for PeerGuard {
    fn drop(&mut self) {
        let pid = nix_pid(&self.0);
        // SIGTERM so the peer removes its iceoryx2 resources; SIGKILL if it hangs.
        // SAFETY: kill with a pid we own.
        unsafe { libc::kill(pid, libc::SIGTERM) };
        for _ in 0..200 {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn nix_pid(c: &std::process::Child) -> i32 {
    c.id() as i32
}

/// Runs one mode: starts the peer with `peer_cmd` (this program's `ipc-peer`, arguments
/// appended here), measures on the calling thread, stops the peer.
pub fn run(
    opts: &IpcOptions,
    mut peer_cmd: std::process::Command,
    stop: &'static AtomicBool,
    progress: Arc<IpcProgress>,
) -> Result<IpcRun> {
    let rig = format!("jitter-{}-{}", std::process::id(), opts.wait.name());
    let ep = Endpoint::new(&rig, "hil-jitter-ipc")?;
    let link = DaemonLink::open_daemon(&ep)?;
    let events = match opts.wait {
        Wait::Event => Some(Events::open(&ep, "daemon", "io")?),
        Wait::Busy => None,
    };
    peer_cmd
        .args(["--rig", &rig, "--wait", opts.wait.name()])
        .stdin(std::process::Stdio::null());
    if let Some(c) = opts.peer_cpu {
        peer_cmd.args(["--cpu", &c.to_string()]);
    }
    if let Some(p) = opts.peer_priority {
        peer_cmd.args(["--priority", &p.to_string()]);
    }
    let child = peer_cmd.spawn().context("starting the ipc peer")?;
    let mut peer = PeerGuard(child);
    let notify = |ev: &Option<Events>| {
        if let Some(e) = ev {
            e.notify()
        }
    };
    // Handshake: the peer answers a safe-output frame once its ports exist.
    let until = monotonic_ns() + 20_000_000_000;
    let mut seq = 0u64;
    'hello: loop {
        if let Some(status) = peer.0.try_wait()? {
            bail!("the ipc peer exited with {status} before answering");
        }
        if monotonic_ns() > until {
            bail!("the ipc peer did not answer within 20 s");
        }
        let now = monotonic_ns();
        link.send(&Downlink::new(
            DOWNLINK_SAFE,
            Header::new(seq, now, 0),
            &[0.0],
        ))?;
        notify(&events);
        seq += 1;
        std::thread::sleep(Duration::from_millis(10));
        while let Some(up) = link.try_recv()? {
            if up.kind == UPLINK_STATUS {
                break 'hello;
            }
        }
    }
    apply_current_thread(&opts.rt).context("real-time setup of the measuring thread")?;
    let mut begin = Downlink::new(DOWNLINK_BEGIN, Header::new(0, monotonic_ns(), 0), &[0.0]);
    begin.period_ns = opts.period_ns;
    link.send(&begin)?;
    notify(&events);
    let timeout_ns = (10 * opts.period_ns).max(2_000_000);
    let mut hist = LatencyHistogram::new();
    let mut lost = 0u64;
    let mut missed = 0u64;
    let mut interrupted = false;
    let mut clock = PeriodicClock::starting_now(opts.period_ns);
    for k in 0..opts.loops {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let deadline = clock.deadline();
        sleep_until(deadline);
        let t0 = monotonic_ns();
        link.send(&Downlink::new(
            DOWNLINK_SAMPLE,
            Header::new(k, t0, deadline),
            &[],
        ))?;
        notify(&events);
        let give_up = t0 + timeout_ns;
        let mut got = None;
        while got.is_none() {
            match link.try_recv()? {
                Some(up) if up.kind == UPLINK_SAMPLE && up.header.seq == k => {
                    got = Some(monotonic_ns())
                }
                Some(_) => {}
                None => {
                    let now = monotonic_ns();
                    if now > give_up {
                        break;
                    }
                    match &events {
                        Some(e) => e.wait(Duration::from_nanos(give_up - now)),
                        None => core::hint::spin_loop(),
                    }
                }
            }
        }
        match got {
            Some(t1) => hist.record(t1 - t0),
            None => lost += 1,
        }
        link.send(&Downlink::new(
            DOWNLINK_ACTUATE,
            Header::new(k, monotonic_ns(), deadline),
            &[0.0],
        ))?;
        notify(&events);
        clock.advance();
        missed += clock.skip_missed(monotonic_ns());
        progress.done.store(k + 1, Ordering::Relaxed);
        progress.lost.store(lost, Ordering::Relaxed);
        progress.max_ns.store(hist.inner().max(), Ordering::Relaxed);
    }
    progress.finished.store(true, Ordering::Release);
    // Outputs safe, as the daemon ends a run.
    let _ = link.send(&Downlink::new(
        DOWNLINK_SAFE,
        Header::new(opts.loops, monotonic_ns(), 0),
        &[0.0],
    ));
    notify(&events);
    drop(peer);
    Ok(IpcRun {
        wait: opts.wait,
        hist,
        lost,
        missed_deadlines: missed,
        interrupted,
    })
}
