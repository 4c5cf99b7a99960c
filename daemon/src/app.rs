//! The `hil-daemon` program (also `hil daemon`): the real-time loop of one rig. It lives
//! in the library so the `hil` client can run it as a child process of its own binary.
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use crate::config::{DaemonConfig, OnPeerLost, DEFAULT_DAEMON_CONFIG};
use crate::cycle::{EndReason, RunControl};
use crate::experiment::{Experiment, Mode};
use crate::service::{rt_request, spawn_cycle_thread, CycleThread, Finished, Job};
use crate::tuning::{ChangeRecord, Knobs, Mailbox, SetRequest};
use anyhow::{bail, Context, Result};
use clap::Parser;
use hil_exchange::{ControlServer, Endpoint};
use shm_schema::*;

/// Run the control loop of one rig: idle with safe outputs until an experiment is submitted
/// over the control service (`hil run`), run it, report, go idle again.
#[derive(Parser, Debug)]
#[command(name = "hil-daemon", version)]
struct Args {
    /// Daemon configuration (TOML); the built-in default if absent.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Rig name; overrides the file's (so does `HIL_RIG` in the environment, as for `hil`).
    #[arg(long, env = "HIL_RIG")]
    rig: Option<String>,
    /// Output directory; overrides the file's.
    #[arg(long)]
    output_dir: Option<String>,
    /// Run without SCHED_FIFO, pinning and memory locking (simulation, unprivileged users).
    #[arg(long)]
    no_rt: bool,
    /// Run this one experiment file and exit (status 2 if it ended in a fault).
    #[arg(long)]
    once: Option<PathBuf>,
    /// Log only the outcome line of each run, not its full report (for when the
    /// submitting client prints the report, as `hil demo` does).
    #[arg(long)]
    brief: bool,
}

/// Runs the program with `args` (program name first); returns the exit status.
pub fn main_from(args: Vec<std::ffi::OsString>) -> i32 {
    match real_main(args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("hil-daemon: {e:#}");
            1
        }
    }
}

fn real_main(args: Vec<std::ffi::OsString>) -> Result<i32> {
    let args = Args::parse_from(args);
    let (text, origin) = hil_exchange::config_text(args.config.as_deref(), DEFAULT_DAEMON_CONFIG)?;
    let mut cfg = DaemonConfig::parse(&text, &origin)?;
    if let Some(r) = args.rig {
        shm_schema::ServiceNames::new(&r)?;
        cfg.rig = r;
    }
    if let Some(d) = args.output_dir {
        cfg.output_dir = d;
    }
    let once = match &args.once {
        Some(p) => {
            let t = crate::experiment::read_experiment_file(p)?;
            let exp = Experiment::parse(&t, &p.display().to_string())?;
            cfg.output.admits(&exp.file.limits)?;
            Some(exp)
        }
        None => None,
    };
    let shutdown = hil_rt::shutdown::install().context("installing signal handlers")?;
    let rt = rt_request(&cfg, args.no_rt);
    if !args.no_rt {
        let missing = hil_rt::probe(&rt);
        if !missing.is_empty() {
            let list: Vec<String> = missing.iter().map(|m| format!("  - {m}")).collect();
            bail!(
                "refusing to start without real-time guarantees:\n{}\nGrant them (run as root, \
                 or LimitRTPRIO/LimitMEMLOCK/AmbientCapabilities=CAP_SYS_NICE CAP_IPC_LOCK in \
                 the unit) or pass --no-rt.",
                list.join("\n")
            );
        }
    }
    let cycle = spawn_cycle_thread(cfg.clone(), rt, args.no_rt, shutdown)?;
    eprintln!(
        "hil-daemon: rig {:?}, {}; outputs at {} while idle",
        cfg.rig,
        if args.no_rt {
            "no real-time (--no-rt)".to_owned()
        } else {
            format!(
                "SCHED_FIFO {} on core {}, memory locked: {}",
                cfg.realtime.priority, cfg.realtime.cpu, cfg.realtime.lock_memory
            )
        },
        cfg.idle.safe_output
    );
    let code = match once {
        Some(exp) => run_once(&cfg, &cycle, exp)?,
        None => serve(&cfg, &cycle, shutdown, args.brief)?,
    };
    shutdown.store(true, Ordering::SeqCst);
    let CycleThread {
        handle,
        jobs,
        others,
        ..
    } = cycle;
    drop(jobs);
    let cycle_result = handle.join();
    for t in others {
        let _ = t.join();
    }
    match cycle_result {
        Ok(r) => r?,
        Err(_) => bail!("the cycle thread panicked"),
    }
    Ok(code)
}

