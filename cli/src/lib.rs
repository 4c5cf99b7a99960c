//! `hil`: the piezo-hil client. Submits experiments to a running `hil-daemon`, shows
//! progress, stops them and prints their summary; `hil demo` runs the whole loop
//! (daemon + simulated plant as child processes) with the built-in default experiment.
//! The program lives in this library so the cross-process tests can build it as a
//! binary of their own package (cargo builds only the tested package's binaries).
#![deny(missing_docs)]

use std::io::Write;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};

use clap::{Parser, Subcommand};
use hil_daemon::experiment::{Experiment, DEFAULT_EXPERIMENT};
use hil_daemon::summary::RunSummary;
use hil_exchange::{ControlClient, Endpoint};
use shm_schema::*;

pub mod export;
pub mod freqresp;
pub mod identify;
pub mod report;

#[derive(Parser, Debug)]
#[command(
    name = "hil",
    version,
    about = "piezo-hil client",
    after_help = "The rig's processes, as `hil PROGRAM --help` shows each:\n  \
        daemon          the real-time daemon (hil-daemon)\n  \
        plant-sim       the plant simulator (hil-plant-sim)\n  \
        daq             the DAQ driver, comedi or serial (hil-daq)\n  \
        daq-emulator    a serial DAQ board emulated on a pseudo-terminal\n  \
        jitter          timer, exchange and loop latency measurements (hil-jitter)"
)]
struct Cli {
    /// Rig to talk to; `HIL_RIG` in the environment sets it for a whole shell.
    #[arg(long, global = true, env = "HIL_RIG", default_value = shm_schema::DEFAULT_RIG)]
    rig: String,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Submit an experiment file, show progress, print its summary (Ctrl-C stops it).
    Run {
        /// Experiment file (TOML).
        experiment: PathBuf,
        /// Also print the summary as JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Check an experiment file without a daemon.
    Check {
        /// Experiment file (TOML).
        experiment: PathBuf,
    },
    /// Show the daemon's state.
    Status,
    /// Stop the running experiment (outputs go safe, the summary is kept).
    Stop,
    /// Change a number of the running experiment (kp, ki, g; the SMC's k0, k1, mu; a
    /// linear controller's gain; reference.amplitude, .frequency, .offset), checked as
    /// the file's value would be, bumpless, at a cycle boundary. With no NAME, list them.
    Set {
        /// What to change; absent: list what the running experiment can change.
        name: Option<String>,
        /// The new value.
        #[arg(allow_negative_numbers = true)]
        value: Option<f64>,
        /// Take effect at this cycle (default: the next); a lockstep run with changes at
        /// named cycles is reproduced by the same changes as `[[tuning]]`.
        #[arg(long)]
        at_cycle: Option<u64>,
    },
    /// Stop everything and end the daemon.
    Shutdown,
    /// List the rigs on this machine and what their daemons are doing.
    Rigs,
    /// Start hil-daemon and hil-plant-sim as children, run the default experiment (or the
    /// one given), print tracking error and latency percentiles, shut both down.
    Demo {
        /// Experiment file instead of the built-in default.
        #[arg(long)]
        experiment: Option<PathBuf>,
        /// Plant simulator configuration instead of the built-in Nano-OP65 default.
        #[arg(long)]
        plant_config: Option<PathBuf>,
        /// Directory for the results.
        #[arg(long, default_value = "runs")]
        output_dir: String,
        /// Print the default experiment and exit.
        #[arg(long)]
        print_experiment: bool,
        /// Run the daemon without real-time priority even where it could have it.
        #[arg(long)]
        no_rt: bool,
    },
    /// Print the built-in default experiment.
    DefaultExperiment,
    /// Run the papers' experiments in lockstep and write the comparison table (Markdown,
    /// CSV) and traces.
    Reproduce {
        /// Output directory.
        #[arg(long, default_value = "reproduce")]
        out: PathBuf,
        /// Only this section (table-3-1, table-5-1, chen, bounds).
        #[arg(long)]
        only: Option<String>,
        /// Reduced frequency sets (a few seconds).
        #[arg(long)]
        quick: bool,
        /// Instead, rerun what the README's result tables show, check every tolerance it
        /// states, and rewrite those tables in this file (default README.md).
        #[arg(long, value_name = "README", num_args = 0..=1,
              default_missing_value = "README.md", conflicts_with_all = ["only", "quick"])]
        readme: Option<PathBuf>,
    },
    /// Plots (PNG + SVG) and a Markdown/HTML report from recorded runs, overlaid.
    Report(report::ReportArgs),
    /// A recorded run as a MATLAB .mat or Parquet file (or CSV).
    Export(export::ExportArgs),
    /// Frequency response of a stepped-sine or broadband run: CSV and Bode plots.
    Freqresp(freqresp::FreqrespArgs),
    /// Hysteresis and dynamics models from recorded excitation runs.
    Identify(identify::IdentifyArgs),
    /// The lab console: a web page for this rig (scope, timing, state, control, past
    /// runs, tuning) on 127.0.0.1:8470.
    Console(hil_console::ConsoleArgs),
}

