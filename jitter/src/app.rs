//! The `hil-jitter` program (also `hil jitter`). It lives in the library so the
//! multi-call `hil` binary can run it, and so `ipc` can re-execute itself as its peer.
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::{Args as ClapArgs, Parser, Subcommand};
use hil_rt::RtRequest;

use crate::ipc::{self, IpcOptions, IpcProgress, Wait};
use crate::live::Window;
use crate::report::{self, side_by_side};
use crate::timer::{self, TimerOptions};
use crate::{compare, output};

#[derive(Parser, Debug)]
#[command(
    name = "hil-jitter",
    version,
    about = "Measure timer latency, iceoryx2 round trips and a running loop's jitter; compare with cyclictest; report and plot"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

/// Where and how the measuring thread runs (the daemon's defaults: core 1, priority 80).
#[derive(ClapArgs, Debug, Clone)]
struct Rt {
    /// SCHED_FIFO priority of the measuring thread.
    #[arg(long, default_value_t = 80)]
    priority: i32,
    /// Core to pin the measuring thread to.
    #[arg(long, default_value_t = 1)]
    cpu: usize,
    /// No SCHED_FIFO, no pinning, no mlockall (shows what an untuned process gets).
    #[arg(long)]
    no_rt: bool,
    /// Do not hold /dev/cpu_dma_latency at 0 µs while measuring (cyclictest holds it).
    #[arg(long)]
    keep_idle_states: bool,
}

