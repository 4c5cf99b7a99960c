//! The long-lived daemon's threads:
//!
//! - the **cycle thread** (SCHED_FIFO, pinned to the real-time core, memory locked) owns
//!   the I/O link; between experiments it holds the outputs safe and watches the peer
//!   with a heartbeat, and during one it runs [`crate::cycle::run`] and nothing else;
//! - the **run thread** (ordinary, off the real-time core) prepares each run (its
//!   directory and recorder) before handing it over, and writes its results (summary,
//!   histograms, manifest, the recorder's last records) after it, so no disk work runs
//!   at real-time priority;
//! - the **telemetry thread** (ordinary, off the real-time core) takes the cycle's records
//!   from a wait-free ring and publishes them over iceoryx2.
//!
//! Nothing but atomics and the ring crosses threads during a run; runs are handed over
//! through channels while the cycle thread is idle.
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::Arc;
use std::time::Duration;

use hil_exchange::{
    telemetry_ring, DaemonLink, Endpoint, TelemetryFeed, TelemetryPublisher, TelemetryTap,
    TELEMETRY_RING,
};
use hil_rt::{RtApplied, RtRequest, TimerCalibration, WakeMode, WakePlan};
use shm_schema::*;

use crate::config::DaemonConfig;
use crate::cycle::{run, Monotonic, Observer, RunControl, RunOutcome};
use crate::experiment::{Mode, Prepared};
use crate::summary::{create_run_dir, RtState, RunSummary};
use hil_recorder::MANIFEST_FILE;
use hil_recorder::{Manifest, Pacer, Recording, RecordingOptions, RecordingStats, StartTime};

/// One experiment handed to the daemon.
pub struct Job {
    /// What to run.
    pub prepared: Prepared,
    /// Progress and stop flag, shared with the control side.
    pub control: Arc<RunControl>,
}

/// What the daemon hands back after a run.
pub struct Finished {
    /// The summary (already written to disk if `dir` is set).
    pub summary: RunSummary,
    /// Output directory, if writing succeeded.
    pub dir: Option<PathBuf>,
    /// Why writing failed, if it did.
    pub write_error: Option<String>,
    /// Where the summary was saved instead, when the run directory could not take it.
    pub fallback: Option<PathBuf>,
}

/// Peer state seen by the idle heartbeat, for status answers.
#[derive(Default)]
pub struct PeerWatch {
    /// CLOCK_MONOTONIC of the last answer from the I/O process, ns (0: never).
    pub last_answer_ns: AtomicU64,
    /// Its last status word.
    pub last_status: AtomicU32,
}

/// Handles of the running daemon threads.
pub struct CycleThread {
    /// Jobs in.
    pub jobs: Sender<Job>,
    /// Results out.
    pub finished: Receiver<Finished>,
    /// Peer state.
    pub peer: Arc<PeerWatch>,
    /// The timer measured at start-up, if `wake = "auto"` asked for it.
    pub calibration: Option<TimerCalibration>,
    /// The cycle thread.
    pub handle: std::thread::JoinHandle<anyhow::Result<()>>,
    /// The run and telemetry threads: both end once the cycle thread has and `jobs` is
    /// dropped. Joined at shutdown, so their iceoryx2 ports and nodes are closed rather
    /// than left to the next process as a dead node's: cleaning those up leaves a
    /// service's static file without its dynamic segment, which iceoryx2 then reports as
    /// `SystemInFlux` to every later process that opens the service.
    pub others: Vec<std::thread::JoinHandle<()>>,
}

/// A run as the cycle thread receives it: prepared, with its recorder already listening.
struct CycleJob {
    prepared: Prepared,
    control: Arc<RunControl>,
    pacer: Option<Pacer>,
}

/// A run as the cycle thread hands it back.
struct CycleDone {
    prepared: Prepared,
    outcome: RunOutcome,
    /// Telemetry records lost on the way to iceoryx2 during this run.
    telemetry_dropped: u64,
}