/// The `hil` program: parses the process's arguments and exits with its status.
pub fn main() -> ! {
    // Multi-call: `hil daemon ...` and `hil plant-sim ...` are `hil-daemon ...` and
    // `hil-plant-sim ...`, so `hil demo` needs no other binary than its own.
    let mut argv: Vec<std::ffi::OsString> = std::env::args_os().collect();
    let role = argv.get(1).and_then(|a| a.to_str()).map(str::to_owned);
    let code = match role.as_deref() {
        Some("daemon") => {
            argv.remove(0);
            argv[0] = "hil-daemon".into();
            hil_daemon::app::main_from(argv)
        }
        Some("plant-sim") => {
            argv.remove(0);
            argv[0] = "hil-plant-sim".into();
            hil_plant_sim::app::main_from(argv)
        }
        Some("jitter") => {
            argv.remove(0);
            argv[0] = "hil-jitter".into();
            hil_jitter::app::main_from(argv)
        }
        // hil-daq: the DAQ driver and its board emulator.
        Some("daq") => {
            argv.remove(0);
            argv[0] = "hil-daq".into();
            hil_daq::app::main_from(argv)
        }
        Some("daq-emulator") => {
            argv.remove(0);
            argv[0] = "hil-daq-emulator".into();
            hil_daq::emulator::app::main_from(argv)
        }
        _ => {
            let cli = Cli::parse();
            match dispatch(&cli.rig, cli.cmd) {
                Ok(code) => code,
                Err(e) => {
                    eprintln!("hil: {e:#}");
                    1
                }
            }
        }
    };
    std::process::exit(code);
}

