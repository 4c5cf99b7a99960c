//! `hil-jitter bench`: in one invocation, the anchors this machine allows (cyclictest, a
//! raw iceoryx2 round trip) and the daemon's own loop against the simulator at 10, 20, 50
//! and 100 kHz, the papers' loop in real time against the same loop in lockstep, lockstep
//! throughput, the 10 kHz loop with the lab console open against it closed, and the idle
//! I/O peers' CPU, as one table of ratios against the anchors.
//!
//! Each loop runs as users run it: `hil-daemon --once` and `hil-plant-sim` (or `hil-daq`
//! with the board emulator) as separate processes with their shipped configurations.
//! Speed targets are judged only as ratios to anchors measured in the same run, never as
//! absolute times, so a slower machine moves both sides.
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use hil_daemon::experiment_text::PiFfSine;
use hil_latency::Percentiles;
use hil_rt::setup::{RtThrottle, ThrottleOff};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// What to run and where.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Directory for the JSON, tables, plots and every run's files.
    pub out: PathBuf,
    /// Durations scaled by this factor (1: the full bench; tests use a small one).
    pub scale: f64,
    /// Core of the daemon and of cyclictest.
    pub cpu: usize,
    /// Their SCHED_FIFO priority.
    pub priority: i32,
    /// Core of the I/O peers.
    pub peer_cpu: usize,
    /// Turn RT throttling off for the runs that spin through whole periods (50 kHz and
    /// up), restoring it after each.
    pub unthrottle: bool,
    /// The cyclictest program.
    pub cyclictest: String,
    /// Rewrite the section between `<!-- bench:begin -->` and `<!-- bench:end -->`.
    pub readme: Option<PathBuf>,
    /// The command line, for the record.
    pub command: String,
}

/// The machine the figures belong to.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Machine {
    /// `uname -r`.
    pub kernel: String,
    /// Preemption model (`PREEMPT_DYNAMIC`, `PREEMPT_RT`, …) from the kernel's version
    /// string, with the dynamic mode in force where debugfs shows it.
    pub preemption: String,
    /// CPU model.
    pub cpu_model: String,
    /// Online cores.
    pub cores: usize,
    /// Hypervisor, if the CPU reports one.
    pub virtualised: bool,
    /// `isolcpus` (/sys/devices/system/cpu/isolated), empty when none.
    pub isolated: String,
    /// `nohz_full`, empty when none.
    pub nohz_full: String,
    /// RT throttling when the bench started.
    pub throttle: Option<RtThrottle>,
}

/// One figure of the table.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Row {
    /// What was measured.
    pub what: String,
    /// The value, in `unit`.
    pub value: f64,
    /// Its unit.
    pub unit: String,
    /// The anchor it is compared with, if any: (label, value in `unit`).
    pub anchor: Option<(String, f64)>,
    /// value ÷ anchor.
    pub ratio: Option<f64>,
    /// The goal, in words (`≤ 0.5× cyclictest`), if there is one.
    pub target: Option<String>,
    /// Whether the goal was met.
    pub met: Option<bool>,
    /// Conditions (throttling off, …).
    pub note: String,
}

/// Everything one bench run produced.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchReport {
    /// UTC time of the start.
    pub started_utc: String,
    /// The command that made it.
    pub command: String,
    /// Where.
    pub machine: Machine,
    /// The table.
    pub rows: Vec<Row>,
    /// Percentiles of each latency distribution, ns, by name.
    pub distributions: Vec<(String, Percentiles)>,
    /// Parts that could not run, and why.
    pub skipped: Vec<String>,
}

/// Reads the facts of this machine.
pub fn machine() -> Machine {
    let read = |p: &str| std::fs::read_to_string(p).unwrap_or_default();
    let uname_v = read("/proc/sys/kernel/version");
    let model = if uname_v.contains("PREEMPT_RT") {
        "PREEMPT_RT"
    } else if uname_v.contains("PREEMPT_DYNAMIC") {
        "PREEMPT_DYNAMIC"
    } else if uname_v.contains("PREEMPT") {
        "PREEMPT"
    } else {
        "none (voluntary)"
    };
    // debugfs shows the dynamic mode as "none voluntary (full) lazy".
    let dynamic = read("/sys/kernel/debug/sched/preempt");
    let mode = dynamic
        .split_whitespace()
        .find(|w| w.starts_with('('))
        .map(|w| w.trim_matches(|c| c == '(' || c == ')').to_owned());
    let cpuinfo = read("/proc/cpuinfo");
    let cpu_model = cpuinfo
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .map(|s| s.trim().to_owned())
        .unwrap_or_else(|| "unknown".into());
    let virtualised = cpuinfo
        .lines()
        .any(|l| l.starts_with("flags") && l.split_whitespace().any(|f| f == "hypervisor"));
    Machine {
        kernel: read("/proc/sys/kernel/osrelease").trim().to_owned(),
        preemption: match mode {
            Some(m) => format!("{model} ({m})"),
            None => model.to_owned(),
        },
        cpu_model,
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        virtualised,
        isolated: read("/sys/devices/system/cpu/isolated").trim().to_owned(),
        nohz_full: read("/sys/devices/system/cpu/nohz_full")
            .trim()
            .replace("(null)", ""),
        throttle: hil_rt::setup::rt_throttle(),
    }
}

impl Machine {
    /// One line for tables and plots.
    pub fn line(&self) -> String {
        let throttle = match self.throttle {
            Some(t) if t.is_unlimited() => "RT throttling off".to_owned(),
            Some(t) => format!("sched_rt_runtime_us = {} of {}", t.runtime_us, t.period_us),
            None => "RT throttling unknown".to_owned(),
        };
        format!(
            "{} core{} {} ({}), kernel {} {}, isolcpus {}, nohz_full {}, {throttle}",
            self.cores,
            if self.cores == 1 { "" } else { "s" },
            self.cpu_model,
            if self.virtualised { "VM" } else { "bare metal" },
            self.kernel,
            self.preemption,
            if self.isolated.is_empty() {
                "none"
            } else {
                &self.isolated
            },
            if self.nohz_full.is_empty() {
                "none"
            } else {
                &self.nohz_full
            },
        )
    }
}

/// How to start the project's other programs: this binary's siblings, or the multi-call
/// `hil` with a subcommand.
fn program(name: &str, sub: &str) -> Result<Command> {
    let me = std::env::current_exe().context("locating this program")?;
    let dir = me.parent().context("this program's directory")?;
    let stem = me.file_name().map(|n| n.to_string_lossy().into_owned());
    if stem.as_deref() == Some("hil") || stem.as_deref().is_some_and(|s| s.starts_with("hil-under"))
    {
        let mut c = Command::new(&me);
        c.arg(sub);
        return Ok(c);
    }
    let sibling = dir.join(name);
    if sibling.is_file() {
        let mut c = Command::new(sibling);
        if name == "hil" {
            c.arg(sub);
        }
        return Ok(c);
    }
    let hil = dir.join("hil");
    if hil.is_file() {
        let mut c = Command::new(hil);
        c.arg(sub);
        return Ok(c);
    }
    bail!(
        "{name} is not beside {} (build the workspace)",
        me.display()
    )
}