/// How long to measure: a duration or a number of periods.
#[derive(ClapArgs, Debug, Clone)]
struct Length {
    /// Period, µs.
    #[arg(long, default_value_t = 1000)]
    period_us: u64,
    /// Measure this long, s (ignored with --loops).
    #[arg(long, default_value_t = 10.0)]
    duration_s: f64,
    /// Measure this many periods.
    #[arg(long)]
    loops: Option<u64>,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// cyclictest-style wake-up latency with the daemon's own real-time setup.
    Timer {
        #[command(flatten)]
        length: Length,
        #[command(flatten)]
        rt: Rt,
        /// Sleep until N µs before each deadline and busy-wait the rest.
        #[arg(long)]
        spin_us: Option<u64>,
        /// Write timer.hgrm, timer.cyclictest and timer.json here.
        #[arg(long, short)]
        output_dir: Option<PathBuf>,
        /// File stem inside the output directory.
        #[arg(long, default_value = "timer")]
        name: String,
    },
    /// `timer` and cyclictest back to back, same core, priority and loop count, for each
    /// period; prints the tables and saves both tools' files for `report`.
    Compare {
        /// Periods to measure, µs.
        #[arg(long, value_delimiter = ',', default_value = "100,1000")]
        periods_us: Vec<u64>,
        /// Each tool measures this long per period, s.
        #[arg(long, default_value_t = 10.0)]
        duration_s: f64,
        #[command(flatten)]
        rt: Rt,
        /// The cyclictest program.
        #[arg(long, default_value = "cyclictest")]
        cyclictest: String,
        /// Directory for the files (default: jitter-compare-<unix time>).
        #[arg(long, short)]
        output_dir: Option<PathBuf>,
    },
    /// Round trips of the real Downlink/Uplink payloads over iceoryx2 to a pinned peer
    /// process, busy-polling and event-driven.
    Ipc {
        #[command(flatten)]
        length: Length,
        #[command(flatten)]
        rt: Rt,
        /// Waiting strategy to measure.
        #[arg(long, value_enum, default_value = "both")]
        wait: IpcWaitArg,
        /// Core of the peer process.
        #[arg(long, default_value_t = 0)]
        peer_cpu: usize,
        /// SCHED_FIFO priority of the peer process (as a DAQ driver would run).
        #[arg(long, default_value_t = 70)]
        peer_priority: i32,
        /// Write ipc-busy.* / ipc-event.* here.
        #[arg(long, short)]
        output_dir: Option<PathBuf>,
    },
    /// The whole benchmark in one run: cyclictest and a raw iceoryx2 round trip as
    /// anchors, the daemon's loop against the simulator at 10, 20, 50 and 100 kHz, the
    /// papers' loop in real time against lockstep, the 10 kHz loop with `hil console` open
    /// against it closed, lockstep throughput and idle I/O peers; one table of ratios, JSON
    /// and plots.
    Bench {
        /// Directory for everything it writes (default: bench-<UTC time>).
        #[arg(long, short)]
        output_dir: Option<PathBuf>,
        /// Scale every duration (1: 60 s at 10 kHz, 30 s at the other rates).
        #[arg(long, default_value_t = 1.0)]
        scale: f64,
        /// Core of the daemon and cyclictest.
        #[arg(long, default_value_t = 1)]
        cpu: usize,
        /// SCHED_FIFO priority of the daemon and cyclictest.
        #[arg(long, default_value_t = 80)]
        priority: i32,
        /// Core of the I/O peers.
        #[arg(long, default_value_t = 0)]
        peer_cpu: usize,
        /// Leave RT throttling as it is (by default it is turned off for the runs that
        /// spin through whole periods, 50 kHz and up, and restored after each).
        #[arg(long)]
        keep_throttling: bool,
        /// The cyclictest program.
        #[arg(long, default_value = "cyclictest")]
        cyclictest: String,
        /// Rewrite this README's bench section with the table.
        #[arg(long)]
        readme: Option<PathBuf>,
    },
    /// The peer of `ipc` (started by it).
    #[command(hide = true)]
    IpcPeer {
        #[arg(long)]
        rig: String,
        #[arg(long, value_enum)]
        wait: Wait,
        #[arg(long)]
        cpu: Option<usize>,
        #[arg(long)]
        priority: Option<i32>,
    },
    /// Attach to a running daemon's telemetry and print its timing every second.
    Live {
        /// Rig of the daemon (`HIL_RIG` in the environment sets it, as for `hil`).
        #[arg(long, env = "HIL_RIG", default_value = shm_schema::DEFAULT_RIG)]
        rig: String,
        /// Seconds between lines.
        #[arg(long, default_value_t = 1.0)]
        interval_s: f64,
        /// Stop after this long, s (default: until Ctrl-C).
        #[arg(long)]
        duration_s: Option<f64>,
    },
    /// Percentile tables side by side (and plots) from .hgrm files, cyclictest -h output,
    /// daemon run directories or summary.json files, and timer/compare output.
    Report {
        /// Files or run directories; the first is the reference of the ratio columns.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        /// Interval to read from daemon run directories and summaries.
        #[arg(long, default_value = "wake_latency")]
        metric: String,
        /// Column titles, in input order (default: parent/file name).
        #[arg(long, value_delimiter = ',')]
        labels: Vec<String>,
        /// Write <STEM>-histogram.{png,svg} and <STEM>-percentiles.{png,svg}.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Title of the plots.
        #[arg(long, default_value = "latency")]
        title: String,
    },
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum IpcWaitArg {
    Busy,
    Event,
    Both,
}

/// The `hil-jitter` program: parses the process's arguments and exits with its status.
pub fn main() -> ! {
    std::process::exit(main_from(std::env::args_os().collect()))
}

/// Runs the program with `args` (program name first); returns the exit status.
pub fn main_from(args: Vec<std::ffi::OsString>) -> i32 {
    let cli = Cli::parse_from(args);
    match dispatch(cli.cmd) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("hil-jitter: {e:#}");
            1
        }
    }
}

fn timer_options(length: &Length, rt: &Rt, spin_us: Option<u64>) -> Result<TimerOptions> {
    if length.period_us == 0 {
        bail!("--period-us must be at least 1");
    }
    if !(length.duration_s > 0.0 && length.duration_s.is_finite()) {
        bail!("--duration-s must be positive");
    }
    Ok(TimerOptions {
        period_ns: length.period_us * 1000,
        loops: length.loops,
        duration_ns: (length.duration_s * 1e9) as u64,
        priority: (!rt.no_rt).then_some(rt.priority),
        cpu: (!rt.no_rt).then_some(rt.cpu),
        spin_ns: spin_us.map(|u| u * 1000),
        lock_memory: !rt.no_rt,
        cpu_dma_latency_us: (!rt.keep_idle_states).then_some(0),
    })
}

/// Refuses early, with the daemon's messages, what the measuring thread could not get.
fn check_rt(req: &RtRequest) -> Result<()> {
    let missing = hil_rt::probe(req);
    if missing.is_empty() {
        return Ok(());
    }
    let list: Vec<String> = missing.iter().map(|m| format!("  - {m}")).collect();
    bail!(
        "cannot measure with real-time settings:\n{}\n(pass --no-rt to measure without them)",
        list.join("\n")
    )
}