fn dispatch(rig: &str, cmd: Cmd) -> Result<i32> {
    match cmd {
        Cmd::Reproduce {
            readme: Some(path), ..
        } => {
            hil_reproduce::readme::rewrite(&path)?;
            eprintln!(
                "{}: result tables rewritten, every claim holds",
                path.display()
            );
            Ok(0)
        }
        Cmd::Reproduce {
            out, only, quick, ..
        } => {
            let report = hil_reproduce::run::reproduce(&out, only.as_deref(), quick)?;
            print!("{}", hil_reproduce::run::markdown(&report.rows));
            for f in &report.files {
                eprintln!("wrote {}", f.display());
            }
            Ok(0)
        }
        Cmd::Run { experiment, json } => {
            let text = read(&experiment)?;
            let origin = experiment.display().to_string();
            freqresp::check_reference(&Experiment::parse(&text, &origin)?, &origin)?;
            let ep = Endpoint::new(rig, &client_name())?;
            let stop = hil_rt::shutdown::install()?;
            Ok(submit(&ep, &text, json, stop)?.code)
        }
        Cmd::Check { experiment } => {
            let text = read(&experiment)?;
            let origin = experiment.display().to_string();
            let exp = Experiment::parse(&text, &origin)?;
            freqresp::check_reference(&exp, &origin)?;
            println!(
                "{}: ok — {} cycles at {} Hz ({:?}), evaluation from cycle {}",
                exp.file.name, exp.cycles, exp.file.rate_hz, exp.file.mode, exp.eval_start
            );
            Ok(0)
        }
        Cmd::Status => {
            let ep = Endpoint::new(rig, &client_name())?;
            let ans = call(&ep, CONTROL_STATUS, "")?;
            let detail: serde_json::Value =
                serde_json::from_str(ans.validated_text()?).unwrap_or_default();
            let which = match (&detail["running"], &detail["experiment"]) {
                (serde_json::Value::String(n), _) | (_, serde_json::Value::String(n)) => {
                    format!(" (run {} of {n})", ans.run_id)
                }
                _ => String::new(),
            };
            println!(
                "state {}{which}: {}/{} cycles, {} missed samples, {} overruns",
                state_name(ans.state),
                ans.cycles_done,
                ans.cycles_total,
                ans.missed_samples,
                ans.overruns
            );
            if ans.state == STATE_RUNNING {
                // The run's own exchange is the peer check now; see missed samples.
                println!("I/O peer: in the run");
            }
            match detail.get("io_peer") {
                Some(serde_json::Value::Null) => {
                    println!("I/O peer: has never answered (is hil-plant-sim or hil-daq running?)")
                }
                Some(p) => println!(
                    "I/O peer: last answer {:.0} ms ago, status 0x{:x}",
                    p["last_answer_ms_ago"].as_f64().unwrap_or(f64::NAN),
                    p["status"].as_u64().unwrap_or(0)
                ),
                None => {}
            }
            Ok(0)
        }
        Cmd::Stop => stop(rig),
        Cmd::Set {
            name,
            value,
            at_cycle,
        } => set(rig, name, value, at_cycle),
        Cmd::Shutdown => simple(rig, CONTROL_SHUTDOWN),
        Cmd::Rigs => rigs(),
        Cmd::Report(args) => report::report(args),
        Cmd::Export(args) => export::export(args),
        Cmd::Identify(args) => identify::identify(args),
        Cmd::Console(args) => hil_console::run(rig, args),
        Cmd::Freqresp(args) => freqresp::freqresp(args, |exp| {
            let ep = Endpoint::new(rig, &client_name())?;
            let done = submit(&ep, &read(exp)?, false, hil_rt::shutdown::install()?)?;
            done.output_dir
                .ok_or_else(|| anyhow!("the daemon wrote no results for the run"))
        }),
        Cmd::DefaultExperiment => {
            print!("{DEFAULT_EXPERIMENT}");
            Ok(0)
        }
        Cmd::Demo {
            experiment,
            plant_config,
            output_dir,
            print_experiment,
            no_rt,
        } => {
            if print_experiment {
                print!("{DEFAULT_EXPERIMENT}");
                return Ok(0);
            }
            demo(experiment, plant_config, &output_dir, no_rt)
        }
    }
}

fn read(p: &std::path::Path) -> Result<String> {
    Ok(hil_daemon::experiment::read_experiment_file(p)?)
}

fn client_name() -> String {
    format!("hil-{}", std::process::id())
}

fn state_name(s: u32) -> &'static str {
    match s {
        STATE_IDLE => "idle",
        STATE_RUNNING => "running",
        STATE_FINISHED => "finished",
        STATE_FAULTED => "faulted",
        _ => "unknown",
    }
}

/// Opens a control client, waiting a little if the service has no free client port
/// (many clients at once) or does not exist yet.
fn open_client(ep: &Endpoint) -> Result<ControlClient> {
    let until = Instant::now() + Duration::from_secs(5);
    loop {
        match ControlClient::open(ep) {
            Ok(c) => return Ok(c),
            Err(e) if Instant::now() >= until => return Err(e.into()),
            Err(_) => std::thread::sleep(Duration::from_millis(50)),
        }
    }
}

