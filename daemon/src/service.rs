//! The long-lived daemon: a cycle thread (real-time, owns the I/O link) and the control
//! service (ordinary thread). Between experiments the cycle thread holds the outputs safe
//! and watches the I/O peer with a heartbeat; an experiment is handed over through a
//! channel while idle, so nothing but atomics crosses threads during a run.
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::Arc;
use std::time::Duration;

use hil_exchange::{DaemonLink, Endpoint, TelemetryPublisher};
use hil_rt::{RtApplied, RtRequest};
use shm_schema::*;

use crate::config::DaemonConfig;
use crate::cycle::{run, Monotonic, Observer, RunControl, RunOutcome};
use crate::experiment::{Mode, Prepared};
use crate::summary::{create_run_dir, RtState, RunSummary};
use hil_recorder::MANIFEST_FILE;
use hil_recorder::{Manifest, Pacer, Recording, RecordingOptions, RecordingStats, StartTime};

/// One experiment handed to the cycle thread.
pub struct Job {
    /// What to run.
    pub prepared: Prepared,
    /// Progress and stop flag, shared with the control side.
    pub control: Arc<RunControl>,
}

/// What the cycle thread hands back after a run.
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

/// Handles of a running cycle thread.
pub struct CycleThread {
    /// Jobs in.
    pub jobs: Sender<Job>,
    /// Results out.
    pub finished: Receiver<Finished>,
    /// Peer state.
    pub peer: Arc<PeerWatch>,
    /// The thread.
    pub handle: std::thread::JoinHandle<anyhow::Result<()>>,
}

/// The cycle's telemetry output: published without waiting in realtime mode; in lockstep
/// a [`Pacer`] first lets the recorder catch up.
struct TelemetryOut<'a> {
    publisher: &'a mut TelemetryPublisher,
    pacer: Option<Pacer>,
}

impl Observer for TelemetryOut<'_> {
    #[inline]
    fn record(&mut self, rec: &shm_schema::Telemetry) {
        if let Some(p) = &self.pacer {
            p.wait_for_room(rec.header.seq);
        }
        self.publisher.publish(rec);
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

/// Starts the cycle thread. It applies `rt` to itself before opening anything; a refusal
/// is returned here, before any experiment can run.
pub fn spawn_cycle_thread(
    cfg: DaemonConfig,
    rt: RtRequest,
    no_rt: bool,
    shutdown: &'static AtomicBool,
) -> anyhow::Result<CycleThread> {
    let (jobs_tx, jobs_rx) = mpsc::channel::<Job>();
    let (fin_tx, fin_rx) = mpsc::channel::<Finished>();
    let (ready_tx, ready_rx) = mpsc::channel::<Result<(), String>>();
    let peer = Arc::new(PeerWatch::default());
    let peer2 = peer.clone();
    // The stack must hold the prefault region plus the cycle's own frames.
    let stack = rt.prefault_stack_bytes + 4 * 1024 * 1024;
    let handle = std::thread::Builder::new()
        .name("hil-cycle".into())
        .stack_size(stack)
        .spawn(move || cycle_thread(cfg, rt, no_rt, shutdown, jobs_rx, fin_tx, ready_tx, peer2))?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(CycleThread {
            jobs: jobs_tx,
            finished: fin_rx,
            peer,
            handle,
        }),
        Ok(Err(msg)) => {
            let _ = handle.join();
            Err(anyhow::anyhow!(msg))
        }
        Err(_) => match handle.join() {
            Ok(Err(e)) => Err(e),
            _ => Err(anyhow::anyhow!("the cycle thread died during setup")),
        },
    }
}

fn set_fifo(priority: Option<i32>) {
    let (policy, prio) = match priority {
        Some(p) => (libc::SCHED_FIFO, p),
        None => (libc::SCHED_OTHER, 0),
    };
    let param = libc::sched_param {
        sched_priority: prio,
    };
    // SAFETY: valid pointer to a live sched_param; failure leaves the policy unchanged.
    unsafe { libc::pthread_setschedparam(libc::pthread_self(), policy, &param) };
}