fn report(fin: &Finished, brief: bool) {
    let text = fin.summary.report();
    if brief {
        eprintln!("hil-daemon: {}", text.lines().next().unwrap_or(""));
    } else {
        eprintln!("{text}");
    }
    match (&fin.dir, &fin.write_error) {
        (Some(d), None) => eprintln!("results written to {}", d.display()),
        (_, Some(e)) => eprintln!("hil-daemon: {e}"),
        _ => {}
    }
    if let Some(f) = &fin.fallback {
        eprintln!("hil-daemon: summary saved at {}", f.display());
    }
}

fn exit_code(fin: &Finished) -> i32 {
    if fin.summary.fault {
        2
    } else if fin.write_error.is_some() {
        1
    } else {
        0
    }
}

/// Running out of disk mid-run would lose the end of the experiment: refuse up front.
fn check_recording_space(cfg: &DaemonConfig, exp: &Experiment) -> Result<(), String> {
    if !cfg.recording.enabled {
        return Ok(());
    }
    let root = PathBuf::from(&cfg.output_dir);
    std::fs::create_dir_all(&root).map_err(|e| format!("creating {}: {e}", root.display()))?;
    hil_recorder::disk::check_space(
        &root,
        exp.cycles,
        cfg.recording.csv,
        exp.file.recording.signals.len(),
    )
    .map_err(|e| e.to_string())
}

fn run_once(cfg: &DaemonConfig, cycle: &CycleThread, exp: Experiment) -> Result<i32> {
    check_recording_space(cfg, &exp).map_err(|e| anyhow::anyhow!(e))?;
    let prepared = exp.prepare()?;
    cycle
        .jobs
        .send(Job {
            prepared,
            control: Arc::new(RunControl::default()),
        })
        .map_err(|_| anyhow::anyhow!("the cycle thread is gone"))?;
    let fin = cycle.finished.recv().context("the cycle thread is gone")?;
    report(&fin, false);
    println!("{}", summary_answer(&fin));
    Ok(exit_code(&fin))
}

/// Finished runs kept for their clients: a client polling a run that ended may find
/// another run already started and ended meanwhile.
const KEEP_FINISHED: usize = 16;

struct Running {
    control: Arc<RunControl>,
    total: u64,
    name: String,
    id: u64,
    mode: Mode,
    rate_hz: f64,
    /// Where changes go to the cycle, and come back applied.
    mailbox: Mailbox,
    /// What may change, with the values as last applied.
    knobs: Knobs,
    /// The changes applied so far, by their mailbox ids.
    changes: Vec<(u64, ChangeRecord)>,
}

impl Running {
    /// Takes in what the cycle applied since the last look.
    fn drain_changes(&mut self) {
        for a in self.mailbox.applied() {
            self.knobs.note(&a);
            self.changes.push((a.change.id, ChangeRecord::from(&a)));
        }
    }
}

struct ServiceState {
    running: Option<Running>,
    /// Recent runs by id, oldest first.
    done: VecDeque<(u64, Finished)>,
    /// Id of the next run. Seeded from the wall clock so ids do not repeat across daemon
    /// restarts: a client waiting on a run of a daemon that restarted is told so.
    next_id: u64,
}

impl ServiceState {
    fn new(next_id: u64) -> Self {
        Self {
            running: None,
            done: VecDeque::new(),
            next_id,
        }
    }

    /// The running run has ended: it moves to the kept list, the oldest beyond
    /// [`KEEP_FINISHED`] drops out.
    fn drain_changes(&mut self) {
        if let Some(r) = self.running.as_mut() {
            r.drain_changes();
        }
    }

    fn finish(&mut self, fin: Finished) {
        let id = self.running.take().map_or(0, |r| r.id);
        self.done.push_back((id, fin));
        while self.done.len() > KEEP_FINISHED {
            self.done.pop_front();
        }
    }
}