/// The cycle's telemetry output: into the ring without waiting in realtime mode; in
/// lockstep the cycle first lets the recorder (through the [`Pacer`]) and the ring catch up.
struct TelemetryOut<'a> {
    feed: &'a mut TelemetryFeed,
    pacer: Option<Pacer>,
}

impl Observer for TelemetryOut<'_> {
    #[inline]
    fn record(&mut self, rec: &shm_schema::Telemetry) {
        if let Some(p) = &self.pacer {
            p.wait_for_room(rec.header.seq);
            let mut tries = 0u32;
            // Lockstep only: virtual time can wait for the telemetry thread.
            while self.feed.room() == 0 && tries < 200_000 {
                std::thread::yield_now();
                tries += 1;
            }
        }
        self.feed.push(rec);
    }
}

/// Statistics of a recording that never happened: every record counts as lost.
fn failed_recording(outcome: &RunOutcome, why: String) -> Option<RecordingStats> {
    Some(RecordingStats {
        records_expected: outcome.cycles_done,
        records_lost: outcome.cycles_done,
        write_error: Some(why),
        ..Default::default()
    })
}

/// The real-time request the configuration asks for (`None` with `--no-rt`).
pub fn rt_request(cfg: &DaemonConfig, no_rt: bool) -> RtRequest {
    if no_rt {
        RtRequest {
            prefault_stack_bytes: cfg.realtime.prefault_stack_kib * 1024,
            ..Default::default()
        }
    } else {
        RtRequest {
            lock_memory: cfg.realtime.lock_memory,
            prefault_stack_bytes: cfg.realtime.prefault_stack_kib * 1024,
            prefault_heap_bytes: 0,
            priority: Some(cfg.realtime.priority),
            cpu: Some(cfg.realtime.cpu),
        }
    }
}

/// Wake-ups measured at start-up for `wake = "auto"`: 0.3 s at 100 µs, enough for a
/// 99.9th percentile.
const CALIBRATION_SAMPLES: u64 = 3000;
const CALIBRATION_PERIOD_NS: u64 = 100_000;

/// What the cycle thread reports once it is set up.
struct Ready {
    applied: RtApplied,
    calibration: Option<TimerCalibration>,
    cpu_dma_latency_us: Option<i32>,
}

/// Starts the daemon's threads. The cycle thread applies `rt` to itself before opening
/// anything; a refusal is returned here, before any experiment can run. Then the calling
/// thread (the control service) leaves the real-time core, so nothing it or the threads
/// it starts do runs there.
pub fn spawn_cycle_thread(
    cfg: DaemonConfig,
    rt: RtRequest,
    no_rt: bool,
    shutdown: &'static AtomicBool,
) -> anyhow::Result<CycleThread> {
    let (feed, tap) = telemetry_ring(TELEMETRY_RING);

    let (cycle_tx, cycle_rx) = mpsc::channel::<CycleJob>();
    let (done_tx, done_rx) = mpsc::channel::<CycleDone>();
    let (ready_tx, ready_rx) = mpsc::channel::<Result<Ready, String>>();
    let peer = Arc::new(PeerWatch::default());
    let peer2 = peer.clone();
    // The stack must hold the prefault region plus the cycle's own frames.
    let stack = rt.prefault_stack_bytes + 4 * 1024 * 1024;
    let cfg2 = cfg.clone();
    let handle = std::thread::Builder::new()
        .name("hil-cycle".into())
        .stack_size(stack)
        .spawn(move || {
            cycle_thread(
                cfg2, rt, no_rt, shutdown, feed, cycle_rx, done_tx, ready_tx, peer2,
            )
        })?;
    let ready = match ready_rx.recv() {
        Ok(Ok(r)) => r,
        Ok(Err(msg)) => {
            let _ = handle.join();
            return Err(anyhow::anyhow!(msg));
        }
        Err(_) => {
            return match handle.join() {
                Ok(Err(e)) => Err(e),
                _ => Err(anyhow::anyhow!("the cycle thread died during setup")),
            }
        }
    };
    let rt_state = RtState {
        priority: ready.applied.priority,
        cpu: ready.applied.cpu,
        memory_locked: ready.applied.memory_locked,
        cpu_dma_latency_us: ready.cpu_dma_latency_us,
        no_rt,
        wake: None,
        rt_throttle: hil_rt::setup::rt_throttle(),
        throttle_warning: None,
    };
    let calibration = ready.calibration;
    // The cycle thread is pinned now; everything else stays off its core.
    hil_rt::leave_rt_core(rt_state.cpu);
    let telemetry = spawn_telemetry_thread(&cfg.rig, tap, rt_state.cpu)?;
    let (jobs_tx, jobs_rx) = mpsc::channel::<Job>();
    let (fin_tx, fin_rx) = mpsc::channel::<Finished>();
    let runs = std::thread::Builder::new()
        .name("hil-runs".into())
        .spawn(move || {
            run_thread(
                cfg,
                rt_state,
                calibration,
                jobs_rx,
                cycle_tx,
                done_rx,
                fin_tx,
            )
        })?;
    Ok(CycleThread {
        jobs: jobs_tx,
        finished: fin_rx,
        peer,
        calibration,
        handle,
        others: vec![runs, telemetry],
    })
}