/// A child process stopped (SIGTERM, then SIGKILL) on drop.
struct Proc {
    child: Child,
    what: &'static str,
}

impl Proc {
    fn spawn(mut cmd: Command, what: &'static str, log: &Path) -> Result<Self> {
        let log = std::fs::File::create(log)?;
        let child = cmd
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .with_context(|| format!("starting {what}"))?;
        Ok(Self { child, what })
    }

    fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// utime + stime so far, s.
    fn cpu_s(&self) -> Option<f64> {
        let stat = std::fs::read_to_string(format!("/proc/{}/stat", self.pid())).ok()?;
        let rest = &stat[stat.rfind(')')? + 2..];
        let f: Vec<&str> = rest.split_whitespace().collect();
        let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
        // SAFETY: sysconf has no preconditions.
        let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
        Some(ticks / hz)
    }

    fn stop(&mut self) {
        // SAFETY: kill on a pid we own.
        unsafe { libc::kill(self.pid(), libc::SIGTERM) };
        let until = Instant::now() + Duration::from_secs(5);
        while Instant::now() < until {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        eprintln!("hil-jitter bench: {} ignored SIGTERM; killed", self.what);
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.stop();
        }
    }
}

/// The experiment of the loop benchmarks: integral action plus feedforward and the
/// nominal inverse, stable at every rate (kp = 3 is unstable below ~46.5 kHz), tracking
/// the dissertation's 10 Hz, 25 µm sine.
fn timing_experiment(name: &str, rate_hz: f64, duration_s: f64) -> String {
    PiFfSine::new(name, "realtime", rate_hz, duration_s)
        .kp(0.0)
        // This VM's host pauses it for milliseconds now and then: a lost peer is 100 ms
        // silent.
        .set(format!(
            "on_missed_sample = \"hold\"\npeer_lost_after = {}",
            (rate_hz * 0.1) as u64
        ))
        .evaluate(format!("skip_s = {:?}", (duration_s * 0.2).min(2.0)))
        .text()
}

/// Table 3.1's loop: PI kp = 3, ki = 50, g = 1 with the nominal inverse, at `freq` Hz.
fn papers_experiment(
    name: &str,
    mode: &str,
    rate_hz: f64,
    freq: f64,
    duration: Option<f64>,
) -> (String, f64) {
    // The integrator settles within ~1 s; evaluated over the last two periods.
    let duration = duration.unwrap_or(1.2f64.max(3.0 / freq) + 2.0 / freq);
    let text = PiFfSine::new(name, mode, rate_hz, duration)
        .frequency(freq)
        .set(format!(
            "on_missed_sample = \"hold\"\npeer_lost_after = {}",
            (rate_hz * 0.1) as u64
        ))
        .evaluate("last_periods = 2.0")
        .text();
    (text, duration)
}

struct Bench<'a> {
    opts: &'a BenchOptions,
    stop: &'static AtomicBool,
    rig_base: String,
    runs: usize,
    report: BenchReport,
    cyclictest_late_pct: Option<f64>,
}