fn progress_line(label: &str, p: &timer::Progress, elapsed_ns: u64, planned: u64) {
    eprintln!(
        "{label}: {:5.1} s  {:>9}/{planned} wake-ups  max {:8.1} µs  missed {}",
        elapsed_ns as f64 * 1e-9,
        p.done.load(Ordering::Relaxed),
        p.max_ns.load(Ordering::Relaxed) as f64 / 1000.0,
        p.missed.load(Ordering::Relaxed)
    );
}

fn describe(o: &TimerOptions) -> String {
    let rt = match (o.priority, o.cpu) {
        (Some(p), Some(c)) => format!("SCHED_FIFO {p} on core {c}, memory locked"),
        _ => "SCHED_OTHER, not pinned, not locked".to_owned(),
    };
    format!(
        "period {} µs, {} wake-ups, {rt}{}{}",
        o.period_ns / 1000,
        o.planned_loops(),
        o.spin_ns.map_or(String::new(), |s| format!(
            ", busy-wait last {} µs",
            s / 1000
        )),
        match o.cpu_dma_latency_us {
            Some(us) => format!(", /dev/cpu_dma_latency {us} µs"),
            None => String::new(),
        }
    )
}

fn interrupted_note(interrupted: bool) -> &'static str {
    if interrupted {
        " (interrupted: partial results)"
    } else {
        ""
    }
}

