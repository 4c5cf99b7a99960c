//! `hil`: the piezo-hil client. Submits experiments to a running `hil-daemon`, shows
//! progress, stops them and prints their summary; `hil demo` runs the whole loop
//! (daemon + simulated plant as child processes) with the built-in default experiment.
//! The program lives in this library so the cross-process tests can build it as a
//! binary of their own package (cargo builds only the tested package's binaries).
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

mod report;

#[derive(Parser, Debug)]
#[command(name = "hil", version, about = "piezo-hil client")]
struct Cli {
    /// Rig to talk to.
    #[arg(long, global = true, default_value = shm_schema::DEFAULT_RIG)]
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
    /// Stop everything and end the daemon.
    Shutdown,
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
            Experiment::parse(&text, &experiment.display().to_string())?;
            let ep = Endpoint::new(rig, &client_name())?;
            submit(&ep, &text, json)
        }
        Cmd::Check { experiment } => {
            let text = read(&experiment)?;
            let exp = Experiment::parse(&text, &experiment.display().to_string())?;
            println!(
                "{}: ok — {} cycles at {} Hz ({:?}), evaluation from cycle {}",
                exp.file.name, exp.cycles, exp.file.rate_hz, exp.file.mode, exp.eval_start
            );
            Ok(0)
        }
        Cmd::Status => {
            let ep = Endpoint::new(rig, &client_name())?;
            let ans = call(&ep, CONTROL_STATUS, "")?;
            println!(
                "state {}: {}/{} cycles, {} missed samples, {} overruns",
                state_name(ans.state),
                ans.cycles_done,
                ans.cycles_total,
                ans.missed_samples,
                ans.overruns
            );
            let detail: serde_json::Value =
                serde_json::from_str(ans.validated_text()?).unwrap_or_default();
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
        Cmd::Stop => simple(rig, CONTROL_STOP),
        Cmd::Shutdown => simple(rig, CONTROL_SHUTDOWN),
        Cmd::Report(args) => report::report(args),
        Cmd::DefaultExperiment => {
            print!("{DEFAULT_EXPERIMENT}");
            Ok(0)
        }
        Cmd::Demo {
            experiment,
            plant_config,
            output_dir,
            print_experiment,
        } => {
            if print_experiment {
                print!("{DEFAULT_EXPERIMENT}");
                return Ok(0);
            }
            demo(experiment, plant_config, &output_dir)
        }
    }
}

fn read(p: &PathBuf) -> Result<String> {
    std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))
}

fn client_name() -> String {
    format!("hil-{}", std::process::id())
}

fn state_name(s: u32) -> &'static str {
    match s {
        STATE_IDLE => "idle",
        STATE_LOADED => "loaded",
        STATE_RUNNING => "running",
        STATE_FINISHED => "finished",
        STATE_FAULTED => "faulted",
        _ => "unknown",
    }
}

fn call(ep: &Endpoint, command: u32, text: &str) -> Result<Box<ControlAnswer>> {
    let mut client = ControlClient::open(ep)?;
    let ans = client.call(ep, command, text, Duration::from_secs(5))?;
    if ans.code != ANSWER_OK {
        bail!("the daemon refused: {}", ans.validated_text()?);
    }
    Ok(ans)
}

fn simple(rig: &str, command: u32) -> Result<i32> {
    let ep = Endpoint::new(rig, &client_name())?;
    let ans = call(&ep, command, "")?;
    println!("{}", ans.validated_text()?);
    Ok(0)
}

/// Loads and starts `text` on the daemon, shows progress, prints the summary. Exit status:
/// 0 completed or stopped, 2 the run ended in a fault.
fn submit(ep: &Endpoint, text: &str, json: bool) -> Result<i32> {
    let stop = hil_rt::shutdown::install()?;
    let mut client = ControlClient::open(ep)?;
    let t = Duration::from_secs(5);
    for (cmd, body) in [(CONTROL_LOAD, text), (CONTROL_START, "")] {
        let ans = client.call(ep, cmd, body, t)?;
        if ans.code != ANSWER_OK {
            bail!("the daemon refused: {}", ans.validated_text()?);
        }
    }
    let started = Instant::now();
    let mut last_print = Instant::now() - Duration::from_secs(1);
    let mut stop_sent = false;
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let summary: RunSummary = loop {
        if stop.load(Ordering::Relaxed) && !stop_sent {
            eprintln!("\nhil: stopping the experiment (outputs go safe; the summary is kept)");
            client.call(ep, CONTROL_STOP, "", t)?;
            stop_sent = true;
        }
        let ans = client.call(ep, CONTROL_STATUS, "", t)?;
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
                break serde_json::from_str(text)
                    .with_context(|| format!("reading the daemon's summary: {text}"))?;
            }
            other => bail!("the daemon went {} without a summary", state_name(other)),
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    if tty {
        eprintln!();
    }
    println!("{}", summary.report());
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    }
    Ok(if summary.fault { 2 } else { 0 })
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
    if !missing.is_empty() {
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
    let mut children = Children(Vec::new());
    let spawn = |args: &[String]| {
        Command::new(&me)
            .args(args)
            .stdin(Stdio::null())
            .spawn()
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
    let code = submit(&ep, &text, false)?;
    drop(children);
    Ok(code)
}