/// The percentiles of `metric` in a daemon summary.
fn pct(summary: &Value, metric: &str) -> Option<Percentiles> {
    serde_json::from_value(summary["timing"][metric].clone()).ok()
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

impl Bench<'_> {
    fn rig(&mut self) -> String {
        self.runs += 1;
        format!("{}-{}", self.rig_base, self.runs)
    }

    fn dir(&self, name: &str) -> Result<PathBuf> {
        let d = self.opts.out.join(name);
        std::fs::create_dir_all(&d)?;
        Ok(d)
    }

    fn secs(&self, full: f64) -> f64 {
        (full * self.opts.scale).max(0.5)
    }

    fn row(&mut self, row: Row) {
        let verdict = match row.met {
            Some(true) => " (met)",
            Some(false) => " (NOT met)",
            None => "",
        };
        eprintln!(
            "hil-jitter bench: {}: {:.3} {}{}",
            row.what, row.value, row.unit, verdict
        );
        self.report.rows.push(row);
    }

    fn daemon_config(&self, rig: &str, dir: &Path) -> Result<PathBuf> {
        let text = format!(
            r#"rig = "{rig}"
output_dir = "{}"
[realtime]
priority = {}
cpu = {}
lock_memory = true
prefault_stack_kib = 256
cpu_dma_latency_us = 0
wake = "auto"
[idle]
heartbeat_ms = 100
safe_output = 0.0
[recording]
enabled = true
csv = false
progress_s = 0.0
"#,
            dir.join("runs").display(),
            self.opts.priority,
            self.opts.cpu
        );
        let p = dir.join("daemon.toml");
        std::fs::write(&p, text)?;
        Ok(p)
    }

    fn start_sim(&self, rig: &str, dir: &Path) -> Result<Proc> {
        let text =
            hil_plant_sim_default().replace("rig = \"default\"", &format!("rig = \"{rig}\""));
        let cfg = dir.join("sim.toml");
        std::fs::write(
            &cfg,
            text.replace("cpu = 0", &format!("cpu = {}", self.opts.peer_cpu)),
        )?;
        let mut cmd = program("hil-plant-sim", "plant-sim")?;
        cmd.arg("--config").arg(&cfg);
        let p = Proc::spawn(cmd, "hil-plant-sim", &dir.join("plant-sim.log"))?;
        // Its timer calibration takes 0.3 s; the daemon waits up to 2 s for READY anyway.
        std::thread::sleep(Duration::from_millis(600));
        Ok(p)
    }

    /// One `hil-daemon --once` run; returns its summary.
    fn daemon_once(&mut self, rig: &str, dir: &Path, experiment: &str) -> Result<Value> {
        let cfg = self.daemon_config(rig, dir)?;
        let exp = dir.join("experiment.toml");
        std::fs::write(&exp, experiment)?;
        let mut cmd = program("hil-daemon", "daemon")?;
        cmd.arg("--config")
            .arg(&cfg)
            .arg("--once")
            .arg(&exp)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(dir.join("daemon.log"))?);
        let out = cmd.output().context("running hil-daemon --once")?;
        let stdout = String::from_utf8_lossy(&out.stdout);
        let summary: Value = serde_json::from_str(stdout.trim()).with_context(|| {
            format!(
                "hil-daemon gave no summary (exit {}); see {}",
                out.status,
                dir.join("daemon.log").display()
            )
        })?;
        std::fs::write(dir.join("summary.json"), stdout.as_bytes())?;
        Ok(summary)
    }

    /// cyclictest's share of wake-ups at least one 100 µs period late, %: what the timer
    /// alone would make overruns of a 10 kHz loop that slept to its deadlines.
    fn late_by_a_period(run: &hil_latency::cyclictest::CyclictestRun) -> Option<f64> {
        let t = run.histogram.threads.first()?;
        let late: u64 = t.buckets.iter().skip(100).sum::<u64>() + t.overflows;
        let all = t.buckets.iter().sum::<u64>() + t.overflows;
        (all > 0).then(|| 100.0 * late as f64 / all as f64)
    }

    fn cyclictest(&mut self) -> Option<Percentiles> {
        if !hil_latency::cyclictest::available(&self.opts.cyclictest) {
            self.report.skipped.push(format!(
                "cyclictest: {} is not installed (Debian package rt-tests)",
                self.opts.cyclictest
            ));
            return None;
        }
        let secs = self.secs(60.0).round().max(1.0) as u64;
        let cfg = hil_latency::cyclictest::CyclictestConfig {
            binary: self.opts.cyclictest.clone(),
            priority: Some(self.opts.priority),
            cpu: Some(self.opts.cpu),
            interval_us: 100,
            loops: None,
            duration_s: Some(secs),
            histogram_us: crate::compare::CYCLICTEST_BUCKETS_US,
            mlock: true,
            extra_args: Vec::new(),
        };
        eprintln!("hil-jitter bench: cyclictest {}", cfg.args().join(" "));
        match hil_latency::cyclictest::run(&cfg) {
            Ok(run) => {
                let _ = std::fs::write(self.opts.out.join("cyclictest-100us.txt"), &run.stdout);
                let p = run.percentiles;
                self.report
                    .distributions
                    .push(("cyclictest 10 kHz".into(), p));
                self.cyclictest_late_pct = Self::late_by_a_period(&run);
                Some(p)
            }
            Err(e) => {
                self.report.skipped.push(format!("cyclictest: {e}"));
                None
            }
        }
    }

    fn raw_ipc(&mut self) -> Result<Percentiles> {
        let secs = self.secs(30.0);
        let opts = crate::ipc::IpcOptions {
            wait: crate::ipc::Wait::Busy,
            period_ns: 100_000,
            loops: (secs * 10_000.0) as u64,
            rt: hil_rt::RtRequest {
                lock_memory: true,
                prefault_stack_bytes: 256 * 1024,
                prefault_heap_bytes: 0,
                priority: Some(self.opts.priority),
                cpu: Some(self.opts.cpu),
            },
            peer_cpu: Some(self.opts.peer_cpu),
            peer_priority: Some(70),
        };
        eprintln!(
            "hil-jitter bench: raw iceoryx2 round trip, {} s at 10 kHz",
            secs
        );
        let progress = std::sync::Arc::new(crate::ipc::IpcProgress::default());
        let peer = crate::app::peer_command()?;
        let stop = self.stop;
        let opts2 = opts.clone();
        // The measuring thread becomes SCHED_FIFO; keep this one as it is.
        let run = std::thread::Builder::new()
            .name("bench-ipc".into())
            .spawn(move || crate::ipc::run(&opts2, peer, stop, progress))?
            .join()
            .map_err(|_| anyhow::anyhow!("the ipc thread panicked"))??;
        let p = run.hist.percentiles();
        crate::output::write_hist(&self.opts.out, "ipc-busy-100us", &run.hist)?;
        self.report
            .distributions
            .push(("raw iceoryx2 round trip".into(), p));
        Ok(p)
    }

    /// The daemon's loop at `rate_hz` for `secs`; returns its summary.
    fn daemon_loop(&mut self, rate_hz: f64, secs: f64) -> Result<(Value, bool)> {
        let label = format!("{}khz", rate_hz / 1000.0);
        let dir = self.dir(&format!("loop-{label}"))?;
        let rig = self.rig();
        // Spinning through whole periods (the 20 µs and 10 µs periods): the kernel would
        // stall both loop and peer 50 ms every second.
        let unthrottled = self.opts.unthrottle && rate_hz >= 50_000.0;
        let _guard = if unthrottled {
            Some(ThrottleOff::engage()?)
        } else {
            None
        };
        let _sim = self.start_sim(&rig, &dir)?;
        eprintln!(
            "hil-jitter bench: daemon loop at {} kHz for {secs} s{}",
            rate_hz / 1000.0,
            if unthrottled {
                ", RT throttling off"
            } else {
                ""
            }
        );
        let exp = timing_experiment(&format!("bench-{label}"), rate_hz, secs);
        let s = self.daemon_once(&rig, &dir, &exp)?;
        Ok((s, unthrottled))
    }

    fn papers_loop(&mut self, freq: f64, mode: &str) -> Result<Value> {
        let dir = self.dir(&format!("papers-{freq}hz-{mode}"))?;
        let rig = self.rig();
        let realtime = mode == "realtime";
        let _guard = if realtime && self.opts.unthrottle {
            Some(ThrottleOff::engage()?)
        } else {
            None
        };
        let _sim = self.start_sim(&rig, &dir)?;
        let (exp, _) = papers_experiment(
            &format!("papers-{freq}hz-{mode}"),
            mode,
            50_000.0,
            freq,
            None,
        );
        self.daemon_once(&rig, &dir, &exp)
    }

    fn lockstep_throughput(&mut self) -> Result<Value> {
        let dir = self.dir("lockstep")?;
        let rig = self.rig();
        let _sim = self.start_sim(&rig, &dir)?;
        let secs = self.secs(1.5);
        let (exp, _) = papers_experiment(
            "lockstep-throughput",
            "lockstep",
            200_000.0,
            10.0,
            Some(secs),
        );
        self.daemon_once(&rig, &dir, &exp)
    }

    /// CPU of an idle I/O peer beside an idle daemon, over `secs`.
    fn idle_cpu(&mut self, peer: &str, secs: f64) -> Result<f64> {
        let dir = self.dir(&format!("idle-{peer}"))?;
        let rig = self.rig();
        let mut procs = Vec::new();
        let peer_proc = match peer {
            "plant-sim" => self.start_sim(&rig, &dir)?,
            _ => {
                let link = dir.join("board.tty");
                let mut emu = program("hil-daq-emulator", "daq-emulator")?;
                emu.arg("--link")
                    .arg(&link)
                    .arg("--cpu")
                    .arg(self.opts.peer_cpu.to_string());
                procs.push(Proc::spawn(
                    emu,
                    "hil-daq-emulator",
                    &dir.join("emulator.log"),
                )?);
                let until = Instant::now() + Duration::from_secs(5);
                while !link.exists() && Instant::now() < until {
                    std::thread::sleep(Duration::from_millis(20));
                }
                let cfg = dir.join("daq.toml");
                std::fs::write(
                    &cfg,
                    hil_daq_default()
                        .replace("rig = \"default\"", &format!("rig = \"{rig}\""))
                        .replace("/dev/ttyACM0", &link.display().to_string()),
                )?;
                let mut daq = program("hil-daq", "daq")?;
                daq.arg("--config").arg(&cfg);
                Proc::spawn(daq, "hil-daq", &dir.join("daq.log"))?
            }
        };
        let cfg = self.daemon_config(&rig, &dir)?;
        let mut d = program("hil-daemon", "daemon")?;
        d.arg("--config").arg(&cfg);
        let _daemon = Proc::spawn(d, "hil-daemon", &dir.join("daemon.log"))?;
        // Past start-up (calibrations, handshakes) before measuring.
        std::thread::sleep(Duration::from_secs(2));
        let c0 = peer_proc.cpu_s().context("reading the peer's CPU time")?;
        let t0 = Instant::now();
        std::thread::sleep(Duration::from_secs_f64(secs));
        let c1 = peer_proc.cpu_s().context("reading the peer's CPU time")?;
        Ok(100.0 * (c1 - c0) / t0.elapsed().as_secs_f64())
    }

    /// The 10 kHz loop with the lab console open on it, against the same loop with it
    /// closed, on a service daemon fed by `hil run`: the console and its page share the
    /// non-real-time core with the peer, and must not reach the loop.
    ///
    /// Both sides come from one run, in blocks of 2 s: separate runs each calibrate their
    /// own spin margin and meet the machine in another mood, and on this kind of VM their
    /// wake-up p99s differ fifteenfold with nothing changed (0.15 to 2.4 µs over five runs
    /// of 7.5–30 s with the console closed), which no 10 % criterion survives. Within one run the
    /// margin is the same for both sides; each round of four blocks holds two of each, in
    /// an order that does not repeat ([`console_plan`]). A side's figure is the median of
    /// its blocks' p99s: a second of bad host lands in one block or two, and pooled it
    /// would decide the p99 of a whole side. Half the closed blocks against the other half
    /// show what the comparison can resolve.
    fn console_rows(&mut self) -> Result<()> {
        let block_s = CONSOLE_BLOCK_S;
        let rounds = (self.secs(CONSOLE_ROUNDS * 4.0 * block_s) / (4.0 * block_s))
            .round()
            .max(2.0) as usize;
        let plan = console_plan(rounds);
        let blocks = plan.len();
        let guard_s = 0.25;
        // Lead-in past the run's start, and a tail so the last block ends inside the run.
        let lead_s = 1.0;
        let run_s = lead_s + blocks as f64 * block_s + 1.0;
        eprintln!(
            "hil-jitter bench: 10 kHz for {run_s:.0} s as a service, console closed or open in {blocks} blocks of {block_s} s"
        );
        let label = "console";
        let dir = self.dir(label)?;
        let rig = self.rig();
        let _sim = self.start_sim(&rig, &dir)?;
        let cfg = self.daemon_config(&rig, &dir)?;
        let mut d = program("hil-daemon", "daemon")?;
        d.arg("--config").arg(&cfg);
        let _daemon = Proc::spawn(d, "hil-daemon", &dir.join("daemon.log"))?;
        wait_for_daemon(&rig, &dir)?;
        let exp = dir.join("experiment.toml");
        std::fs::write(&exp, timing_experiment(label, 10_000.0, run_s))?;
        let runs = dir.join("runs");
        let mut run = program("hil", "run")?
            .arg("--rig")
            .arg(&rig)
            .arg(&exp)
            .arg("--json")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(dir.join("hil-run.log"))?)
            .spawn()
            .context("starting hil run")?;
        // The run directory appears just before the first cycle.
        let until = Instant::now() + Duration::from_secs(30);
        while !std::fs::read_dir(&runs).is_ok_and(|mut d| d.next().is_some()) {
            if Instant::now() >= until || run.try_wait()?.is_some() {
                bail!(
                    "the console run did not start; see {}",
                    dir.join("hil-run.log").display()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_secs_f64(lead_s));
        let first_ms = unix_ms();
        let (mut bytes, mut cpu_s, mut wall_s) = (0u64, 0.0, 0.0);
        for (b, &open) in plan.iter().enumerate() {
            let end = Duration::from_secs_f64((b + 1) as f64 * block_s);
            if self.stop.load(Ordering::Relaxed) {
                bail!("interrupted");
            }
            let page = if open {
                Some(ConsoleLoad::start(
                    &rig,
                    &dir,
                    &format!("console-{b}.log"),
                    self.opts.cpu,
                )?)
            } else {
                None
            };
            let left = (first_ms as f64 / 1e3 + end.as_secs_f64()) - unix_ms() as f64 / 1e3;
            std::thread::sleep(Duration::from_secs_f64(left.max(0.0)));
            if let Some(p) = page {
                let (n, cpu, wall) = p.stop()?;
                bytes += n;
                cpu_s += cpu;
                wall_s += wall;
            }
        }
        let out = run.wait_with_output().context("waiting for hil run")?;
        let stdout = String::from_utf8_lossy(&out.stdout);
        let summary: Value = serde_json::from_str(stdout.trim()).with_context(|| {
            format!(
                "hil run gave no summary (exit {}); see {}",
                out.status,
                dir.join("hil-run.log").display()
            )
        })?;
        std::fs::write(dir.join("summary.json"), stdout.as_bytes())?;
        let run_dir = PathBuf::from(summary["output_dir"].as_str().unwrap_or_default());
        let manifest: Value = serde_json::from_str(
            &std::fs::read_to_string(run_dir.join("manifest.json"))
                .with_context(|| format!("reading the manifest in {}", run_dir.display()))?,
        )?;
        let start_ms = manifest["start_unix_ms"]
            .as_u64()
            .context("the console run's manifest has no start_unix_ms")?;
        let records = hil_recorder::read_npy(&run_dir.join("telemetry.npy"))
            .with_context(|| format!("reading the telemetry in {}", run_dir.display()))?;
        let first_s = (first_ms as f64 - start_ms as f64) / 1e3;
        let blocks_of = ConsoleBlocks::sort(&records, first_s, block_s, &plan, guard_s);
        let (closed, open) = (
            blocks_of.pooled(Blocks::Closed),
            blocks_of.pooled(Blocks::Open),
        );
        let wake = |s: &ConsoleSide| s.wake_p99_us();
        let exchange = |s: &ConsoleSide| s.exchange_p99_us();
        let aa = |metric: fn(&ConsoleSide) -> f64| {
            blocks_of.median_p99(Blocks::ClosedEven, metric)
                / blocks_of.median_p99(Blocks::ClosedOdd, metric)
        };
        let note = format!(
            "one {run_s:.0} s run in {blocks} blocks of {block_s} s, in each round of four two \
             closed and two open, {guard_s} s either side of each switch left out; each side's \
             figure is the median of its blocks' p99s. Closed: {}; blocks with a wake-up p99 \
             over 1 µs {}; pooled p99 wake-up {:.2} µs, exchange {:.2} µs. Open: {}; blocks \
             with a wake-up p99 over 1 µs {}; pooled p99 wake-up {:.2} µs, exchange {:.2} µs; \
             the console used {:.1} % of a core and its page received {:.1} MB. Closed against \
             closed (alternate closed blocks): wake-up {:.2}×, exchange {:.2}×",
            closed.words(),
            blocks_of.over(Blocks::Closed, 1.0),
            closed.wake_p99_us(),
            closed.exchange_p99_us(),
            open.words(),
            blocks_of.over(Blocks::Open, 1.0),
            open.wake_p99_us(),
            open.exchange_p99_us(),
            100.0 * cpu_s / wall_s.max(1e-9),
            bytes as f64 / 1e6,
            aa(wake),
            aa(exchange),
        );
        for (words, metric) in [
            ("wake-up", wake as fn(&ConsoleSide) -> f64),
            ("exchange", exchange),
        ] {
            self.row(ratio_row(
                &format!("10 kHz {words} p99, console open"),
                blocks_of.median_p99(Blocks::Open, metric),
                "µs",
                Some((
                    "console closed",
                    blocks_of.median_p99(Blocks::Closed, metric),
                )),
                Some(("≤ 1.1× closed", 1.1)),
                &note,
            ));
        }
        Ok(())
    }
}

