//! The `hil-plant-sim` program (also `hil plant-sim`): the simulated stage behind the
//! piezo-hil contract. It lives in the library so the `hil` client can run it as a child
//! process of its own binary.
use std::path::PathBuf;

use crate::{SimConfig, Simulator, DEFAULT_SIM_CONFIG};
use anyhow::{Context, Result};
use clap::Parser;
use hil_exchange::{serve, Endpoint, IoLink, PollPolicy};

/// Serve the daemon of one rig with a simulated plant, until SIGINT/SIGTERM.
#[derive(Parser, Debug)]
#[command(name = "hil-plant-sim", version)]
struct Args {
    /// Configuration file (TOML: rig, [plant], [io]); the built-in Nano-OP65 default if absent.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Rig name; overrides the file's.
    #[arg(long)]
    rig: Option<String>,
    /// Pin to this core (keep it off the daemon's).
    #[arg(long)]
    cpu: Option<usize>,
    /// Run at this SCHED_FIFO priority (below the daemon's), with memory locked, as a
    /// DAQ driver would. Only for rates where it sleeps between deadlines (periods well
    /// above the 200 µs wake guard): spinning under SCHED_FIFO is throttled by the kernel.
    #[arg(long)]
    priority: Option<i32>,
    /// Spin through each period instead of sleeping until just before the next deadline.
    #[arg(long)]
    no_pacing: bool,
    /// Print the effective configuration and exit.
    #[arg(long)]
    print_config: bool,
}

/// Runs the program with `args` (program name first); returns the exit status.
pub fn main_from(args: Vec<std::ffi::OsString>) -> i32 {
    match real_main(args) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("hil-plant-sim: {e:#}");
            1
        }
    }
}

fn real_main(args: Vec<std::ffi::OsString>) -> Result<()> {
    let args = Args::parse_from(args);
    let (text, origin) = match &args.config {
        Some(p) => (
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
            p.display().to_string(),
        ),
        None => (DEFAULT_SIM_CONFIG.to_owned(), "built-in default".to_owned()),
    };
    let mut config = SimConfig::parse(&text, &origin)?;
    if let Some(rig) = args.rig {
        config.rig = rig;
    }
    if args.print_config {
        println!("# from {origin}\n{text}");
        return Ok(());
    }
    let stop = hil_rt::shutdown::install().context("installing signal handlers")?;
    if args.cpu.is_some() || args.priority.is_some() {
        hil_rt::apply_current_thread(&hil_rt::RtRequest {
            cpu: args.cpu,
            priority: args.priority,
            lock_memory: args.priority.is_some(),
            prefault_stack_bytes: if args.priority.is_some() {
                256 * 1024
            } else {
                0
            },
            ..Default::default()
        })
        .context("real-time setup")?;
    }
    let mut policy = PollPolicy::default();
    if args.no_pacing {
        policy.wake_guard = None;
    }
    let ep = Endpoint::new(&config.rig, "hil-plant-sim")?;
    let link = IoLink::open_io(&ep)?;
    eprintln!(
        "hil-plant-sim: serving rig {:?} with {:?} (from {origin})",
        config.rig, config.plant
    );
    let mut sim = Simulator::new(config);
    let stats = serve(&link, &mut sim, stop, policy, hil_rt::monotonic_ns)?;
    eprintln!(
        "hil-plant-sim: stopped by {}; {} frames, {} refused, {} send failures, {} faults, {} paced sleeps",
        hil_rt::shutdown::signal_name().unwrap_or("request"),
        stats.frames,
        stats.refused,
        stats.send_failures,
        sim.faults(),
        stats.paced_sleeps
    );
    Ok(())
}