fn dispatch(cmd: Cmd) -> Result<i32> {
    match cmd {
        Cmd::Timer {
            length,
            rt,
            spin_us,
            output_dir,
            name,
        } => {
            let opts = timer_options(&length, &rt, spin_us)?;
            check_rt(&opts.rt_request())?;
            let stop = hil_rt::shutdown::install()?;
            eprintln!("hil-jitter timer: {}", describe(&opts));
            let planned = opts.planned_loops();
            let run = timer::run(&opts, stop, |p, e| progress_line("timer", p, e, planned))?;
            if let Some(e) = &run.cpu_dma_latency_error {
                eprintln!(
                    "hil-jitter timer: /dev/cpu_dma_latency not held ({e}): expect higher latency"
                );
            }
            let p = run.hist.percentiles();
            println!(
                "timer {} µs: {p}; missed deadlines {}{}",
                opts.period_ns / 1000,
                run.missed_deadlines,
                interrupted_note(run.interrupted)
            );
            print!("{}", side_by_side(&[("timer".into(), p)]));
            if let Some(dir) = output_dir {
                let files = output::write_hist(&dir, &name, &run.hist)?;
                let json = output::write_json(&dir, &name, &run.record())?;
                eprintln!(
                    "written: {}, {}, {}",
                    files[0].display(),
                    files[1].display(),
                    json.display()
                );
            }
            Ok(if run.interrupted { 130 } else { 0 })
        }
        Cmd::Compare {
            periods_us,
            duration_s,
            rt,
            cyclictest,
            output_dir,
        } => {
            if !hil_latency::cyclictest::available(&cyclictest) {
                bail!("{cyclictest} not found: install rt-tests (Debian package rt-tests)");
            }
            let dir = output_dir.unwrap_or_else(|| {
                let t = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_secs())
                    .unwrap_or(0);
                PathBuf::from(format!("jitter-compare-{t}"))
            });
            let stop = hil_rt::shutdown::install()?;
            let mut tables = String::new();
            for period_us in periods_us {
                let length = Length {
                    period_us,
                    duration_s,
                    loops: None,
                };
                let opts = timer_options(&length, &rt, None)?;
                check_rt(&opts.rt_request())?;
                eprintln!("hil-jitter compare: timer {}", describe(&opts));
                let planned = opts.planned_loops();
                let pair = compare::run_pair(&cyclictest, &opts, stop, |p, e| {
                    progress_line("timer", p, e, planned)
                })?;
                compare::save(&dir, &pair)?;
                compare::plot(&dir, &pair)?;
                let head = format!(
                    "{} on both{}; cyclictest {}\n",
                    describe(&opts),
                    interrupted_note(pair.timer.interrupted),
                    pair.cyclictest.args.join(" ")
                );
                let block = format!("{head}{}", pair.table());
                println!("{block}");
                tables.push_str(&block);
                tables.push('\n');
                if stop.load(Ordering::Relaxed) {
                    break;
                }
            }
            std::fs::write(dir.join("compare.txt"), &tables)?;
            eprintln!(
                "written to {} (compare.txt, timer-*, cyclictest-*)",
                dir.display()
            );
            Ok(0)
        }
        Cmd::Ipc {
            length,
            rt,
            wait,
            peer_cpu,
            peer_priority,
            output_dir,
        } => {
            let t = timer_options(&length, &rt, None)?;
            let req = t.rt_request();
            check_rt(&req)?;
            let stop = hil_rt::shutdown::install()?;
            let waits: &[Wait] = match wait {
                IpcWaitArg::Busy => &[Wait::Busy],
                IpcWaitArg::Event => &[Wait::Event],
                IpcWaitArg::Both => &[Wait::Busy, Wait::Event],
            };
            let mut cols = Vec::new();
            for &w in waits {
                let opts = IpcOptions {
                    wait: w,
                    period_ns: t.period_ns,
                    loops: t.planned_loops(),
                    rt: req.clone(),
                    peer_cpu: (!rt.no_rt).then_some(peer_cpu),
                    peer_priority: (!rt.no_rt).then_some(peer_priority),
                };
                eprintln!(
                    "hil-jitter ipc {}: {} round trips every {} µs; peer {}",
                    w.name(),
                    opts.loops,
                    t.period_ns / 1000,
                    match (opts.peer_cpu, opts.peer_priority) {
                        (Some(c), Some(p)) => format!("on core {c} at SCHED_FIFO {p}"),
                        _ => "not real-time (--no-rt)".to_owned(),
                    }
                );
                let run = run_ipc_mode(opts, stop)?;
                println!(
                    "ipc {}: round trip {}; lost {}, missed deadlines {}{}",
                    w.name(),
                    run.hist.percentiles(),
                    run.lost,
                    run.missed_deadlines,
                    interrupted_note(run.interrupted)
                );
                if let Some(dir) = &output_dir {
                    output::write_hist(dir, &format!("ipc-{}", w.name()), &run.hist)?;
                }
                cols.push((format!("ipc {}", w.name()), run.hist.percentiles()));
                if stop.load(Ordering::Relaxed) {
                    break;
                }
            }
            print!("{}", side_by_side(&cols));
            Ok(0)
        }
        Cmd::Bench {
            output_dir,
            scale,
            cpu,
            priority,
            peer_cpu,
            keep_throttling,
            cyclictest,
            readme,
        } => {
            if !(scale > 0.0 && scale <= 10.0) {
                bail!("--scale must be in (0, 10], got {scale}");
            }
            check_rt(&RtRequest {
                priority: Some(priority),
                cpu: Some(cpu),
                lock_memory: true,
                ..RtRequest::default()
            })?;
            let stop = hil_rt::shutdown::install()?;
            let out = output_dir
                .unwrap_or_else(|| PathBuf::from(format!("bench-{}", crate::bench::utc_stamp())));
            // Each argument by its last path component: the record names the command,
            // not the directories of the machine it ran on.
            let command = std::env::args()
                .map(|a| a.rsplit('/').next().unwrap_or(&a).to_owned())
                .collect::<Vec<_>>()
                .join(" ");
            let report = crate::bench::run(
                &crate::bench::BenchOptions {
                    out: out.clone(),
                    scale,
                    cpu,
                    priority,
                    peer_cpu,
                    unthrottle: !keep_throttling,
                    cyclictest,
                    readme,
                    command,
                },
                stop,
            )?;
            println!("{}", crate::bench::markdown(&report));
            eprintln!("written to {} (bench.json, bench.md, plots)", out.display());
            let missed = report.rows.iter().filter(|r| r.met == Some(false)).count();
            Ok(if missed > 0 { 3 } else { 0 })
        }
        Cmd::IpcPeer {
            rig,
            wait,
            cpu,
            priority,
        } => {
            ipc::peer(&rig, wait, cpu, priority)?;
            Ok(0)
        }
        Cmd::Live {
            rig,
            interval_s,
            duration_s,
        } => live(&rig, interval_s, duration_s),
        Cmd::Report {
            inputs,
            metric,
            labels,
            plot,
            title,
        } => {
            let mut dists = Vec::new();
            for p in &inputs {
                dists.extend(report::load(p, &metric)?);
            }
            for (d, l) in dists.iter_mut().zip(&labels) {
                d.label = l.clone();
            }
            // A table of zeros reads as a perfect result: refuse it.
            let empty: Vec<String> = dists
                .iter()
                .filter(|d| d.percentiles.count == 0)
                .map(|d| format!("{} ({})", d.label, d.source.display()))
                .collect();
            if !empty.is_empty() {
                let hint = if metric == "wake_latency" {
                    " (a lockstep run never waits for a deadline: try --metric exchange)"
                } else {
                    ""
                };
                bail!("no {metric} samples in {}{hint}", empty.join(", "));
            }
            let cols: Vec<_> = dists
                .iter()
                .map(|d| (d.label.clone(), d.percentiles))
                .collect();
            print!("{}", side_by_side(&cols));
            if let Some(stem) = plot {
                for f in crate::plots::write(&stem, &title, &dists)? {
                    eprintln!("written: {}", f.display());
                }
            }
            Ok(0)
        }
    }
}