/// Why no daemon answers for the endpoint's rig, naming the rigs that do have one here.
fn no_daemon(ep: &Endpoint, waited: Option<Duration>) -> anyhow::Error {
    let rig = ep.names().rig();
    let others: Vec<String> = hil_exchange::rigs()
        .into_iter()
        .filter(|r| r != rig)
        .collect();
    let how = match waited {
        Some(d) => format!("no hil-daemon answered for rig {rig:?} within {d:?}"),
        None => format!("no hil-daemon serves rig {rig:?} on this machine"),
    };
    let known = if others.is_empty() {
        "no other rig has a daemon here either (is hil-daemon running? as this user?)".to_owned()
    } else {
        format!(
            "rigs here: {} (hil rigs shows their state)",
            others.join(", ")
        )
    };
    anyhow!("{how}; {known}")
}

/// Fails at once for a rig that no daemon has ever served here, instead of waiting.
fn daemon_exists(ep: &Endpoint) -> Result<()> {
    if hil_exchange::rigs().iter().any(|r| r == ep.names().rig()) {
        Ok(())
    } else {
        Err(no_daemon(ep, None))
    }
}

fn call(ep: &Endpoint, command: u32, text: &str) -> Result<Box<ControlAnswer>> {
    daemon_exists(ep)?;
    let mut client = open_client(ep)?;
    let wait = Duration::from_secs(5);
    let ans = match client.call(ep, command, text, wait) {
        Err(hil_exchange::ControlCallError::Timeout { .. }) => {
            return Err(no_daemon(ep, Some(wait)))
        }
        r => r?,
    };
    if ans.code != ANSWER_OK {
        bail!("the daemon refused: {}", ans.validated_text()?);
    }
    Ok(ans)
}

fn set(rig: &str, name: Option<String>, value: Option<f64>, at_cycle: Option<u64>) -> Result<i32> {
    let ep = Endpoint::new(rig, &client_name())?;
    let Some(name) = name else {
        let ans = call(&ep, CONTROL_STATUS, "")?;
        let v: serde_json::Value = serde_json::from_str(ans.validated_text()?)?;
        let Some(list) = v["parameters"].as_array() else {
            bail!("nothing is running: a change applies to a running experiment");
        };
        for p in list {
            println!(
                "{:<22} {:>14}   ({})",
                p["name"].as_str().unwrap_or("?"),
                p["value"].as_f64().map_or("?".into(), |x| format!("{x}")),
                p["range"].as_str().unwrap_or("")
            );
        }
        return Ok(0);
    };
    let Some(value) = value else {
        bail!("give the new value: hil set {name} VALUE");
    };
    let who = format!(
        "hil set ({})",
        std::env::var("USER").unwrap_or_else(|_| "unknown user".into())
    );
    let mut req = serde_json::json!({ "name": name, "value": value, "who": who });
    if let Some(k) = at_cycle {
        req["at_cycle"] = k.into();
    }
    let ans = call(&ep, CONTROL_SET, &req.to_string())?;
    let v: serde_json::Value = serde_json::from_str(ans.validated_text()?)?;
    let old = v["old"].as_f64().unwrap_or(f64::NAN);
    match (v["pending"].as_bool(), v["k"].as_u64()) {
        (Some(true), Some(k)) => println!("{name}: {old} -> {value} at cycle {k} (scheduled)"),
        (Some(true), None) => println!("{name}: {old} -> {value} sent, not yet applied"),
        (_, k) => println!(
            "{name}: {old} -> {value} at cycle {} of run {}",
            k.map_or("?".into(), |k| k.to_string()),
            ans.run_id
        ),
    }
    Ok(0)
}

