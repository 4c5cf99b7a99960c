//! The `hil-daemon` program (also `hil daemon`): the real-time loop of one rig. It lives
//! in the library so the `hil` client can run it as a child process of its own binary.
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use crate::config::{DaemonConfig, OnPeerLost, DEFAULT_DAEMON_CONFIG};
use crate::cycle::{EndReason, RunControl};
use crate::experiment::Experiment;
use crate::service::{rt_request, spawn_cycle_thread, CycleThread, Finished, Job};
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
    /// Rig name; overrides the file's.
    #[arg(long)]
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
    let (text, origin) = match &args.config {
        Some(p) => (
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
            p.display().to_string(),
        ),
        None => (
            DEFAULT_DAEMON_CONFIG.to_owned(),
            "built-in default".to_owned(),
        ),
    };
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
            let t =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            Some(Experiment::parse(&t, &p.display().to_string())?)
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
    let CycleThread { handle, jobs, .. } = cycle;
    drop(jobs);
    match handle.join() {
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
        (Some(d), _) => eprintln!("results written to {}", d.display()),
        (None, Some(e)) => eprintln!("hil-daemon: {e}"),
        _ => {}
    }
}

fn exit_code(fin: &Finished) -> i32 {
    if fin.write_error.is_some() {
        1
    } else if fin.summary.fault {
        2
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
    hil_recorder::disk::check_space(&root, exp.cycles, cfg.recording.csv).map_err(|e| e.to_string())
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
    println!("{}", serde_json::to_string(&fin.summary)?);
    Ok(exit_code(&fin))
}

struct ServiceState {
    loaded: Option<Experiment>,
    running: Option<(Arc<RunControl>, u64, String)>,
    last: Option<Finished>,
}

fn serve(
    cfg: &DaemonConfig,
    cycle: &CycleThread,
    shutdown: &'static std::sync::atomic::AtomicBool,
    brief: bool,
) -> Result<i32> {
    let ep = Endpoint::new(&cfg.rig, "hil-daemon-control")?;
    let server = ControlServer::open(&ep)?;
    let mut st = ServiceState {
        loaded: None,
        running: None,
        last: None,
    };
    let mut exit_code = 0;
    loop {
        if let Ok(fin) = cycle.finished.try_recv() {
            report(&fin, brief);
            let peer_lost = matches!(fin.summary.end, EndReason::PeerLost(_));
            st.running = None;
            st.last = Some(fin);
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
        server.serve(|req, ans| handle(req, ans, &mut st, cycle, cfg))?;
        if shutdown.load(Ordering::Relaxed) && st.running.is_none() {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(exit_code)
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
    match req.command {
        CONTROL_LOAD => {
            if st.running.is_some() {
                return refuse(ans, "an experiment is running; stop it first");
            }
            match Experiment::parse(text, "experiment") {
                Ok(exp) => {
                    ans.set_text_lossy(&format!(
                        "loaded {}: {} cycles at {} Hz ({:?})",
                        exp.file.name, exp.cycles, exp.file.rate_hz, exp.file.mode
                    ));
                    st.loaded = Some(exp);
                }
                Err(e) => return refuse(ans, &e.to_string()),
            }
        }
        CONTROL_START => {
            if st.running.is_some() {
                return refuse(ans, "an experiment is already running");
            }
            let Some(exp) = st.loaded.take() else {
                return refuse(ans, "no experiment loaded");
            };
            if let Err(e) = check_recording_space(cfg, &exp) {
                return refuse(ans, &e);
            }
            let prepared = match exp.prepare() {
                Ok(p) => p,
                Err(e) => return refuse(ans, &e.to_string()),
            };
            let control = Arc::new(RunControl::default());
            let total = exp.cycles;
            let name = exp.file.name.clone();
            if cycle
                .jobs
                .send(Job {
                    prepared,
                    control: control.clone(),
                })
                .is_err()
            {
                return refuse(ans, "the cycle thread is gone");
            }
            st.last = None;
            st.running = Some((control, total, name.clone()));
            ans.set_text_lossy(&format!("started {name}"));
        }
        CONTROL_STOP => match &st.running {
            Some((c, _, _)) => {
                c.stop.store(true, Ordering::SeqCst);
                ans.set_text_lossy("stop requested");
            }
            None => return refuse(ans, "nothing is running"),
        },
        CONTROL_SHUTDOWN => {
            if let Some((c, _, _)) = &st.running {
                c.stop.store(true, Ordering::SeqCst);
            }
            hil_rt::shutdown::flag().store(true, Ordering::SeqCst);
            ans.set_text_lossy("shutting down");
        }
        _ => {}
    }
    // Every answer carries the state.
    if let Some((c, total, _)) = &st.running {
        ans.state = STATE_RUNNING;
        ans.cycles_done = c.cycles_done.load(Ordering::Relaxed);
        ans.cycles_total = *total;
        ans.missed_samples = c.missed_samples.load(Ordering::Relaxed);
        ans.overruns = c.overruns.load(Ordering::Relaxed);
    } else if let Some(fin) = &st.last {
        let s = &fin.summary;
        ans.state = if s.fault {
            STATE_FAULTED
        } else {
            STATE_FINISHED
        };
        ans.cycles_done = s.cycles_done;
        ans.cycles_total = s.cycles_planned;
        ans.missed_samples = s.missed_samples;
        ans.overruns = s.overruns;
        if req.command == CONTROL_STATUS {
            let mut v = serde_json::to_value(s).unwrap_or_default();
            if let Some(d) = &fin.dir {
                v["output_dir"] = serde_json::Value::String(d.display().to_string());
            }
            ans.set_text_lossy(&v.to_string());
        }
    } else if st.loaded.is_some() {
        ans.state = STATE_LOADED;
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
