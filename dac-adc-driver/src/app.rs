//! The `hil-daq` program (also `hil daq`): serves the daemon of one rig from a DAQ card.
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Parser;
use hil_exchange::{Endpoint, IoLink};

use crate::comedi::{ComediBackend, ComediSettings};
use crate::serial::{SerialBackend, SerialSettings};
use crate::{
    Backend, BackendKind, DaemonWatch, DaqConfig, Driver, DriverSettings, FaultLogger,
    DEFAULT_DAQ_CONFIG,
};

/// Serve the daemon of one rig from a DAQ card, until SIGINT/SIGTERM; outputs safe at
/// start, on exit and on any fault.
#[derive(Parser, Debug)]
#[command(name = "hil-daq", version)]
struct Args {
    /// Configuration file (TOML); the built-in default (serial board) if absent.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Rig name; overrides the file's (so does `HIL_RIG` in the environment, as for `hil`).
    #[arg(long, env = "HIL_RIG")]
    rig: Option<String>,
    /// Serial device; overrides serial.device.
    #[arg(long)]
    device: Option<String>,
    /// Pin to this core (keep it off the daemon's); overrides `realtime.cpu`.
    #[arg(long)]
    cpu: Option<usize>,
    /// SCHED_FIFO priority (below the daemon's), memory locked; overrides
    /// `realtime.priority`.
    #[arg(long)]
    priority: Option<i32>,
    /// Normal priority whatever the file says (a serial line on a pty, unprivileged
    /// users).
    #[arg(long)]
    no_rt: bool,
    /// Spin through each period instead of sleeping until just before the next deadline.
    #[arg(long)]
    no_pacing: bool,
    /// Print the effective configuration and exit.
    #[arg(long)]
    print_config: bool,
    /// Run the card's self-test instead of serving (comedi: AO patterns read back on AI,
    /// wired AO k to AI k of the [comedi] channel lists); exit status 0 when it passes.
    #[arg(long)]
    selftest: bool,
}

/// How often the peer-watch thread lists iceoryx2's nodes. A listing reads every node's
/// files (measured: 20 % of a core when done every 10 ms, idle), and during a run the
/// cycle watchdog acts within its few periods anyway; this catches a daemon that dies
/// while idle.
const NODE_WATCH_EVERY: Duration = Duration::from_millis(100);

/// Runs the program with `args` (program name first); returns the exit status.
pub fn main_from(args: Vec<std::ffi::OsString>) -> i32 {
    match real_main(args) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("hil-daq: {e:#}");
            1
        }
    }
}

/// The configuration as read (origin, text), for the announcement on every BEGIN.
static ANNOUNCED: std::sync::OnceLock<(String, String)> = std::sync::OnceLock::new();

fn real_main(args: Vec<std::ffi::OsString>) -> Result<()> {
    let args = Args::parse_from(args);
    let (text, origin) = hil_exchange::config_text(args.config.as_deref(), DEFAULT_DAQ_CONFIG)?;
    let mut config = DaqConfig::parse(&text, &origin)?;
    if let Some(rig) = args.rig.clone() {
        shm_schema::ServiceNames::new(&rig)?;
        config.rig = rig;
    }
    if let (Some(dev), Some(s)) = (args.device.clone(), config.serial.as_mut()) {
        s.device = dev;
    }
    // What the run's manifest will show: the file, and what the command line changed.
    let mut announced = text.clone();
    if let Some(dev) = &args.device {
        announced.push_str(&format!("\n# --device {dev} given on the command line\n"));
    }
    let _ = ANNOUNCED.set((origin.clone(), announced));
    if args.print_config {
        println!("# from {origin}\n{text}");
        return Ok(());
    }
    // Before anything can fail half-way: a signal from here on ends in the safe state.
    let stop = hil_rt::shutdown::install().context("installing signal handlers")?;
    match config.backend {
        BackendKind::Serial if args.selftest => bail!("--selftest is for backend = \"comedi\""),
        BackendKind::Serial => {
            let s = config.serial.clone().context("no [serial] table")?;
            let (_, inputs) = config.card_channels();
            let backend = SerialBackend::open(SerialSettings {
                device: s.device.clone(),
                baud: s.baud,
                reply_timeout_us: s.reply_timeout_us,
                configure_timeout_ms: s.configure_timeout_ms,
                board_watchdog_ms: s.board_watchdog_ms,
                safe_volts: config.card_safe_volts(),
                inputs,
            })
            .with_context(|| format!("serial board on {}", s.device))?;
            let report = |b: &SerialBackend| format!("line {:?}", b.stats());
            run(&config, &args, backend, stop, report)
        }
        BackendKind::Comedi => comedi(&config, &args, stop),
    }
}