fn rigs() -> Result<i32> {
    let all = hil_exchange::rigs();
    if all.is_empty() {
        println!("no rig has a daemon on this machine (for this user)");
        return Ok(1);
    }
    for rig in all {
        let ep = Endpoint::new(&rig, &client_name())?;
        let line = match ControlClient::open(&ep)
            .map_err(anyhow::Error::from)
            .and_then(|mut c| Ok(c.call(&ep, CONTROL_STATUS, "", Duration::from_millis(500))?))
        {
            Ok(ans) if ans.state == STATE_RUNNING => {
                let v: serde_json::Value =
                    serde_json::from_str(ans.validated_text().unwrap_or("")).unwrap_or_default();
                format!(
                    "running {} (run {}): {}/{} cycles, {} missed, {} overruns",
                    v["running"].as_str().unwrap_or("?"),
                    ans.run_id,
                    ans.cycles_done,
                    ans.cycles_total,
                    ans.missed_samples,
                    ans.overruns
                )
            }
            Ok(ans) => state_name(ans.state).to_owned(),
            Err(_) => "no daemon answers (stopped, or another user's)".to_owned(),
        };
        println!("{rig:<24} {line}");
    }
    Ok(0)
}

/// `hil stop`: ends the running experiment. With nothing running the rig is already where
/// a stop would put it (outputs safe), so that is success: scripts and shutdown sequences
/// may stop unconditionally.
fn stop(rig: &str) -> Result<i32> {
    let ep = Endpoint::new(rig, &client_name())?;
    let status = call(&ep, CONTROL_STATUS, "")?;
    if status.state != STATE_RUNNING {
        println!("nothing is running: the outputs are at the daemon's idle safe value");
        return Ok(0);
    }
    let ans = call(&ep, CONTROL_STOP, "")?;
    println!("{}", ans.validated_text()?);
    Ok(0)
}

fn simple(rig: &str, command: u32) -> Result<i32> {
    let ep = Endpoint::new(rig, &client_name())?;
    let ans = call(&ep, command, "")?;
    println!("{}", ans.validated_text()?);
    Ok(0)
}

/// How a submitted run ended, as the client saw it.
struct Submitted {
    /// Exit status: 0 completed or stopped, 2 the run ended in a fault, 1 its results
    /// could not be written.
    code: i32,
    /// Whether this client stopped the run on a signal (Ctrl-C).
    interrupted: bool,
    /// Where the daemon wrote the run's results.
    output_dir: Option<PathBuf>,
}