/// Rounds of the console comparison's full length, each of four blocks, two closed and
/// two open.
const CONSOLE_ROUNDS: f64 = 8.0;
/// A block: the console starts and its page connects within a few hundred ms, and a block
/// must be mostly steady state.
const CONSOLE_BLOCK_S: f64 = 2.0;

/// Which blocks of the console comparison have the console open: in each round of four,
/// two closed and two open in an order drawn from a fixed seed. A fixed pattern lines up
/// with whatever on the machine recurs at its own period (on this VM a second of late
/// wake-ups every 9 s, against a round of 8 s, fell on the same block of every round).
fn console_plan(rounds: usize) -> Vec<bool> {
    const ORDERS: [[bool; 4]; 6] = [
        [false, false, true, true],
        [false, true, false, true],
        [false, true, true, false],
        [true, false, false, true],
        [true, false, true, false],
        [true, true, false, false],
    ];
    let mut x: u64 = 0x5eed_c0de;
    (0..rounds)
        .flat_map(|_| {
            // splitmix64
            x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = x;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ORDERS[((z ^ (z >> 31)) % 6) as usize]
        })
        .collect()
}

fn unix_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// One side of the console comparison: the cycles of its blocks.
struct ConsoleSide {
    wake: hil_latency::LatencyHistogram,
    exchange: hil_latency::LatencyHistogram,
    cycles: u64,
    missed: u64,
    overruns: u64,
}