/// Publishes what the cycle puts into the ring, in batches. Polls every millisecond: at
/// 100 kHz that is 100 records a round, far below the ring's size, and a live view is
/// never more than a few milliseconds behind.
fn spawn_telemetry_thread(
    rig: &str,
    mut tap: TelemetryTap,
    rt_cpu: Option<usize>,
) -> anyhow::Result<std::thread::JoinHandle<()>> {
    let (ready_tx, ready_rx) = mpsc::channel::<Result<(), String>>();
    let rig = rig.to_owned();
    let handle = std::thread::Builder::new()
        .name("hil-telemetry".into())
        .spawn(move || {
            hil_rt::leave_rt_core(rt_cpu);
            let opened = Endpoint::new(&rig, "hil-daemon-telemetry")
                .and_then(|ep| TelemetryPublisher::open(&ep).map(|p| (ep, p)));
            let (_ep, mut publisher) = match opened {
                Ok(x) => {
                    let _ = ready_tx.send(Ok(()));
                    x
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(format!("telemetry: {e}")));
                    return;
                }
            };
            let mut rounds = 0u64;
            loop {
                // New subscribers (a recorder for the next run, a live view) are connected
                // here, never in the cycle.
                if rounds.is_multiple_of(64) {
                    publisher.connect();
                }
                rounds += 1;
                // Leave only when the cycle thread has dropped its feed: on a shutdown the
                // cycle still pushes its last record after the flag is set, and that record
                // is the recording's last row.
                if tap.forward(&mut publisher) == 0 && tap.feed_closed() {
                    return;
                }
                // One batch a round, not one record a wake-up: the core this runs on is
                // the I/O peer's.
                std::thread::sleep(Duration::from_millis(1));
            }
        })?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(handle),
        Ok(Err(e)) => Err(anyhow::anyhow!(e)),
        Err(_) => Err(anyhow::anyhow!("the telemetry thread died during setup")),
    }
}

