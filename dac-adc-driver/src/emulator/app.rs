//! The `hil-daq-emulator` program (also `hil daq-emulator`).
use std::io::Write;
use std::os::fd::{AsRawFd, OwnedFd};
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Parser;
use hil_control::spec::PlantSpec;
use serde::Deserialize;

use super::{Board, BoardSpec, Change, Fault, Injection};
use crate::protocol::*;

/// The emulator's configuration when none is given.
pub const DEFAULT_EMULATOR_CONFIG: &str = include_str!("../../default-emulator.toml");

/// Emulate a serial DAQ board with a simulated stage on a pseudo-terminal.
#[derive(Parser, Debug)]
#[command(name = "hil-daq-emulator", version)]
struct Args {
    /// Configuration (TOML: [plant] as plant-sim's, [board]); the built-in default if absent.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Make this path a symlink to the board's terminal (give it to hil-daq as
    /// serial.device). Replaced if it exists.
    #[arg(long)]
    link: PathBuf,
    /// Log every change between safe and live outputs here (CLOCK_MONOTONIC ns).
    #[arg(long)]
    log: Option<PathBuf>,
    /// Faults to inject, e.g. `corrupt@100,stall@200:50,vanish@300` (reply numbers).
    #[arg(long, default_value = "")]
    inject: String,
    /// Pin to this core: put it beside hil-daq, off the daemon's core, or a spinning
    /// SCHED_FIFO daemon starves the board its driver is waiting for.
    #[arg(long)]
    cpu: Option<usize>,
    /// SCHED_FIFO priority (as hil-daq's), memory locked.
    #[arg(long)]
    priority: Option<i32>,
    /// Print the effective configuration and exit.
    #[arg(long)]
    print_config: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct EmulatorConfig {
    plant: PlantSpec,
    #[serde(default)]
    board: BoardSpec,
}

/// Runs the program with `args` (program name first); returns the exit status.
pub fn main_from(args: Vec<std::ffi::OsString>) -> i32 {
    match real_main(args) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("hil-daq-emulator: {e:#}");
            1
        }
    }
}

struct Link(PathBuf);
impl Drop for Link {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn real_main(args: Vec<std::ffi::OsString>) -> Result<()> {
    let args = Args::parse_from(args);
    let (text, origin) =
        hil_exchange::config_text(args.config.as_deref(), DEFAULT_EMULATOR_CONFIG)?;
    if args.print_config {
        println!("# from {origin}\n{text}");
        return Ok(());
    }
    let cfg: EmulatorConfig = toml::from_str(&text).with_context(|| origin.clone())?;
    let b = &cfg.board;
    if b.outputs == 0 || b.outputs > MAX_WIRE_CHANNELS || b.inputs > MAX_WIRE_CHANNELS {
        bail!("{origin}: board.outputs must be 1..={MAX_WIRE_CHANNELS}, board.inputs 0..={MAX_WIRE_CHANNELS}");
    }
    cfg.plant
        .build(1e-3)
        .map_err(|e| anyhow::anyhow!("{origin}: [plant]: {e}"))?;
    let injections = Injection::parse_list(&args.inject)?;
    let stop = hil_rt::shutdown::install().context("installing signal handlers")?;
    if args.cpu.is_some() || args.priority.is_some() {
        hil_rt::apply_current_thread(&hil_rt::RtRequest {
            cpu: args.cpu,
            priority: args.priority,
            lock_memory: args.priority.is_some(),
            ..Default::default()
        })
        .context("real-time setup")?;
    }

