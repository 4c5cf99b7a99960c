//! The `hil-plant-sim` program (also `hil plant-sim`): the simulated stage behind the
//! piezo-hil contract. It lives in the library so the `hil` client can run it as a child
//! process of its own binary.
use std::path::PathBuf;

use crate::{SimConfig, Simulator, DEFAULT_SIM_CONFIG};
use anyhow::{Context, Result};
use clap::Parser;
use hil_exchange::{Endpoint, IoLink};

/// Serve the daemon of one rig with a simulated plant, until SIGINT/SIGTERM.
#[derive(Parser, Debug)]
#[command(name = "hil-plant-sim", version)]
struct Args {
    /// Configuration file (TOML: rig, [plant], [io]); the built-in Nano-OP65 default if absent.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Rig name; overrides the file's (so does `HIL_RIG` in the environment, as for `hil`).
    #[arg(long, env = "HIL_RIG")]
    rig: Option<String>,
    /// Pin to this core (keep it off the daemon's); overrides `realtime.cpu`.
    #[arg(long)]
    cpu: Option<usize>,
    /// SCHED_FIFO priority, below the daemon's; overrides `realtime.priority`.
    #[arg(long)]
    priority: Option<i32>,
    /// Run at normal priority whatever the file says (unprivileged users, tests).
    #[arg(long)]
    no_rt: bool,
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
    let (text, origin) = hil_exchange::config_text(args.config.as_deref(), DEFAULT_SIM_CONFIG)?;
    let mut config = SimConfig::parse(&text, &origin)?;
    if let Some(rig) = args.rig {
        config.rig = rig;
    }
    if args.print_config {
        println!("# from {origin}\n{text}");
        return Ok(());
    }
    let stop = hil_rt::shutdown::install().context("installing signal handlers")?;
    let mut rt = config.realtime.clone();
    if args.cpu.is_some() {
        rt.cpu = args.cpu;
    }
    if args.priority.is_some() {
        rt.priority = args.priority;
    }
    if args.no_rt {
        rt.priority = None;
    }
    rt.no_pacing |= args.no_pacing;
    rt.validate().map_err(anyhow::Error::msg)?;
    let applied = match rt.apply() {
        Ok(a) => a,
        // Only the file's default asked for it: a simulator at normal priority still
        // answers correctly, it just misses more deadlines, and says so.
        Err(e) if args.priority.is_none() && rt.priority.is_some() => {
            eprintln!(
                "hil-plant-sim: real-time setup refused ({e}); running at normal priority                  (--no-rt says so without this warning)"
            );
            rt.priority = None;
            rt.apply().context("setup at normal priority")?
        }
        Err(e) => return Err(e).context("real-time setup"),
    };
    let policy = applied.policy;
    let ep = Endpoint::new(&config.rig, "hil-plant-sim")?;
    let link = IoLink::open_io(&ep)?;
    eprintln!(
        "hil-plant-sim: serving rig {:?} with {:?} (from {origin}); {}",
        config.rig,
        config.plant,
        applied.describe()
    );
    let source = format!("hil-plant-sim on rig {}", config.rig);
    let mut announce = hil_exchange::IoConfigPublisher::open(
        &ep,
        shm_schema::IoConfig::new(&source, &origin, &text)
            .context("the configuration is too long to announce")?,
    )?;
    let mut sim = Simulator::new(config);
    let stats = hil_exchange::serve_announcing(
        &link,
        &mut sim,
        stop,
        policy,
        hil_rt::monotonic_ns,
        Some(&mut announce),
    )?;
    eprintln!(
        "hil-plant-sim: stopped by {}; {} frames, {} refused, {} send failures, {} faults, {} paced sleeps, {} idle sleeps",
        hil_rt::shutdown::signal_name().unwrap_or("request"),
        stats.frames,
        stats.refused,
        stats.send_failures,
        sim.faults(),
        stats.paced_sleeps,
        stats.idle_sleeps
    );
    Ok(())
}