/// Prepares runs, hands them to the cycle thread, and writes their results.
fn run_thread(
    cfg: DaemonConfig,
    rt_state: RtState,
    calibration: Option<TimerCalibration>,
    jobs: Receiver<Job>,
    cycle: Sender<CycleJob>,
    done: Receiver<CycleDone>,
    finished: Sender<Finished>,
) {
    // The I/O process announces its configuration on every BEGIN; the manifest keeps it.
    let mut io_config = Endpoint::new(&cfg.rig, "hil-daemon-runs")
        .and_then(|ep| hil_exchange::IoConfigSubscriber::open(&ep).map(|s| (ep, s)))
        .map_err(|e| {
            eprintln!("hil-daemon: manifests will lack the I/O process's configuration: {e}")
        })
        .ok();
    while let Ok(Job {
        mut prepared,
        control,
    }) = jobs.recv()
    {
        let exp = &prepared.experiment;
        let lockstep = exp.file.mode == Mode::Lockstep;
        let mut rt_used = rt_state.clone();
        if lockstep {
            // Lockstep spins flat out at normal priority (see the cycle thread).
            rt_used.priority = None;
        } else if !rt_used.no_rt {
            let plan = WakePlan::choose(
                cfg.realtime.wake,
                cfg.realtime.spin_us,
                exp.period_ns,
                calibration,
                rt_used.rt_throttle,
            );
            // The exchange keeps the thread busy too: a few µs per cycle.
            rt_used.throttle_warning =
                plan.throttle_warning(exp.period_ns, 5_000, rt_used.rt_throttle);
            if let Some(w) = &rt_used.throttle_warning {
                eprintln!("hil-daemon: warning: {w}");
            }
            prepared.wake_spin_ns = plan.spin_ns;
            rt_used.wake = Some(plan);
        } else if cfg.realtime.wake != WakeMode::Sleep {
            // Without real-time priority a spinning thread only competes with everything
            // else; the timer is as late as the machine makes it.
            let plan = WakePlan::choose(WakeMode::Sleep, None, exp.period_ns, None, None);
            rt_used.wake = Some(plan);
        }
        // The run directory and the recorder exist before the first cycle, so every
        // record has somewhere to go.
        let started = StartTime::now();
        let root = PathBuf::from(&cfg.output_dir);
        let dir = create_run_dir(&root, &prepared.experiment.file.name);
        if let Ok(d) = &dir {
            let _ = control.run_dir.set(d.clone());
        }
        let mut rec_error = None;
        let stop_run = control.clone();
        let recording = match (&dir, cfg.recording.enabled) {
            (Ok(d), true) => match Recording::start(RecordingOptions {
                rig: cfg.rig.clone(),
                dir: d.clone(),
                csv: cfg.recording.csv
                    && prepared.experiment.cycles <= cfg.recording.csv_max_cycles,
                progress_every: (cfg.recording.progress_s > 0.0)
                    .then(|| Duration::from_secs_f64(cfg.recording.progress_s)),
                avoid_cpu: rt_state.cpu,
                label: prepared.experiment.file.name.clone(),
                on_failure: Some(hil_recorder::FailureHook(Arc::new(move || {
                    stop_run.recording_failed.store(true, Ordering::SeqCst)
                }))),
                signals: prepared.experiment.file.recording.signals.clone(),
            }) {
                Ok(r) => Some(r),
                Err(e) => {
                    rec_error = Some(format!("the recorder did not start: {e}"));
                    None
                }
            },
            (Err(e), true) => {
                rec_error = Some(format!("creating the run directory: {e}"));
                None
            }
            _ => None,
        };
        // A run that was to be recorded and cannot be does not drive the stage.
        if rec_error.is_some() {
            control.recording_failed.store(true, Ordering::SeqCst);
        }
        // Realtime: publish and go on, a slow recorder loses records (counted) and the
        // loop never waits. Lockstep has no deadline, so it waits for the recorder.
        let pacer = if lockstep {
            recording.as_ref().map(Recording::pacer)
        } else {
            None
        };
        if let Some((_, s)) = io_config.as_mut() {
            s.forget();
        }
        if cycle
            .send(CycleJob {
                prepared,
                control,
                pacer,
            })
            .is_err()
        {
            return;
        }
        let Ok(CycleDone {
            prepared,
            outcome,
            telemetry_dropped,
        }) = done.recv()
        else {
            return;
        };
        let announced = io_config
            .as_mut()
            .and_then(|(_, s)| s.latest().map(io_config_json));
        let fin = write_results(
            &cfg,
            &prepared,
            &outcome,
            rt_used,
            telemetry_dropped,
            started,
            dir,
            recording,
            rec_error,
            announced,
        );
        if finished.send(fin).is_err() {
            return;
        }
    }
}