    let pty = nix::pty::openpty(None, None).context("openpty")?;
    // Non-blocking: a host that stops reading must not stop the board (nor its SIGTERM).
    let mfd = pty.master.as_raw_fd();
    // SAFETY: fcntl on a descriptor we own.
    let ok = unsafe {
        let flags = libc::fcntl(mfd, libc::F_GETFL);
        flags >= 0 && libc::fcntl(mfd, libc::F_SETFL, flags | libc::O_NONBLOCK) == 0
    };
    if !ok {
        bail!(
            "making the pty non-blocking: {}",
            std::io::Error::last_os_error()
        );
    }
    let slave_name = nix::unistd::ttyname(&pty.slave).context("ttyname of the pty")?;
    // Raw from the start: until hil-daq opens its end, the line discipline must not echo
    // or translate anything.
    let mut t = nix::sys::termios::tcgetattr(&pty.slave)?;
    nix::sys::termios::cfmakeraw(&mut t);
    nix::sys::termios::tcsetattr(&pty.slave, nix::sys::termios::SetArg::TCSANOW, &t)?;
    let _ = std::fs::remove_file(&args.link);
    std::os::unix::fs::symlink(&slave_name, &args.link)
        .with_context(|| format!("creating {}", args.link.display()))?;
    let link = Link(args.link.clone());
    let mut log = match &args.log {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };
    eprintln!(
        "hil-daq-emulator: board on {} (link {}), plant {:?}, faults {:?}",
        slave_name.display(),
        args.link.display(),
        cfg.plant,
        injections
    );
    let mut board = Board::new(cfg.board.clone(), cfg.plant.clone());
    let outcome = serve_line(&pty.master, &mut board, &injections, stop, &mut log);
    if let Some(l) = log.as_mut() {
        let _ = l.flush();
    }
    // Keep the slave open until here: with no slave open, reads on the master fail.
    drop(pty.slave);
    drop(link);
    let (replies, dropped) = outcome?;
    eprintln!(
        "hil-daq-emulator: stopped after {replies} replies, {} cycles, {} frames refused, {} watchdog trips, {dropped} reply bytes dropped (the host did not read)",
        board.cycle(),
        board.rx_errors,
        board.watchdog_trips
    );
    Ok(())
}

fn log_change(
    log: &mut Option<std::io::BufWriter<std::fs::File>>,
    board: &Board,
    why: Change,
    was_safe: bool,
    t_ns: u64,
) {
    let Some(l) = log.as_mut() else { return };
    // Transitions only: a line per applied sample would dwarf the events asked about.
    if why == Change::Applied && was_safe == board.outputs_safe() {
        return;
    }
    let state = if board.outputs_safe() { "safe" } else { "live" };
    let _ = writeln!(
        l,
        "t_ns={t_ns} cycle={} state={state} why={why:?} out_uv={:?}",
        board.cycle(),
        board.applied()
    );
    let _ = l.flush();
}

/// How long a reply may wait for room on the line before it is dropped.
const TX_BUDGET_NS: u64 = 20_000_000;

/// Puts `bytes` on the line as a UART would: a host that does not read loses them (they
/// overrun its buffer) instead of stopping the board. The descriptor is non-blocking, so
/// no write can hang and SIGTERM is always seen; returns the bytes dropped.
fn write_all(fd: &OwnedFd, bytes: &[u8], stop: &std::sync::atomic::AtomicBool) -> Result<usize> {
    let deadline = hil_rt::monotonic_ns() + TX_BUDGET_NS;
    let mut at = 0;
    while at < bytes.len() {
        match nix::unistd::write(fd, &bytes[at..]) {
            Ok(n) => at += n,
            Err(nix::errno::Errno::EINTR) => {}
            Err(nix::errno::Errno::EAGAIN) => {
                let now = hil_rt::monotonic_ns();
                if now >= deadline || stop.load(std::sync::atomic::Ordering::Relaxed) {
                    return Ok(bytes.len() - at);
                }
                let mut pfd = libc::pollfd {
                    fd: fd.as_raw_fd(),
                    events: libc::POLLOUT,
                    revents: 0,
                };
                let wait = (deadline - now).min(1_000_000);
                let ts = libc::timespec {
                    tv_sec: 0,
                    tv_nsec: wait as libc::c_long,
                };
                // SAFETY: one valid pollfd and timespec.
                unsafe { libc::ppoll(&mut pfd, 1, &ts, core::ptr::null()) };
            }
            // EIO: nobody has the terminal open (hil-daq restarting): the bytes are lost.
            Err(nix::errno::Errno::EIO) => return Ok(bytes.len() - at),
            Err(e) => bail!("writing to the line: {e}"),
        }
    }
    Ok(0)
}

fn serve_line(
    master: &OwnedFd,
    board: &mut Board,
    injections: &[Injection],
    stop: &std::sync::atomic::AtomicBool,
    log: &mut Option<std::io::BufWriter<std::fs::File>>,
) -> Result<(u64, usize)> {
    let mut decoder = FrameDecoder::new();
    let mut replies = 0u64;
    let mut buf = [0u8; 256];
    let mut wire = [0u8; MAX_WIRE];
    let mut stalled_until = 0u64;
    let mut dropped = 0usize;
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        let now = hil_rt::monotonic_ns();
        if now < stalled_until {
            std::thread::sleep(std::time::Duration::from_micros(200));
            continue;
        }
        let was_safe = board.outputs_safe();
        if board.tick(now) {
            log_change(log, board, Change::Watchdog, was_safe, now);
        }
        let wait_ns = board
            .watchdog_due()
            .map_or(10_000_000, |d| d.saturating_sub(now).min(10_000_000));
        let mut pfd = libc::pollfd {
            fd: master.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: wait_ns as libc::c_long,
        };
        // SAFETY: one valid pollfd and timespec.
        let r = unsafe { libc::ppoll(&mut pfd, 1, &ts, core::ptr::null()) };
        if r <= 0 || pfd.revents & libc::POLLIN == 0 {
            continue;
        }
        let n = match nix::unistd::read(master, &mut buf) {
            Ok(n) => n,
            Err(nix::errno::Errno::EINTR) | Err(nix::errno::Errno::EAGAIN) => continue,
            // EIO: nobody has the terminal open at the moment (hil-daq restarting).
            Err(nix::errno::Errno::EIO) => {
                std::thread::sleep(std::time::Duration::from_millis(1));
                continue;
            }
            Err(e) => bail!("reading the line: {e}"),
        };
        for &byte in &buf[..n] {
            let cmd = match decoder.push(byte) {
                None => continue,
                Some(Err(_)) => {
                    board.rx_error();
                    continue;
                }
                Some(Ok(payload)) => match Command::parse(payload) {
                    Ok(c) => c,
                    Err(_) => {
                        board.rx_error();
                        continue;
                    }
                },
            };
            let was_safe = board.outputs_safe();
            let (reply, change) = board.handle(&cmd, hil_rt::monotonic_ns());
            // The log's time is when the outputs changed; it is written after the reply
            // has gone, so file I/O never delays an answer.
            let changed_at = hil_rt::monotonic_ns();
            replies += 1;
            let len = encode_reply(&reply, &mut wire);
            let fault = injections.iter().find(|i| i.at == replies).map(|i| i.fault);
            match fault {
                None => dropped += write_all(master, &wire[..len], stop)?,
                Some(Fault::Corrupt) => {
                    let mut bad = wire;
                    // Never 0x00: that would be a delimiter, i.e. a truncation.
                    bad[len / 2] = if bad[len / 2] == 0xFF {
                        0x01
                    } else {
                        !bad[len / 2]
                    };
                    if bad[len / 2] == 0 {
                        bad[len / 2] = 0x5A;
                    }
                    dropped += write_all(master, &bad[..len], stop)?;
                }
                Some(Fault::Truncate) => dropped += write_all(master, &wire[..len / 2], stop)?,
                Some(Fault::Duplicate) => {
                    dropped += write_all(master, &wire[..len], stop)?;
                    dropped += write_all(master, &wire[..len], stop)?;
                }
                Some(Fault::Stall(ms)) => {
                    stalled_until = hil_rt::monotonic_ns() + ms * 1_000_000;
                    if let Some(l) = log.as_mut() {
                        let _ = writeln!(l, "t_ns={} stall ms={ms}", hil_rt::monotonic_ns());
                        let _ = l.flush();
                    }
                    if let Some(why) = change {
                        log_change(log, board, why, was_safe, changed_at);
                    }
                    // What else this chunk held is lost, as bytes overrun in a stalled UART.
                    break;
                }
                Some(Fault::Vanish) => {
                    if let Some(l) = log.as_mut() {
                        let _ = writeln!(l, "t_ns={} vanish", hil_rt::monotonic_ns());
                        let _ = l.flush();
                    }
                    return Ok((replies, dropped));
                }
            }
            if let Some(why) = change {
                log_change(log, board, why, was_safe, changed_at);
            }
        }
    }
    Ok((replies, dropped))
}