fn serve(
    cfg: &DaemonConfig,
    cycle: &CycleThread,
    shutdown: &'static std::sync::atomic::AtomicBool,
    brief: bool,
) -> Result<i32> {
    let ep = Endpoint::new(&cfg.rig, "hil-daemon-control")?;
    let server = ControlServer::open(&ep)?;
    let mut st = ServiceState::new(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(1, |d| d.as_millis() as u64)
            .max(1),
    );
    let mut exit_code = 0;
    loop {
        if let Ok(fin) = cycle.finished.try_recv() {
            report(&fin, brief);
            let peer_lost = matches!(fin.summary.end, EndReason::PeerLost(_));
            st.finish(fin);
            if peer_lost && cfg.on_peer_lost == OnPeerLost::Exit {
                eprintln!("hil-daemon: I/O peer lost and on_peer_lost = \"exit\": exiting");
                exit_code = 3;
                // Let a waiting client collect the summary first.
                let until = std::time::Instant::now() + Duration::from_secs(2);
                while std::time::Instant::now() < until {
                    server.serve(|req, ans| handle(req, ans, &mut st, cycle, cfg))?;
                    std::thread::sleep(Duration::from_millis(5));
                }
                break;
            }
        }
        st.drain_changes();
        server.serve(|req, ans| handle(req, ans, &mut st, cycle, cfg))?;
        if shutdown.load(Ordering::Relaxed) && st.running.is_none() {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(exit_code)
}

/// The JSON a client gets for a finished run: the summary, where it was written (or why
/// not), and never more than one answer holds. The experiment text is dropped first if
/// it must be (it is in the run directory), so the rest always parses.
fn summary_answer(fin: &Finished) -> String {
    let mut v = serde_json::to_value(&fin.summary).unwrap_or_default();
    if let Some(d) = &fin.dir {
        v["output_dir"] = serde_json::Value::String(d.display().to_string());
    }
    if let Some(e) = &fin.write_error {
        v["write_error"] = serde_json::Value::String(e.clone());
    }
    if let Some(f) = &fin.fallback {
        v["summary_saved_at"] = serde_json::Value::String(f.display().to_string());
    }
    let text = v.to_string();
    if text.len() <= MAX_ANSWER_BYTES {
        return text;
    }
    v["experiment_text"] = serde_json::Value::String(String::new());
    v.to_string()
}

/// Validates, checks and starts `text` in one step, so no other client's request can
/// come between the experiment it sent and the run it is told about.
fn submit(
    text: &str,
    st: &mut ServiceState,
    cycle: &CycleThread,
    cfg: &DaemonConfig,
) -> Result<(u64, String), String> {
    let exp = Experiment::parse(text, "experiment").map_err(|e| e.to_string())?;
    let name = exp.file.name.clone();
    let refused = |why: String| format!("experiment {name:?} refused: {why}");
    if let Some(r) = &st.running {
        return Err(refused(format!(
            "{:?} (run {}) is running; submit again when it has ended",
            r.name, r.id
        )));
    }
    cfg.output
        .admits(&exp.file.limits)
        .map_err(|e| refused(e.to_string()))?;
    check_recording_space(cfg, &exp).map_err(refused)?;
    let mut prepared = exp.prepare().map_err(|e| refused(e.to_string()))?;
    let Some(mailbox) = prepared.mailbox.take() else {
        return Err(refused("its changes' mailbox was taken".into()));
    };
    let knobs = prepared.knobs.clone();
    let control = Arc::new(RunControl::default());
    let total = exp.cycles;
    cycle
        .jobs
        .send(Job {
            prepared,
            control: control.clone(),
        })
        .map_err(|_| refused("the cycle thread is gone".into()))?;
    let id = st.next_id;
    st.next_id += 1;
    st.running = Some(Running {
        control,
        total,
        name: name.clone(),
        id,
        mode: exp.file.mode,
        rate_hz: exp.file.rate_hz,
        mailbox,
        knobs,
        changes: Vec::new(),
    });
    Ok((
        id,
        format!(
            "started {name} as run {id}: {total} cycles at {} Hz ({:?})",
            exp.file.rate_hz, exp.file.mode
        ),
    ))
}

/// How long a change for the next cycles is waited for before the answer says it is
/// still on its way (a run that ends first never applies it: its summary says so).
const SET_WAIT: Duration = Duration::from_secs(2);

/// Checks a change as the experiment file's value would be, sends it to the cycle and
/// answers (JSON) with the cycle k it took effect at, or that it waits for a later cycle.
fn set(text: &str, st: &mut ServiceState, about: u64) -> Result<String, String> {
    let req: SetRequest = serde_json::from_str(text).map_err(|e| {
        format!(
            "bad change request ({e}); send {{\"name\": \"kp\", \"value\": 1.5}}, \
             optionally with \"at_cycle\" and \"who\""
        )
    })?;
    let r = match st.running.as_mut() {
        Some(r) if about == 0 || about == r.id => r,
        Some(r) => return Err(format!("run {about} is not running (run {} is)", r.id)),
        None => return Err("nothing is running: a change applies to a running experiment".into()),
    };
    r.drain_changes();
    let done = r.control.cycles_done.load(Ordering::Relaxed);
    if let Some(at) = req.at_cycle {
        if at >= r.total {
            return Err(format!(
                "at_cycle = {at} is beyond the run's {} cycles",
                r.total
            ));
        }
        if at < done {
            return Err(format!(
                "at_cycle = {at} has passed: the run is at cycle {done}"
            ));
        }
    }
    let who = req.who.as_deref().unwrap_or("a control client");
    let change = r
        .knobs
        .change(&req.name, req.value, who, req.at_cycle.unwrap_or(0))?;
    let old = r
        .knobs
        .list()
        .iter()
        .find(|k| k.name == req.name)
        .map_or(f64::NAN, |k| k.value);
    let id = r.mailbox.send(change)?;
    let until = std::time::Instant::now() + SET_WAIT;
    loop {
        r.drain_changes();
        if let Some((_, c)) = r.changes.iter().rev().find(|c| c.0 == id) {
            return Ok(serde_json::json!({
                "name": c.name, "old": c.old, "new": c.new, "k": c.k, "run_id": r.id, "change": id,
            })
            .to_string());
        }
        if std::time::Instant::now() >= until {
            return Ok(serde_json::json!({
                "name": req.name, "old": old, "new": req.value, "k": req.at_cycle,
                "run_id": r.id, "change": id, "pending": true,
            })
            .to_string());
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}

fn handle(
    req: &ControlRequest,
    ans: &mut ControlAnswer,
    st: &mut ServiceState,
    cycle: &CycleThread,
    cfg: &DaemonConfig,
) {
    let refuse = |ans: &mut ControlAnswer, msg: &str| {
        ans.code = ANSWER_REFUSED;
        ans.set_text_lossy(msg);
    };
    let text = match req.validated_text() {
        Ok(t) => t,
        Err(e) => return refuse(ans, &format!("bad request: {e}")),
    };
    let about = req.run_id;
    match req.command {
        CONTROL_SUBMIT => match submit(text, st, cycle, cfg) {
            Ok((id, msg)) => {
                ans.run_id = id;
                ans.set_text_lossy(&msg);
            }
            Err(msg) => return refuse(ans, &msg),
        },
        CONTROL_STOP => match &st.running {
            Some(r) if about == 0 || about == r.id => {
                r.control.stop.store(true, Ordering::SeqCst);
                ans.set_text_lossy("stop requested");
            }
            // A client stopping its own run must not stop the next one.
            Some(r) => {
                return refuse(
                    ans,
                    &format!("run {about} is not running (run {} is)", r.id),
                )
            }
            None => return refuse(ans, "nothing is running"),
        },
        CONTROL_SET => match set(text, st, about) {
            Ok(msg) => ans.set_text_lossy(&msg),
            Err(msg) => return refuse(ans, &msg),
        },
        CONTROL_SHUTDOWN => {
            if let Some(r) = &st.running {
                r.control.stop.store(true, Ordering::SeqCst);
            }
            hil_rt::shutdown::flag().store(true, Ordering::SeqCst);
            ans.set_text_lossy("shutting down");
        }
        _ => {}
    }
    // Every answer carries the state: of the run asked about, else of the current or
    // last run.
    let running = st.running.as_ref().filter(|r| about == 0 || r.id == about);
    let finished = match (running, about) {
        (Some(_), _) => None,
        (None, 0) => st.done.back(),
        (None, id) => st.done.iter().find(|(i, _)| *i == id),
    };
    if let Some(r) = running {
        let c = &r.control;
        ans.run_id = r.id;
        ans.state = STATE_RUNNING;
        ans.cycles_done = c.cycles_done.load(Ordering::Relaxed);
        ans.cycles_total = r.total;
        ans.missed_samples = c.missed_samples.load(Ordering::Relaxed);
        ans.overruns = c.overruns.load(Ordering::Relaxed);
        if req.command == CONTROL_STATUS {
            // The idle heartbeat pauses during a run; its "last answer" would be stale.
            ans.set_text_lossy(
                &serde_json::json!({
                    "running": r.name,
                    "run_id": r.id,
                    "mode": r.mode,
                    "rate_hz": r.rate_hz,
                    "parameters": r.knobs.list(),
                    "io_source": c.io_source.get(),
                    "output_dir": c.run_dir.get(),
                    "changes": r.changes.iter().map(|c| &c.1).collect::<Vec<_>>(),
                })
                .to_string(),
            );
        }
    } else if let Some((id, fin)) = finished {
        let s = &fin.summary;
        ans.run_id = *id;
        ans.state = if s.fault || fin.write_error.is_some() {
            STATE_FAULTED
        } else {
            STATE_FINISHED
        };
        ans.cycles_done = s.cycles_done;
        ans.cycles_total = s.cycles_planned;
        ans.missed_samples = s.missed_samples;
        ans.overruns = s.overruns;
        if req.command == CONTROL_STATUS {
            ans.set_text_lossy(&summary_answer(fin));
        }
    } else if about != 0 && req.command == CONTROL_STATUS {
        return refuse(
            ans,
            &format!(
                "run {about} is not known to this daemon (it ended long ago, or the daemon \
                 restarted)"
            ),
        );
    } else {
        ans.state = STATE_IDLE;
    }
    if req.command == CONTROL_STATUS && ans.len == 0 {
        // No summary to report: say whether the I/O peer answers the idle heartbeat.
        let last = cycle.peer.last_answer_ns.load(Ordering::Relaxed);
        let peer = if last == 0 {
            serde_json::Value::Null
        } else {
            let ago_ms = hil_rt::monotonic_ns().saturating_sub(last) as f64 * 1e-6;
            serde_json::json!({
                "last_answer_ms_ago": ago_ms,
                "status": cycle.peer.last_status.load(Ordering::Relaxed),
            })
        };
        ans.set_text_lossy(&serde_json::json!({ "io_peer": peer }).to_string());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_summary_always_fits_its_answer_and_parses() {
        let mut s = crate::summary::tests::summary(Default::default());
        // Escaping can double a 16 KiB experiment text past the answer's 32 KiB.
        s.experiment_text = "\"\n".repeat(MAX_EXPERIMENT_BYTES / 2);
        let fin = Finished {
            summary: s,
            dir: None,
            write_error: Some("disk full".into()),
            fallback: Some(PathBuf::from("/x/y.summary.json")),
        };
        let text = summary_answer(&fin);
        assert!(text.len() <= MAX_ANSWER_BYTES, "{}", text.len());
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["write_error"], "disk full");
        assert_eq!(v["summary_saved_at"], "/x/y.summary.json");
        let back: crate::summary::RunSummary = serde_json::from_value(v).unwrap();
        assert!(back.tracking.max_abs_error.is_nan());
    }

    /// The control side without threads: jobs land in a channel the test reads, and the
    /// end of a run is whatever the test hands to [`ServiceState::finish`].
    struct Rig {
        st: ServiceState,
        cycle: CycleThread,
        jobs: std::sync::mpsc::Receiver<Job>,
        cfg: DaemonConfig,
        seq: u64,
    }

    impl Rig {
        fn new() -> Self {
            let (jobs_tx, jobs) = std::sync::mpsc::channel();
            let (_fin_tx, finished) = std::sync::mpsc::channel();
            let mut cfg = DaemonConfig::parse(crate::config::DEFAULT_DAEMON_CONFIG, "t").unwrap();
            cfg.recording.enabled = false;
            Self {
                st: ServiceState::new(100),
                cycle: CycleThread {
                    jobs: jobs_tx,
                    finished,
                    peer: Arc::new(crate::service::PeerWatch::default()),
                    calibration: None,
                    handle: std::thread::spawn(|| Ok(())),
                    others: Vec::new(),
                },
                jobs,
                cfg,
                seq: 0,
            }
        }

        fn ask(&mut self, command: u32, run_id: u64, text: &str) -> ControlAnswer {
            self.seq += 1;
            let mut req = ControlRequest::new(self.seq, command, run_id);
            req.set_text(text).unwrap();
            let mut ans = ControlAnswer::empty(self.seq);
            handle(&req, &mut ans, &mut self.st, &self.cycle, &self.cfg);
            ans
        }

        fn text(ans: &ControlAnswer) -> String {
            ans.validated_text().unwrap().to_owned()
        }
    }

    fn experiment(name: &str) -> String {
        crate::experiment::DEFAULT_EXPERIMENT.replacen("name = \"", &format!("name = \"{name}"), 1)
    }

    fn finished(name: &str) -> Finished {
        let mut s = crate::summary::tests::summary(Default::default());
        s.experiment = name.into();
        Finished {
            summary: s,
            dir: Some(PathBuf::from("/runs/x")),
            write_error: None,
            fallback: None,
        }
    }

    #[test]
    fn a_change_is_checked_sent_to_the_cycle_and_answered_with_its_cycle() {
        let mut rig = Rig::new();
        let a = rig.ask(CONTROL_SET, 0, r#"{"name": "kp", "value": 1}"#);
        assert_eq!(a.code, ANSWER_REFUSED);
        assert!(
            Rig::text(&a).starts_with("nothing is running"),
            "{}",
            Rig::text(&a)
        );
        let a = rig.ask(CONTROL_SUBMIT, 0, &experiment("tuned-"));
        assert_eq!(a.code, ANSWER_OK, "{}", Rig::text(&a));
        let job = rig.jobs.try_recv().unwrap();
        // A stand-in for the cycle: takes changes at each boundary, as the real one does.
        let control = job.control.clone();
        let cycle = std::thread::spawn(move || {
            let mut p = job.prepared;
            let mut k = 0;
            while !job.control.stop.load(Ordering::Relaxed) {
                p.inbox
                    .apply(k, k as f64 * 5e-6, &mut *p.controller, &mut p.reference);
                k += 1;
                job.control.cycles_done.store(k, Ordering::Relaxed);
                std::thread::sleep(Duration::from_micros(50));
            }
            p.inbox.records()
        });
        let a = rig.ask(
            CONTROL_SET,
            0,
            r#"{"name": "kp", "value": 1.5, "who": "test"}"#,
        );
        assert_eq!(a.code, ANSWER_OK, "{}", Rig::text(&a));
        let v: serde_json::Value = serde_json::from_str(&Rig::text(&a)).unwrap();
        assert_eq!(
            (v["old"].as_f64(), v["new"].as_f64()),
            (Some(3.0), Some(1.5))
        );
        let k = v["k"].as_u64().unwrap();
        assert!(v.get("pending").is_none(), "{v}");

        for (req, why) in [
            (
                r#"{"name": "kp", "value": -2}"#,
                "kp = -2 refused: must be finite and >= 0",
            ),
            (
                r#"{"name": "mu", "value": 1}"#,
                "\"mu\" is not a number this run can change",
            ),
            (r#"{"name": "kp"}"#, "bad change request"),
            (
                r#"{"name": "kp", "value": 1, "at_cycle": 0}"#,
                "has passed: the run is at",
            ),
            (
                r#"{"name": "kp", "value": 1, "at_cycle": 99999999}"#,
                "beyond the run's",
            ),
            (
                r#"{"name": "reference.frequency", "value": 1e6}"#,
                "beyond Nyquist",
            ),
            ("kp=1", "bad change request"),
        ] {
            let a = rig.ask(CONTROL_SET, 0, req);
            assert_eq!(a.code, ANSWER_REFUSED, "{req}");
            assert!(Rig::text(&a).contains(why), "{req}: {}", Rig::text(&a));
        }
        let a = rig.ask(CONTROL_STATUS, 0, "");
        let v: serde_json::Value = serde_json::from_str(&Rig::text(&a)).unwrap();
        let kp = &v["parameters"][0];
        assert_eq!(
            (kp["name"].as_str(), kp["value"].as_f64()),
            (Some("kp"), Some(1.5))
        );
        assert_eq!(kp["range"], ">= 0");
        assert_eq!(v["changes"][0]["k"].as_u64(), Some(k));
        assert_eq!(v["changes"][0]["who"], "test");
        assert_eq!(v["mode"], "lockstep");

        control.stop.store(true, Ordering::SeqCst);
        let log = cycle.join().unwrap();
        assert_eq!(log.len(), 1);
        assert_eq!((log[0].k, log[0].new), (k, 1.5));
    }

    #[test]
    fn idle_submit_run_stop_finish_and_a_second_run() {
        let mut rig = Rig::new();
        let a = rig.ask(CONTROL_STATUS, 0, "");
        assert_eq!((a.code, a.state), (ANSWER_OK, STATE_IDLE));
        assert!(Rig::text(&a).contains("io_peer"), "{}", Rig::text(&a));

        let a = rig.ask(CONTROL_SUBMIT, 0, &experiment("first-"));
        assert_eq!(a.code, ANSWER_OK, "{}", Rig::text(&a));
        let first = a.run_id;
        assert_eq!(a.state, STATE_RUNNING);
        let job = rig
            .jobs
            .try_recv()
            .expect("the job went to the cycle thread");
        assert!(job.prepared.experiment.file.name.starts_with("first-"));

        // While it runs: a second submission is refused naming both, status names the run.
        let a = rig.ask(CONTROL_SUBMIT, 0, &experiment("second-"));
        assert_eq!(a.code, ANSWER_REFUSED);
        let t = Rig::text(&a);
        assert!(
            t.contains("refused") && t.contains("first-") && t.contains("second-"),
            "{t}"
        );
        assert!(
            rig.jobs.try_recv().is_err(),
            "a refused run never reaches the cycle"
        );
        let a = rig.ask(CONTROL_STATUS, 0, "");
        assert_eq!((a.state, a.run_id), (STATE_RUNNING, first));
        assert!(Rig::text(&a).contains("first-"));

        // A stop for another run is refused; one for this run reaches its flag.
        let a = rig.ask(CONTROL_STOP, first + 7, "");
        assert_eq!(a.code, ANSWER_REFUSED);
        assert!(!job.control.stop.load(Ordering::SeqCst));
        let a = rig.ask(CONTROL_STOP, first, "");
        assert_eq!(a.code, ANSWER_OK);
        assert!(job.control.stop.load(Ordering::SeqCst));

        // The run ends: status of it gives its summary and where it went.
        rig.st.finish(finished("first-x"));
        let a = rig.ask(CONTROL_STATUS, first, "");
        assert_eq!(
            (a.code, a.state, a.run_id),
            (ANSWER_OK, STATE_FINISHED, first)
        );
        let v: serde_json::Value = serde_json::from_str(&Rig::text(&a)).unwrap();
        assert_eq!(v["output_dir"], "/runs/x");
        let a = rig.ask(CONTROL_STOP, 0, "");
        assert_eq!(a.code, ANSWER_REFUSED, "nothing is running");

        // A second run gets a new id; the first stays answerable.
        let a = rig.ask(CONTROL_SUBMIT, 0, &experiment("second-"));
        assert_eq!(a.code, ANSWER_OK, "{}", Rig::text(&a));
        assert_eq!(a.run_id, first + 1);
        let a = rig.ask(CONTROL_STATUS, first, "");
        assert_eq!(a.state, STATE_FINISHED);
    }

    #[test]
    fn unknown_runs_bad_experiments_and_faulted_runs_answer_in_words() {
        let mut rig = Rig::new();
        let a = rig.ask(CONTROL_STATUS, 12345, "");
        assert_eq!(a.code, ANSWER_REFUSED);
        assert!(Rig::text(&a).contains("not known to this daemon"));
        let a = rig.ask(CONTROL_SUBMIT, 0, "name = \"x\"\nrate_hz = -1.0");
        assert_eq!(a.code, ANSWER_REFUSED);
        assert!(rig.jobs.try_recv().is_err());
        let a = rig.ask(CONTROL_SUBMIT, 0, &experiment("f-"));
        let id = a.run_id;
        let mut fin = finished("f-");
        fin.summary.fault = true;
        rig.st.finish(fin);
        assert_eq!(rig.ask(CONTROL_STATUS, id, "").state, STATE_FAULTED);
        // Only the last KEEP_FINISHED runs stay answerable.
        for k in 0..KEEP_FINISHED {
            rig.ask(CONTROL_SUBMIT, 0, &experiment(&format!("r{k}-")));
            rig.st.finish(finished("r"));
        }
        assert_eq!(rig.ask(CONTROL_STATUS, id, "").code, ANSWER_REFUSED);
    }
}