/// An announcement as the manifest keeps it: who, from where, the text, and its settings
/// parsed (TOML to JSON) so a reader need not parse TOML.
fn io_config_json(c: &shm_schema::IoConfig) -> serde_json::Value {
    match c.parts() {
        Some((source, origin, text)) => serde_json::json!({
            "source": source,
            "origin": origin,
            "settings": toml::from_str::<serde_json::Value>(text).ok(),
            "text": text,
        }),
        None => {
            serde_json::json!({ "unreadable": "the announcement's lengths or UTF-8 are wrong" })
        }
    }
}

/// Everything after the last cycle: the recorder's last records, the summary, the
/// histograms and the manifest. Runs on the run thread, never at real-time priority.
#[allow(clippy::too_many_arguments)]
fn write_results(
    cfg: &DaemonConfig,
    prepared: &Prepared,
    outcome: &RunOutcome,
    rt_used: RtState,
    telemetry_dropped: u64,
    started: StartTime,
    dir: std::io::Result<PathBuf>,
    recording: Option<Recording>,
    rec_error: Option<String>,
    io_config: Option<serde_json::Value>,
) -> Finished {
    let mut summary = RunSummary::new(&prepared.experiment, outcome, rt_used, telemetry_dropped);
    let stats = match recording.map(|r| r.finish(outcome.cycles_done)) {
        Some(Ok(st)) => Some(st),
        Some(Err(e)) => failed_recording(outcome, format!("recording failed: {e}")),
        None => rec_error.and_then(|e| failed_recording(outcome, e)),
    };
    if let Some(st) = &stats {
        summary.files.extend(st.files.iter().cloned());
        summary.files.push(MANIFEST_FILE.into());
    }
    summary.recording = stats;
    summary.apply_recording_failure();
    let written = dir.and_then(|d| {
        summary.write_in(outcome, &d)?;
        let mut manifest = Manifest::new(
            started,
            &cfg.rig,
            prepared.experiment.file.seed,
            serde_json::to_value(&prepared.experiment.file).unwrap_or_default(),
            &prepared.experiment.text,
            serde_json::to_value(cfg).unwrap_or_default(),
            summary.recording.clone().unwrap_or_default(),
            serde_json::to_value(&summary).unwrap_or_default(),
        );
        manifest.io_config = io_config;
        manifest.write(&d).map_err(std::io::Error::other)?;
        Ok(d)
    });
    let (dir, write_error) = match written {
        Ok(d) => (Some(d), None),
        Err(e) => (
            None,
            Some(format!("writing results under {}: {e}", cfg.output_dir)),
        ),
    };
    let (write_error, fallback) = match write_error {
        None => (None, None),
        Some(e) => match summary.write_fallback() {
            Ok(p) => (Some(e), Some(p)),
            Err(f) => (
                Some(format!(
                    "{e}; saving the summary under {} failed too: {f}",
                    crate::summary::fallback_dir().display()
                )),
                None,
            ),
        },
    };
    Finished {
        summary,
        dir,
        write_error,
        fallback,
    }
}