impl ConsoleSide {
    fn new() -> Self {
        Self {
            wake: hil_latency::LatencyHistogram::new(),
            exchange: hil_latency::LatencyHistogram::new(),
            cycles: 0,
            missed: 0,
            overruns: 0,
        }
    }

    fn add(&mut self, r: &hil_recorder::Record, skipped: u64) {
        self.cycles += 1;
        self.overruns += skipped;
        self.wake.record(u64::from(r.wake_latency));
        // A missed sample has no round trip; the daemon's own histogram leaves it out too.
        if r.y.is_nan() {
            self.missed += 1;
        } else {
            self.exchange.record(u64::from(r.exchange));
        }
    }

    fn merge(&mut self, other: &ConsoleSide) {
        // Same bounds on both: merging cannot fail.
        let _ = self.wake.merge(&other.wake);
        let _ = self.exchange.merge(&other.exchange);
        self.cycles += other.cycles;
        self.missed += other.missed;
        self.overruns += other.overruns;
    }

    fn wake_p99_us(&self) -> f64 {
        us(self.wake.percentiles().p99)
    }

    fn exchange_p99_us(&self) -> f64 {
        us(self.exchange.percentiles().p99)
    }

    fn words(&self) -> String {
        format!(
            "{} cycles, {} missed, {} overruns",
            self.cycles, self.missed, self.overruns
        )
    }
}

/// The console run's cycles sorted into its blocks.
struct ConsoleBlocks {
    /// Whether each block had the console open.
    plan: Vec<bool>,
    blocks: Vec<ConsoleSide>,
}

/// Which blocks a figure of the console comparison pools.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Blocks {
    Open,
    Closed,
    /// The first, third, … closed block.
    ClosedOdd,
    /// The second, fourth, … closed block.
    ClosedEven,
}

impl ConsoleBlocks {
    /// `first_s`: the first block's start in experiment time; cycles within `guard_s` of a
    /// block's edge belong to no block.
    fn sort(
        records: &[hil_recorder::Record],
        first_s: f64,
        block_s: f64,
        plan: &[bool],
        guard_s: f64,
    ) -> Self {
        let blocks = plan.len();
        let mut out = Self {
            plan: plan.to_vec(),
            blocks: (0..blocks).map(|_| ConsoleSide::new()).collect(),
        };
        let mut prev: Option<u64> = None;
        for r in records {
            // Cycles an overrun skipped leave a gap in seq.
            let skipped = prev.map_or(0, |p| r.seq.saturating_sub(p + 1));
            prev = Some(r.seq);
            let into = r.t - first_s;
            if into < 0.0 {
                continue;
            }
            let b = (into / block_s) as usize;
            let pos = into - b as f64 * block_s;
            if b >= blocks || pos < guard_s || pos >= block_s - guard_s {
                continue;
            }
            out.blocks[b].add(r, skipped);
        }
        out
    }

    /// The chosen blocks' cycles together.
    fn pooled(&self, which: Blocks) -> ConsoleSide {
        let mut c = ConsoleSide::new();
        for (_, s) in self.chosen(which) {
            c.merge(s);
        }
        c
    }

    fn chosen(&self, which: Blocks) -> impl Iterator<Item = (usize, &ConsoleSide)> {
        let mut closed_seen = 0;
        self.blocks
            .iter()
            .enumerate()
            .filter(move |&(b, _)| {
                let open = self.plan[b];
                if !open {
                    closed_seen += 1;
                }
                match which {
                    Blocks::Open => open,
                    Blocks::Closed => !open,
                    Blocks::ClosedOdd => !open && closed_seen % 2 == 1,
                    Blocks::ClosedEven => !open && closed_seen % 2 == 0,
                }
            })
            .filter(|(_, s)| s.cycles > 0)
    }

    /// "k of n": the chosen blocks whose wake-up p99 is over `us`.
    fn over(&self, which: Blocks, us: f64) -> String {
        let p: Vec<f64> = self.chosen(which).map(|(_, s)| s.wake_p99_us()).collect();
        format!("{} of {}", p.iter().filter(|&&v| v > us).count(), p.len())
    }

    /// The median over the chosen blocks of each block's own p99 of `metric`, µs.
    fn median_p99(&self, which: Blocks, metric: fn(&ConsoleSide) -> f64) -> f64 {
        let mut v: Vec<f64> = self.chosen(which).map(|(_, s)| metric(s)).collect();
        median(&mut v)
    }
}

/// The median; NaN for none.
fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        (v[m - 1] + v[m]) / 2.0
    }
}