#[allow(clippy::too_many_arguments)]
fn cycle_thread(
    cfg: DaemonConfig,
    rt: RtRequest,
    no_rt: bool,
    shutdown: &'static AtomicBool,
    jobs: Receiver<Job>,
    finished: Sender<Finished>,
    ready: Sender<Result<(), String>>,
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
    let rt_state = RtState {
        priority: applied.priority,
        cpu: applied.cpu,
        memory_locked: applied.memory_locked,
        cpu_dma_latency_us: cpu_latency
            .as_ref()
            .map(|_| cfg.realtime.cpu_dma_latency_us.unwrap_or(0)),
        no_rt,
    };
    let setup = (|| -> anyhow::Result<_> {
        let ep = Endpoint::new(&cfg.rig, "hil-daemon")?;
        let link = DaemonLink::open_daemon(&ep)?;
        let telemetry = TelemetryPublisher::open(&ep)?;
        Ok((ep, link, telemetry))
    })();
    let (_ep, mut link, mut telemetry) = match setup {
        Ok(x) => x,
        Err(e) => {
            let _ = ready.send(Err(format!("{e:#}")));
            return Ok(());
        }
    };
    let _ = ready.send(Ok(()));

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
        let Job {
            mut prepared,
            control,
        } = job;
        // Lockstep spins flat out: under SCHED_FIFO the kernel would throttle it (and
        // starve a simulator on the same core), and deadlines mean nothing there.
        let lockstep = prepared.experiment.file.mode == Mode::Lockstep;
        if lockstep && applied.priority.is_some() {
            set_fifo(None);
        }
        // Outside the cycle: the run directory and the recorder exist before the first
        // cycle, so every record has somewhere to go.
        let root = PathBuf::from(&cfg.output_dir);
        let started = StartTime::now();
        let dir = create_run_dir(&root, &prepared.experiment.file.name);
        let mut rec_error = None;
        let stop_run = control.clone();
        let recording = match (&dir, cfg.recording.enabled) {
            (Ok(d), true) => match Recording::start(RecordingOptions {
                rig: cfg.rig.clone(),
                dir: d.clone(),
                csv: cfg.recording.csv,
                progress_every: (cfg.recording.progress_s > 0.0)
                    .then(|| Duration::from_secs_f64(cfg.recording.progress_s)),
                avoid_cpu: applied.cpu,
                label: prepared.experiment.file.name.clone(),
                on_failure: Some(hil_recorder::FailureHook(Arc::new(move || {
                    stop_run.recording_failed.store(true, Ordering::SeqCst)
                }))),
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
        // The recorder's subscriber exists now: connect to it here, not in cycle 0.
        telemetry.connect();
        let pacer = if lockstep {
            recording.as_ref().map(Recording::pacer)
        } else {
            None
        };
        let mut obs = TelemetryOut {
            publisher: &mut telemetry,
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
            set_fifo(applied.priority);
        }
        let mut rt_used = rt_state.clone();
        if lockstep {
            rt_used.priority = None;
        }
        let mut summary =
            RunSummary::new(&prepared.experiment, &outcome, rt_used, telemetry.dropped());
        let stats = match recording.map(|r| r.finish(outcome.cycles_done)) {
            Some(Ok(st)) => Some(st),
            Some(Err(e)) => failed_recording(&outcome, format!("recording failed: {e}")),
            None => rec_error.and_then(|e| failed_recording(&outcome, e)),
        };
        if let Some(st) = &stats {
            summary.files.extend(st.files.iter().cloned());
            summary.files.push(MANIFEST_FILE.into());
        }
        summary.recording = stats;
        summary.apply_recording_failure();
        let written = dir.and_then(|d| {
            summary.write_in(&outcome, &d)?;
            let manifest = Manifest::new(
                started,
                &cfg.rig,
                prepared.experiment.file.seed,
                serde_json::to_value(&prepared.experiment.file).unwrap_or_default(),
                &prepared.experiment.text,
                serde_json::to_value(&cfg).unwrap_or_default(),
                summary.recording.clone().unwrap_or_default(),
                serde_json::to_value(&summary).unwrap_or_default(),
            );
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
        let _ = finished.send(Finished {
            summary,
            dir,
            write_error,
            fallback,
        });
        next_hb = 0;
    }
}