/// Submits `text` to the daemon (validated and started in one request), follows that
/// run and no other by its id, prints its summary. `stop` (the signal flag) stops it.
fn submit(
    ep: &Endpoint,
    text: &str,
    json: bool,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<Submitted> {
    let mut client = open_client(ep)?;
    let t = Duration::from_secs(5);
    let ans = client.call(ep, CONTROL_SUBMIT, text, t)?;
    if ans.code != ANSWER_OK {
        bail!("the daemon refused: {}", ans.validated_text()?);
    }
    let run = ans.run_id;
    if run == 0 {
        bail!("the daemon started the run without telling its id (an older hil-daemon?)");
    }
    let started = Instant::now();
    let mut last_print = Instant::now() - Duration::from_secs(1);
    let mut stop_sent = false;
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let (summary, extra): (RunSummary, serde_json::Value) = loop {
        if stop.load(Ordering::Relaxed) && !stop_sent {
            eprintln!("\nhil: stopping the experiment (outputs go safe; the summary is kept)");
            // Refused if the run already ended: the summary is collected below anyway.
            let _ = client.call_run(ep, CONTROL_STOP, run, "", t)?;
            stop_sent = true;
        }
        let ans = client.call_run(ep, CONTROL_STATUS, run, "", t)?;
        if ans.code != ANSWER_OK {
            bail!("the daemon lost run {run}: {}", ans.validated_text()?);
        }
        if ans.run_id != run {
            bail!(
                "the daemon answered about run {} instead of run {run}",
                ans.run_id
            );
        }
        match ans.state {
            STATE_RUNNING => {
                if last_print.elapsed() >= Duration::from_millis(if tty { 200 } else { 2000 }) {
                    last_print = Instant::now();
                    let pct = 100.0 * ans.cycles_done as f64 / ans.cycles_total.max(1) as f64;
                    let line = format!(
                        "running: {:5.1} % ({}/{} cycles, {} missed, {} overruns, {:.1} s)",
                        pct,
                        ans.cycles_done,
                        ans.cycles_total,
                        ans.missed_samples,
                        ans.overruns,
                        started.elapsed().as_secs_f64()
                    );
                    if tty {
                        eprint!("\r{line}");
                    } else {
                        eprintln!("{line}");
                    }
                    let _ = std::io::stderr().flush();
                }
            }
            STATE_FINISHED | STATE_FAULTED => {
                let text = ans.validated_text()?;
                let v: serde_json::Value = serde_json::from_str(text)
                    .with_context(|| format!("reading the daemon's summary: {text}"))?;
                let s = serde_json::from_value(v.clone())
                    .with_context(|| format!("reading the daemon's summary: {text}"))?;
                break (s, v);
            }
            other => bail!("the daemon went {} without a summary", state_name(other)),
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    if tty {
        eprintln!();
    }
    // With --json, stdout carries the JSON alone (a program reads it); people get the
    // report on stderr.
    let say = |line: &str| {
        if json {
            eprintln!("{line}");
        } else {
            println!("{line}");
        }
    };
    say(&summary.report());
    if let Some(d) = extra["output_dir"].as_str() {
        say(&format!("results written to {d}"));
    }
    let write_error = extra["write_error"].as_str();
    if let Some(e) = write_error {
        say(&format!("RESULTS NOT WRITTEN: {e}"));
    }
    if let Some(f) = extra["summary_saved_at"].as_str() {
        say(&format!("summary saved at {f}"));
    }
    if json {
        let mut v = serde_json::to_value(&summary)?;
        for key in ["output_dir", "write_error", "summary_saved_at"] {
            if !extra[key].is_null() {
                v[key] = extra[key].clone();
            }
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
    }
    let code = if summary.fault {
        2
    } else if write_error.is_some() {
        1
    } else {
        0
    };
    Ok(Submitted {
        code,
        interrupted: stop_sent,
        output_dir: extra["output_dir"].as_str().map(PathBuf::from),
    })
}

struct Children(Vec<(&'static str, Child)>);

impl Drop for Children {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            // SIGTERM first: both processes drive their outputs safe on it.
            let _ = nix_kill(c.id());
        }
        let until = Instant::now() + Duration::from_secs(3);
        for (name, c) in &mut self.0 {
            loop {
                match c.try_wait() {
                    Ok(Some(_)) => break,
                    Ok(None) if Instant::now() < until => {
                        std::thread::sleep(Duration::from_millis(10))
                    }
                    _ => {
                        eprintln!("hil: {name} did not stop on SIGTERM; killing it");
                        let _ = c.kill();
                        let _ = c.wait();
                        break;
                    }
                }
            }
        }
    }
}

fn nix_kill(pid: u32) -> std::io::Result<()> {
    let status = Command::new("kill")
        .arg("-TERM")
        .arg(pid.to_string())
        .status()?;
    if status.success() {
        Ok(())
    } else {
        Err(std::io::Error::other("kill failed"))
    }
}

fn demo(
    experiment: Option<PathBuf>,
    plant_config: Option<PathBuf>,
    output_dir: &str,
    no_rt: bool,
) -> Result<i32> {
    let text = match &experiment {
        Some(p) => read(p)?,
        None => DEFAULT_EXPERIMENT.to_owned(),
    };
    let origin = experiment
        .as_ref()
        .map_or("built-in default experiment".to_owned(), |p| {
            p.display().to_string()
        });
    let exp = Experiment::parse(&text, &origin)?;
    // A rig of its own, so the demo never meets a daemon already running on this PC.
    let rig = format!("demo-{}", std::process::id());
    let me = std::env::current_exe().context("locating the hil binary")?;
    // Real-time needs privileges; a lockstep demo does not, so fall back rather than fail.
    let cfg = hil_daemon::config::DaemonConfig::parse(
        hil_daemon::config::DEFAULT_DAEMON_CONFIG,
        "built-in default",
    )?;
    let missing = hil_rt::probe(&hil_daemon::service::rt_request(&cfg, false));
    let mut daemon_args: Vec<String> = vec![
        "daemon".into(),
        "--rig".into(),
        rig.clone(),
        "--output-dir".into(),
        output_dir.into(),
        // This client prints the report; the daemon logs just the outcome.
        "--brief".into(),
    ];
    if no_rt {
        daemon_args.push("--no-rt".into());
    } else if !missing.is_empty() {
        eprintln!(
            "hil demo: running the daemon with --no-rt ({})",
            missing
                .iter()
                .map(|m| m.to_string())
                .collect::<Vec<_>>()
                .join("; ")
        );
        daemon_args.push("--no-rt".into());
    }
    // The simulator stays off the daemon's core: a SCHED_FIFO daemon busy-polling for a
    // reply would otherwise keep it from running.
    let other_core = if cfg.realtime.cpu == 0 { 1 } else { 0 };
    let mut sim_args: Vec<String> = vec![
        "plant-sim".into(),
        "--rig".into(),
        rig.clone(),
        "--cpu".into(),
        other_core.to_string(),
    ];
    if let Some(p) = &plant_config {
        sim_args.push("--config".into());
        sim_args.push(p.display().to_string());
    }
    eprintln!(
        "hil demo: experiment {} ({} cycles at {} Hz, {:?}) on rig {rig}",
        exp.file.name, exp.cycles, exp.file.rate_hz, exp.file.mode
    );
    // Before the children exist: a Ctrl-C from now on stops the run through this client,
    // which then collects the summary and ends the children.
    let stop = hil_rt::shutdown::install()?;
    let mut children = Children(Vec::new());
    let spawn = |args: &[String]| {
        use std::os::unix::process::CommandExt;
        let mut cmd = Command::new(&me);
        cmd.args(args)
            .stdin(Stdio::null())
            // A process group of their own: the terminal's Ctrl-C goes to this client
            // only. The daemon would otherwise end the run on it and leave our STOP and
            // the summary request unanswered.
            .process_group(0);
        // SAFETY: prctl is async-signal-safe and touches only the child.
        unsafe {
            cmd.pre_exec(|| {
                // Out of the terminal's group, nothing else would end them if this
                // client died: let the kernel send the SIGTERM our Drop would.
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        cmd.spawn()
            .with_context(|| format!("starting {} {}", me.display(), args.join(" ")))
    };
    children.0.push(("hil-plant-sim", spawn(&sim_args)?));
    children.0.push(("hil-daemon", spawn(&daemon_args)?));

    let ep = Endpoint::new(&rig, &client_name())?;
    // Wait for the daemon's control service.
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        for (name, c) in &mut children.0 {
            if let Some(status) = c.try_wait()? {
                bail!("{name} exited early with {status}");
            }
        }
        if stop.load(Ordering::Relaxed) {
            bail!("interrupted before the experiment started");
        }
        let mut client = ControlClient::open(&ep)?;
        if client
            .call(&ep, CONTROL_STATUS, "", Duration::from_millis(200))
            .is_ok()
        {
            break;
        }
        if Instant::now() > deadline {
            return Err(anyhow!("hil-daemon did not answer within 20 s"));
        }
    }
    let done = submit(&ep, &text, false, stop)?;
    drop(children);
    if done.interrupted {
        eprintln!("hil demo: interrupted; the run was stopped with its outputs safe");
        // 128 + SIGINT, as a shell reports a job ended by Ctrl-C.
        return Ok(if done.code == 0 { 130 } else { done.code });
    }
    Ok(done.code)
}