/// Waits until the rig's daemon answers `hil status`.
fn wait_for_daemon(rig: &str, dir: &Path) -> Result<()> {
    let until = Instant::now() + Duration::from_secs(15);
    loop {
        let ok = program("hil", "status")?
            .arg("--rig")
            .arg(rig)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if ok {
            return Ok(());
        }
        if Instant::now() >= until {
            bail!(
                "the daemon of rig {rig} did not answer within 15 s; see {}",
                dir.join("daemon.log").display()
            );
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// `hil console` with one page open on it: a WebSocket client that reads everything the
/// console sends (scope chunks, state, timing), as a browser on a lab member's machine
/// would. Its rendering costs nothing on the rig; the console's own work does.
struct ConsoleLoad {
    console: Proc,
    started: Instant,
    stop: std::sync::Arc<AtomicBool>,
    reader: std::thread::JoinHandle<std::io::Result<u64>>,
}

impl ConsoleLoad {
    fn start(rig: &str, dir: &Path, log: &str, rt_cpu: usize) -> Result<Self> {
        let log = dir.join(log);
        let mut c = program("hil", "console")?;
        c.arg("--rig")
            .arg(rig)
            .arg("--port")
            .arg("0")
            .arg("--rt-cpu")
            .arg(rt_cpu.to_string())
            .arg("--runs")
            .arg(dir.join("runs"));
        let started = Instant::now();
        let console = Proc::spawn(c, "hil console", &log)?;
        let until = Instant::now() + Duration::from_secs(15);
        let addr = loop {
            let text = std::fs::read_to_string(&log).unwrap_or_default();
            if let Some(a) = text
                .lines()
                .find_map(|l| l.split("http://").nth(1))
                .and_then(|rest| rest.split('/').next())
            {
                break a.to_owned();
            }
            if Instant::now() >= until {
                bail!(
                    "hil console printed no address within 15 s; see {}",
                    log.display()
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        let mut sock = std::net::TcpStream::connect(&addr)
            .with_context(|| format!("connecting to the console at {addr}"))?;
        ws_handshake(&mut sock, &addr)?;
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let reader = std::thread::Builder::new()
            .name("console-page".into())
            .spawn(move || read_until(sock, &flag))?;
        Ok(Self {
            console,
            started,
            stop,
            reader,
        })
    }

    /// Closes the page and the console; the bytes the page received, and the console's
    /// CPU time and wall time from its start, s.
    fn stop(self) -> Result<(u64, f64, f64)> {
        let cpu = self
            .console
            .cpu_s()
            .context("reading the console's CPU time")?;
        let wall = self.started.elapsed().as_secs_f64();
        self.stop.store(true, Ordering::Relaxed);
        let n = self
            .reader
            .join()
            .map_err(|_| anyhow::anyhow!("the console page's reader panicked"))?
            .context("reading the console's WebSocket")?;
        if n == 0 {
            bail!("the console sent its page nothing during the run");
        }
        Ok((n, cpu, wall))
    }
}

/// The opening handshake of RFC 6455 as a browser sends it; the answer must be 101.
fn ws_handshake(sock: &mut std::net::TcpStream, host: &str) -> Result<()> {
    use std::io::{Read, Write};
    write!(
        sock,
        "GET /ws HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    )?;
    sock.set_read_timeout(Some(Duration::from_secs(5)))?;
    let mut head = Vec::new();
    let mut byte = [0u8; 1];
    while !head.ends_with(b"\r\n\r\n") {
        if sock.read(&mut byte)? == 0 || head.len() > 4096 {
            bail!("the console closed the WebSocket handshake");
        }
        head.push(byte[0]);
    }
    let status = String::from_utf8_lossy(&head);
    if !status.starts_with("HTTP/1.1 101") {
        bail!(
            "the console refused the WebSocket: {}",
            status.lines().next().unwrap_or("")
        );
    }
    Ok(())
}

/// Reads and discards until `stop`; the byte count. Server frames are unmasked and the
/// console sends no pings, so nothing needs an answer.
fn read_until(mut sock: std::net::TcpStream, stop: &AtomicBool) -> std::io::Result<u64> {
    use std::io::Read;
    sock.set_read_timeout(Some(Duration::from_millis(200)))?;
    let mut buf = vec![0u8; 64 * 1024];
    let mut n = 0u64;
    while !stop.load(Ordering::Relaxed) {
        match sock.read(&mut buf) {
            Ok(0) => break,
            Ok(k) => n += k as u64,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

fn hil_plant_sim_default() -> String {
    // The simulator's shipped default, read from the program itself so the bench runs
    // what users run.
    program("hil-plant-sim", "plant-sim")
        .ok()
        .and_then(|mut c| c.arg("--print-config").output().ok())
        .map(|o| {
            String::from_utf8_lossy(&o.stdout)
                .lines()
                .filter(|l| !l.starts_with("# from "))
                .collect::<Vec<_>>()
                .join("\n")
        })
        .unwrap_or_default()
}

fn hil_daq_default() -> String {
    program("hil-daq", "daq")
        .ok()
        .and_then(|mut c| c.arg("--print-config").output().ok())
        .map(|o| {
            String::from_utf8_lossy(&o.stdout)
                .lines()
                .filter(|l| !l.starts_with("# from "))
                .collect::<Vec<_>>()
                .join("\n")
        })
        .unwrap_or_default()
}

fn ratio_row(
    what: &str,
    value: f64,
    unit: &str,
    anchor: Option<(&str, f64)>,
    target: Option<(&str, f64)>,
    note: &str,
) -> Row {
    let ratio = anchor.and_then(|(_, a)| (a > 0.0).then(|| value / a));
    let met = match (target, ratio) {
        (Some((_, limit)), Some(r)) => Some(r <= limit),
        _ => None,
    };
    Row {
        what: what.into(),
        value,
        unit: unit.into(),
        anchor: anchor.map(|(l, v)| (l.to_owned(), v)),
        ratio,
        target: target.map(|(t, _)| t.to_owned()),
        met,
        note: note.into(),
    }
}

fn plain_row(what: &str, value: f64, unit: &str, target: Option<(&str, bool)>, note: &str) -> Row {
    Row {
        what: what.into(),
        value,
        unit: unit.into(),
        anchor: None,
        ratio: None,
        target: target.map(|(t, _)| t.to_owned()),
        met: target.map(|(_, m)| m),
        note: note.into(),
    }
}

/// Runs the whole bench.
pub fn run(opts: &BenchOptions, stop: &'static AtomicBool) -> Result<BenchReport> {
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let mut b = Bench {
        opts,
        stop,
        rig_base: format!("bench-{}", std::process::id()),
        runs: 0,
        cyclictest_late_pct: None,
        report: BenchReport {
            started_utc: utc_now(),
            command: opts.command.clone(),
            machine: machine(),
            rows: Vec::new(),
            distributions: Vec::new(),
            skipped: Vec::new(),
        },
    };
    let ct = b.cyclictest();
    let raw = b.raw_ipc()?;
    b.row(plain_row(
        "raw iceoryx2 round trip p99 (busy poll, 10 kHz)",
        us(raw.p99),
        "µs",
        None,
        &format!("p50 {:.1} µs, p99.9 {:.1} µs", us(raw.p50), us(raw.p999)),
    ));
    if let Some(c) = ct {
        b.row(plain_row(
            "cyclictest wake-up p99 (10 kHz)",
            us(c.p99),
            "µs",
            None,
            &format!(
                "p50 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs",
                us(c.p50),
                us(c.p999),
                us(c.max)
            ),
        ));
    }
    for (rate, full_s) in [
        (10_000.0, 60.0),
        (20_000.0, 30.0),
        (50_000.0, 30.0),
        (100_000.0, 30.0),
    ] {
        if stop.load(Ordering::Relaxed) {
            bail!("interrupted");
        }
        let secs = b.secs(full_s);
        let (s, unthrottled) = b.daemon_loop(rate, secs)?;
        let khz = rate / 1000.0;
        let note = format!(
            "{secs} s{}; {}",
            if unthrottled {
                ", RT throttling off"
            } else {
                ""
            },
            s["realtime"]["wake"]["reason"].as_str().unwrap_or("")
        );
        let cycles = s["cycles_planned"].as_f64().unwrap_or(0.0).max(1.0);
        let lost =
            s["missed_samples"].as_f64().unwrap_or(0.0) + s["overruns"].as_f64().unwrap_or(0.0);
        let lost_pct = 100.0 * lost / cycles;
        let wake = pct(&s, "wake_latency").unwrap_or_default();
        let exch = pct(&s, "exchange").unwrap_or_default();
        b.report
            .distributions
            .push((format!("hil-daemon wake-up {khz} kHz"), wake));
        b.report
            .distributions
            .push((format!("hil-daemon exchange {khz} kHz"), exch));
        let end = s["end"]["reason"].as_str().unwrap_or("?").to_owned();
        if rate == 10_000.0 {
            if let Some(c) = ct {
                b.row(ratio_row(
                    "10 kHz wake-up p99",
                    us(wake.p99),
                    "µs",
                    Some(("cyclictest p99", us(c.p99))),
                    Some(("≤ 0.5× cyclictest", 0.5)),
                    &note,
                ));
                b.row(ratio_row(
                    "10 kHz wake-up p99.9",
                    us(wake.p999),
                    "µs",
                    Some(("cyclictest p99.9", us(c.p999))),
                    Some(("≤ 1.0× cyclictest", 1.0)),
                    &note,
                ));
            }
            b.row(ratio_row(
                "10 kHz exchange p99",
                us(exch.p99),
                "µs",
                Some(("raw iceoryx2 p99", us(raw.p99))),
                Some(("≤ 1.5× raw iceoryx2", 1.5)),
                &note,
            ));
        }
        if rate == 10_000.0 {
            if let Some(late) = b.cyclictest_late_pct {
                let overrun_pct = 100.0 * s["overruns"].as_f64().unwrap_or(0.0) / cycles;
                b.row(ratio_row(
                    "10 kHz overruns (deadline passed by a whole period)",
                    overrun_pct,
                    "%",
                    Some(("cyclictest wake-ups ≥ 100 µs late", late)),
                    None,
                    "what the machine's own pauses cost any 10 kHz loop",
                ));
            }
        }
        let target = match rate as u64 {
            10_000 => Some(("< 0.1 %", lost_pct < 0.1)),
            50_000 => Some(("< 0.5 %", lost_pct < 0.5)),
            _ => None,
        };
        b.row(plain_row(
            &format!("{khz} kHz missed samples + overruns"),
            lost_pct,
            "%",
            target,
            &format!(
                "{} missed, {} overruns of {} cycles; wake-up p99 {:.1} µs, exchange p99 {:.1} µs; end: {end}",
                s["missed_samples"], s["overruns"], cycles, us(wake.p99), us(exch.p99)
            ),
        ));
    }
    b.console_rows()?;
    for freq in [10.0, 100.0] {
        let rt = b.papers_loop(freq, "realtime")?;
        let ls = b.papers_loop(freq, "lockstep")?;
        let e_rt = rt["tracking"]["max_abs_error"].as_f64().unwrap_or(f64::NAN);
        let e_ls = ls["tracking"]["max_abs_error"].as_f64().unwrap_or(f64::NAN);
        let mut row = ratio_row(
            &format!("Table 3.1 PI at {freq} Hz, realtime 50 kHz: max |e|"),
            e_rt,
            "µm",
            Some(("lockstep 50 kHz", e_ls)),
            None,
            &format!(
                "{} missed, {} overruns; RT throttling off: {}",
                rt["missed_samples"], rt["overruns"], opts.unthrottle
            ),
        );
        row.target = Some("within 5 % of lockstep".into());
        row.met = row.ratio.map(|r| (r - 1.0).abs() <= 0.05);
        b.row(row);
    }
    let ls = b.lockstep_throughput()?;
    let cps = ls["cycles_per_s"].as_f64().unwrap_or(0.0);
    b.row(plain_row(
        "lockstep throughput over iceoryx2 (demo experiment, recorded)",
        cps,
        "cycles/s",
        Some(("≥ 300000", cps >= 300_000.0)),
        &format!(
            "{} cycles in {:.2} s",
            ls["cycles_done"],
            ls["elapsed_s"].as_f64().unwrap_or(0.0)
        ),
    ));
    let idle_s = b.secs(5.0);
    for peer in ["plant-sim", "daq"] {
        match b.idle_cpu(peer, idle_s) {
            Ok(pct) => b.row(plain_row(
                &format!("idle hil-{peer} CPU beside an idle daemon"),
                pct,
                "% of a core",
                Some(("< 5 %", pct < 5.0)),
                &format!("over {idle_s} s"),
            )),
            Err(e) => b.report.skipped.push(format!("idle hil-{peer}: {e:#}")),
        }
    }
    let report = b.report;
    write_outputs(opts, &report)?;
    Ok(report)
}

/// The UTC time as `YYYYMMDDTHHMMSSZ`, for directory names.
pub fn utc_stamp() -> String {
    utc_now().replace(['-', ':'], "")
}

fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let days = secs / 86_400;
    let (h, m, s) = (secs % 86_400 / 3600, secs % 3600 / 60, secs % 60);
    // Civil from days (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let mo = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if mo <= 2 { y + 1 } else { y };
    format!("{y:04}-{mo:02}-{d:02}T{h:02}:{m:02}:{s:02}Z")
}

fn fmt_value(v: f64, unit: &str) -> String {
    if !v.is_finite() {
        return "—".into();
    }
    match unit {
        "cycles/s" => format!("{:.0} cycles/s", v),
        "%" | "% of a core" => format!("{v:.3} {unit}"),
        "µm" => format!("{v:.4} µm"),
        _ => format!("{v:.1} {unit}"),
    }
}

/// The Markdown table (the README's timing section).
pub fn markdown(r: &BenchReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Measured by `{}` on {} ({}).\n",
        r.command,
        r.machine.line(),
        r.started_utc
    );
    s.push_str("| measurement | value | against | ratio | goal | met |\n");
    s.push_str("|---|---:|---|---:|---|:---:|\n");
    for row in &r.rows {
        let against = row.anchor.as_ref().map_or(String::new(), |(l, v)| {
            format!("{l} {}", fmt_value(*v, &row.unit))
        });
        let ratio = row.ratio.map_or(String::new(), |x| format!("{x:.2}"));
        let met = match row.met {
            Some(true) => "yes",
            Some(false) => "**no**",
            None => "",
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} |",
            row.what,
            fmt_value(row.value, &row.unit),
            against,
            ratio,
            row.target.as_deref().unwrap_or(""),
            met
        );
    }
    s.push('\n');
    for row in &r.rows {
        if !row.note.is_empty() {
            let _ = writeln!(s, "- {}: {}", row.what, row.note);
        }
    }
    for sk in &r.skipped {
        let _ = writeln!(s, "- not measured: {sk}");
    }
    s
}

/// The README markers around the generated section.
pub const README_BEGIN: &str =
    "<!-- bench:begin (generated by hil-jitter bench --readme; do not edit) -->";
/// The end marker.
pub const README_END: &str = "<!-- bench:end -->";

/// `readme` with the section between the markers replaced by `section`.
pub fn splice_readme(readme: &str, section: &str) -> Result<String> {
    let (Some(b), Some(e)) = (readme.find(README_BEGIN), readme.find(README_END)) else {
        bail!("the README has no {README_BEGIN} … {README_END} section");
    };
    if e < b {
        bail!("the README's bench markers are out of order");
    }
    Ok(format!(
        "{}{README_BEGIN}\n{section}{}",
        &readme[..b],
        &readme[e..]
    ))
}

fn write_outputs(opts: &BenchOptions, r: &BenchReport) -> Result<()> {
    std::fs::write(
        opts.out.join("bench.json"),
        serde_json::to_string_pretty(r)?,
    )?;
    let md = markdown(r);
    std::fs::write(opts.out.join("bench.md"), &md)?;
    let dists: Vec<crate::report::Dist> = r
        .distributions
        .iter()
        .filter(|(n, _)| !n.contains("exchange"))
        .map(|(n, p)| crate::report::Dist {
            label: n.clone(),
            source: opts.out.clone(),
            percentiles: *p,
            hist: None,
        })
        .collect();
    if !dists.is_empty() {
        crate::plots::write(
            &opts.out.join("wake-up"),
            &format!("wake-up latency: {}", r.machine.line()),
            &dists,
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    if let Some(readme) = &opts.readme {
        let text = std::fs::read_to_string(readme)
            .with_context(|| format!("reading {}", readme.display()))?;
        std::fs::write(readme, splice_readme(&text, &md)?)
            .with_context(|| format!("writing {}", readme.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_console_plan_balances_each_round_and_does_not_repeat() {
        let plan = console_plan(8);
        assert_eq!(plan, console_plan(8), "the same order every run");
        assert_eq!(plan.len(), 32);
        for round in plan.chunks(4) {
            assert_eq!(round.iter().filter(|&&o| o).count(), 2, "{plan:?}");
        }
        let distinct: std::collections::HashSet<&[bool]> = plan.chunks(4).collect();
        assert!(distinct.len() >= 3, "{plan:?}");
    }

    fn rec(seq: u64, t: f64, wake: u32, exchange: u32, missed: bool) -> hil_recorder::Record {
        hil_recorder::Record {
            seq,
            t,
            r: 0.0,
            y: if missed { f64::NAN } else { 0.0 },
            u: 0.0,
            e: 0.0,
            wake_latency: wake,
            exchange,
            compute: 0,
            sample_to_actuation: 0,
            flags: 0,
        }
    }

    #[test]
    fn console_blocks_sort_cycles_by_time_and_judge_by_the_median() {
        // Four 1 s blocks from t = 0.505, closed, open, open, closed; 100 cycles a second.
        let plan = [false, true, true, false];
        let mut records = Vec::new();
        let mut seq = 0;
        while seq < 500 {
            let t = seq as f64 / 100.0;
            let b = (t - 0.505).floor();
            // Block 3 is a bad second of the host: every cycle late by 50 µs.
            let wake = if b == 3.0 {
                50_000
            } else {
                100 + b.max(0.0) as u32 * 10
            };
            // One overrun (a skipped cycle) and one missed sample in block 1.
            if seq == 200 {
                seq += 1;
                continue;
            }
            records.push(rec(seq, t, wake, 3_000, seq == 210));
            seq += 1;
        }
        let blocks = ConsoleBlocks::sort(&records, 0.505, 1.0, &plan, 0.2);
        // Cycles within 0.2 s of a block's edge belong to none: 60 of each block's 100.
        assert_eq!(blocks.blocks[0].cycles, 60);
        assert_eq!(
            blocks.blocks[1].cycles, 59,
            "the skipped cycle is not there"
        );
        assert_eq!(blocks.blocks[1].overruns, 1);
        assert_eq!(blocks.blocks[1].missed, 1);
        assert_eq!(blocks.blocks[1].exchange.len(), 58);
        let open = blocks.pooled(Blocks::Open);
        assert_eq!(open.cycles, 119);
        // Closed: blocks 0 (100 ns) and 3 (50 µs); the median of two is their mean.
        let wake = |s: &ConsoleSide| s.wake_p99_us();
        let closed = blocks.median_p99(Blocks::Closed, wake);
        assert!((closed - 25.05).abs() < 0.1, "{closed}");
        let open = blocks.median_p99(Blocks::Open, wake);
        assert!((open - 0.115).abs() < 0.01, "{open}");
        assert_eq!(blocks.over(Blocks::Closed, 1.0), "1 of 2");
        assert_eq!(blocks.over(Blocks::Open, 1.0), "0 of 2");
        // Alternate closed blocks: the first closed block, then the second.
        assert!(blocks.median_p99(Blocks::ClosedOdd, wake) < 1.0);
        assert!(blocks.median_p99(Blocks::ClosedEven, wake) > 40.0);
    }

    #[test]
    fn the_median_of_none_is_nan() {
        assert!(median(&mut []).is_nan());
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), 2.5);
    }

    #[test]
    fn the_readme_section_is_replaced_between_its_markers() {
        let readme = format!("a\n{README_BEGIN}\nold\n{README_END}\nb\n");
        let out = splice_readme(&readme, "new\n").unwrap();
        assert_eq!(out, format!("a\n{README_BEGIN}\nnew\n{README_END}\nb\n"));
        assert!(splice_readme("no markers", "x").is_err());
    }

    #[test]
    fn utc_is_iso() {
        let t = utc_now();
        assert_eq!(t.len(), 20, "{t}");
        assert!(t.ends_with('Z') && t.as_bytes()[10] == b'T', "{t}");
    }

    #[test]
    fn ratio_rows_judge_against_their_anchor() {
        let r = ratio_row(
            "x",
            10.0,
            "µs",
            Some(("a", 40.0)),
            Some(("≤ 0.5×", 0.5)),
            "",
        );
        assert_eq!(r.ratio, Some(0.25));
        assert_eq!(r.met, Some(true));
        let r = ratio_row(
            "x",
            30.0,
            "µs",
            Some(("a", 40.0)),
            Some(("≤ 0.5×", 0.5)),
            "",
        );
        assert_eq!(r.met, Some(false));
        let md = markdown(&BenchReport {
            started_utc: "t".into(),
            command: "c".into(),
            machine: machine(),
            rows: vec![r],
            distributions: vec![],
            skipped: vec!["y".into()],
        });
        assert!(
            md.contains("| x | 30.0 µs | a 40.0 µs | 0.75 | ≤ 0.5× | **no** |"),
            "{md}"
        );
        assert!(md.contains("not measured: y"), "{md}");
    }
}