/// Runs one ipc mode on a fresh thread, so this thread (and the next mode's peer, which
/// it spawns) keeps its normal scheduling and affinity.
fn run_ipc_mode(
    opts: IpcOptions,
    stop: &'static std::sync::atomic::AtomicBool,
) -> Result<ipc::IpcRun> {
    let progress = Arc::new(IpcProgress::default());
    let shared = progress.clone();
    let peer = peer_command()?;
    let handle = std::thread::Builder::new()
        .name("hil-jitter-ipc".into())
        .stack_size(2 << 20)
        .spawn(move || {
            let r = ipc::run(&opts, peer, stop, shared.clone());
            shared.finished.store(true, Ordering::Release);
            r
        })?;
    let started = hil_rt::monotonic_ns();
    let mut next = started + 1_000_000_000;
    while !progress.finished.load(Ordering::Acquire) {
        std::thread::sleep(Duration::from_millis(50));
        let now = hil_rt::monotonic_ns();
        if now >= next {
            next += 1_000_000_000;
            eprintln!(
                "ipc: {:5.1} s  {:>9} round trips  max {:8.1} µs  lost {}",
                (now - started) as f64 * 1e-9,
                progress.done.load(Ordering::Relaxed),
                progress.max_ns.load(Ordering::Relaxed) as f64 / 1000.0,
                progress.lost.load(Ordering::Relaxed)
            );
        }
    }
    handle
        .join()
        .map_err(|_| anyhow::anyhow!("the ipc measuring thread panicked"))?
}

/// This program again, as `ipc-peer`: `hil-jitter ipc-peer` or `hil jitter ipc-peer`.
/// This program's `ipc-peer` (itself, or the multi-call `hil jitter`).
pub fn peer_command() -> Result<std::process::Command> {
    let me = std::env::current_exe().context("locating this program")?;
    let mut cmd = std::process::Command::new(&me);
    let standalone = me
        .file_name()
        .is_some_and(|n| n.to_string_lossy().starts_with("hil-jitter"));
    if !standalone {
        // The multi-call `hil` binary.
        cmd.arg("jitter");
    }
    cmd.arg("ipc-peer");
    Ok(cmd)
}

fn live(rig: &str, interval_s: f64, duration_s: Option<f64>) -> Result<i32> {
    if !(interval_s > 0.0 && interval_s.is_finite()) {
        bail!("--interval-s must be positive");
    }
    let stop = hil_rt::shutdown::install()?;
    let ep = hil_exchange::Endpoint::new(rig, &format!("hil-jitter-live-{}", std::process::id()))?;
    let mut sub = hil_exchange::TelemetrySubscriber::open(&ep)?;
    eprintln!("hil-jitter live: rig {rig:?}, one line per {interval_s} s (Ctrl-C ends)");
    println!("{}", Window::header());
    let started = hil_rt::monotonic_ns();
    let interval_ns = (interval_s * 1e9) as u64;
    let end = duration_s.map(|d| started + (d * 1e9) as u64);
    let mut next = started + interval_ns;
    let mut w = Window::new();
    while !stop.load(Ordering::Relaxed) {
        while let Some(t) = sub.try_recv()? {
            w.add(&t);
        }
        let now = hil_rt::monotonic_ns();
        if now >= next {
            next += interval_ns;
            println!("{}", w.line((now - started) as f64 * 1e-9, sub.lost()));
            w.reset();
        }
        if end.is_some_and(|e| now >= e) {
            break;
        }
        // The subscriber queues ~0.8 s at 20 kHz; draining every 2 ms keeps far ahead.
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(0)
}