fn comedi(
    config: &DaqConfig,
    args: &Args,
    stop: &'static std::sync::atomic::AtomicBool,
) -> Result<()> {
    let mut settings: ComediSettings = config.comedi.clone().context("no [comedi] table")?;
    // One source of truth for the safe state: the [[output]] safe values, in card volts.
    let safe = config.card_safe_volts();
    if settings.safe_volts.is_empty() {
        settings.safe_volts = safe;
    } else if settings.safe_volts.len() != safe.len()
        || settings
            .safe_volts
            .iter()
            .zip(&safe)
            .any(|(a, b)| (a - b).abs() > 1e-9)
    {
        bail!(
            "[comedi].safe_volts {:?} disagrees with the [[output]] safe values ({:?} V at \
             the card); leave it out, the outputs' safe values are used",
            settings.safe_volts,
            safe
        );
    }
    if args.selftest {
        let report = crate::comedi::selftest(&settings, &Default::default())?;
        println!("{report}");
        anyhow::ensure!(report.passed(), "the comedi self-test failed");
        return Ok(());
    }
    let device = settings.device.display().to_string();
    let backend =
        ComediBackend::open(&settings).with_context(|| format!("comedi card on {device}"))?;
    let report = |b: &ComediBackend| {
        let i = b.info();
        format!("card {} ({})", i.board, i.driver)
    };
    run(config, args, backend, stop, report)
}

fn run<B: Backend>(
    config: &DaqConfig,
    args: &Args,
    backend: B,
    stop: &'static std::sync::atomic::AtomicBool,
    report: impl Fn(&B) -> String,
) -> Result<()> {
    let name = backend.name().to_owned();
    let mut driver = Driver::new(
        DriverSettings {
            outputs: config.outputs.clone(),
            inputs: config.inputs.clone(),
            watchdog_cycles: config.watchdog_cycles,
            device_dead_after_ms: config.device_dead_after_ms,
        },
        backend,
    )
    .context("writing the safe values at start")?;
    driver.stop_on_give_up(stop);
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
    let applied = rt.apply().context("real-time setup")?;
    let policy = applied.policy;
    eprintln!("hil-daq: {}", applied.describe());
    // Started as the peer watch is, after the real-time setup (it drops SCHED_FIFO
    // itself). Started before it, BEGIN failed reproducibly (board replies later than
    // the 200 ms budget) with driver and emulator sharing core 0 at SCHED_FIFO; why
    // was not found.
    let log = FaultLogger::start(driver.fault_counters(), Duration::from_millis(100))
        .context("starting the fault-log thread")?;
    let ep = Endpoint::new(&config.rig, "hil-daq")?;
    let link = IoLink::open_io(&ep)?;
    let _watch = if config.watch_daemon_node {
        match DaemonWatch::start(&config.rig, NODE_WATCH_EVERY) {
            Ok(w) => {
                driver.watch_daemon(w.flag());
                Some(w)
            }
            Err(e) => {
                eprintln!(
                    "hil-daq: not watching the daemon's node ({e}); the cycle watchdog still runs"
                );
                None
            }
        }
    } else {
        None
    };
    eprintln!(
        "hil-daq: serving rig {:?} with {name} (from config; watchdog {} periods); outputs safe",
        config.rig, config.watchdog_cycles
    );
    let mut announce = hil_exchange::IoConfigPublisher::open(&ep, {
        let (origin, text) = ANNOUNCED.get().map_or(("unknown", ""), |(o, t)| (o, t));
        shm_schema::IoConfig::new(&format!("hil-daq on rig {}", config.rig), origin, text)
            .context("the configuration is too long to announce")?
    })?;
    let served = hil_exchange::serve_announcing(
        &link,
        &mut driver,
        stop,
        policy,
        hil_rt::monotonic_ns,
        Some(&mut announce),
    );
    let safe = driver.make_safe();
    // The faults counted up to here are logged before the last line, which says how the
    // driver left the outputs: a supervisor reading the log's end must find that.
    drop(log);
    let gave_up = driver.gave_up();
    let why = match (hil_rt::shutdown::signal_name(), gave_up) {
        (Some(sig), _) => sig.to_owned(),
        (None, Some(_)) => "a dead card".to_owned(),
        (None, None) => "request".to_owned(),
    };
    eprintln!(
        "hil-daq: stopped by {why}; {:?}; {}; outputs {}",
        driver.stats(),
        report(driver.backend()),
        match &safe {
            Ok(()) => "safe".to_owned(),
            Err(e) => format!("NOT confirmed safe ({e}); the board's own watchdog must act"),
        }
    );
    served?;
    if let (None, Some(g)) = (hil_rt::shutdown::signal_name(), gave_up) {
        bail!("{name}: {g}");
    }
    Ok(())
}