#[allow(clippy::too_many_arguments)]
fn cycle_thread(
    cfg: DaemonConfig,
    rt: RtRequest,
    no_rt: bool,
    shutdown: &'static AtomicBool,
    mut feed: TelemetryFeed,
    jobs: Receiver<CycleJob>,
    done: Sender<CycleDone>,
    ready: Sender<Result<Ready, String>>,
    peer: Arc<PeerWatch>,
) -> anyhow::Result<()> {
    let applied: RtApplied = match hil_rt::apply_current_thread(&rt) {
        Ok(a) => a,
        Err(e) => {
            let _ = ready.send(Err(format!(
                "real-time setup refused: {e}\n(start with --no-rt to run without real-time \
                 guarantees, e.g. for simulation only)"
            )));
            return Ok(());
        }
    };
    // Held for the thread's life; a refusal costs latency, not safety, so it is reported
    // and the daemon goes on.
    let cpu_latency = match (no_rt, cfg.realtime.cpu_dma_latency_us) {
        (false, Some(us)) => match hil_rt::setup::hold_cpu_latency(us) {
            Ok(guard) => Some(guard),
            Err(e) => {
                eprintln!(
                    "hil-daemon: cannot hold /dev/cpu_dma_latency at {us} µs ({e}); wake-up \
                     latency will be higher"
                );
                None
            }
        },
        _ => None,
    };
    // Measured here, as the cycle will run: same thread, core, priority and idle states.
    let calibration = (!no_rt && cfg.realtime.wake == WakeMode::Auto)
        .then(|| hil_rt::calibrate_timer(CALIBRATION_PERIOD_NS, CALIBRATION_SAMPLES));
    let setup = (|| -> anyhow::Result<_> {
        let ep = Endpoint::new(&cfg.rig, "hil-daemon")?;
        let link = DaemonLink::open_daemon(&ep)?;
        Ok((ep, link))
    })();
    let (_ep, mut link) = match setup {
        Ok(x) => x,
        Err(e) => {
            let _ = ready.send(Err(format!("{e:#}")));
            return Ok(());
        }
    };
    let _ = ready.send(Ok(Ready {
        applied: applied.clone(),
        calibration,
        cpu_dma_latency_us: cpu_latency
            .as_ref()
            .map(|_| cfg.realtime.cpu_dma_latency_us.unwrap_or(0)),
    }));

    let safe = cfg.idle.safe_output;
    let heartbeat = Duration::from_millis(cfg.idle.heartbeat_ms);
    let mut hb_seq = 0u64;
    let mut next_hb = 0u64;
    loop {
        // Idle: keep the outputs safe and watch the peer.
        let now = hil_rt::monotonic_ns();
        if now >= next_hb {
            hb_seq += 1;
            let _ = link.send(&Downlink::new(
                DOWNLINK_SAFE,
                Header::new(hb_seq, now, now),
                &[safe],
            ));
            next_hb = now + heartbeat.as_nanos() as u64;
        }
        while let Ok(Some(up)) = link.try_recv() {
            if up.validate().is_ok() {
                peer.last_answer_ns
                    .store(hil_rt::monotonic_ns(), Ordering::Relaxed);
                peer.last_status.store(up.status, Ordering::Relaxed);
            }
        }
        if shutdown.load(Ordering::Relaxed) {
            let _ = link.send(&Downlink::new(
                DOWNLINK_SAFE,
                Header::new(hb_seq + 1, hil_rt::monotonic_ns(), 0),
                &[safe],
            ));
            return Ok(());
        }
        let job = match jobs.recv_timeout(Duration::from_millis(5)) {
            Ok(job) => job,
            Err(mpsc::RecvTimeoutError::Timeout) => continue,
            Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(()),
        };
        let CycleJob {
            mut prepared,
            control,
            pacer,
        } = job;
        // Lockstep spins flat out: under SCHED_FIFO the kernel would throttle it (and
        // starve a simulator on the same core), and deadlines mean nothing there.
        let lockstep = prepared.experiment.file.mode == Mode::Lockstep;
        if lockstep && applied.priority.is_some() {
            let _ = hil_rt::set_current_thread_fifo(None);
        }
        let dropped_before = feed.counters().dropped();
        let mut obs = TelemetryOut {
            feed: &mut feed,
            pacer,
        };
        let outcome = run(
            &mut link,
            &mut prepared,
            &mut obs,
            &control,
            shutdown,
            &Monotonic,
        );
        if lockstep && applied.priority.is_some() {
            let _ = hil_rt::set_current_thread_fifo(applied.priority);
        }
        let telemetry_dropped = feed.counters().dropped() - dropped_before;
        if done
            .send(CycleDone {
                prepared,
                outcome,
                telemetry_dropped,
            })
            .is_err()
        {
            return Ok(());
        }
        next_hb = 0;
    }
}
