//! Helpers for the cross-process tests: locate the `hil` binary cargo built beside the
//! test executable, start simulator processes on a private rig, build experiments.
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use hil_daemon::cycle::{run, Monotonic, Observer, Recorder, RunControl, RunOutcome};
use hil_daemon::experiment::Experiment;
pub use hil_daemon::experiment_text::PiFfSine;
use hil_exchange::{DaemonLink, Endpoint, Loopback};
use hil_plant_sim::{SimConfig, Simulator};

pub mod fault_matrix;

/// The multi-call `hil` program of this build: this package's `hil-under-test` binary,
/// which cargo builds beside the test executables whenever this package is tested.
pub fn hil_binary() -> PathBuf {
    let exe = std::env::current_exe().expect("current_exe");
    let dir = exe.parent().and_then(|d| d.parent()).expect("target dir");
    let bin = dir.join("hil-under-test");
    assert!(
        bin.exists(),
        "{} is missing: run the tests with cargo so the binary is built",
        bin.display()
    );
    bin
}

/// A rig name no other test or process uses.
pub fn rig(tag: &str) -> String {
    format!("t-{tag}-{}", std::process::id())
}

/// A running `hil plant-sim` on `rig`, killed (SIGKILL) on drop if still alive.
pub struct SimProcess {
    /// The child.
    pub child: Child,
    _config: Option<tempfile::TempPath>,
}

mod tempfile {
    use std::path::{Path, PathBuf};

    /// A file removed on drop.
    pub struct TempPath(pub PathBuf);

    impl Drop for TempPath {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }

    impl AsRef<Path> for TempPath {
        fn as_ref(&self) -> &Path {
            &self.0
        }
    }
}

impl SimProcess {
    /// Starts a simulator for `rig` with `config` (TOML) or the built-in default.
    pub fn start(rig: &str, config: Option<&str>) -> Self {
        Self::spawn(rig, config, &[])
    }

    /// Starts a simulator for `rig` with `config` (TOML) and further arguments (e.g.
    /// `--priority 70`), pinned to core 0 as [`SimProcess::start`] does.
    pub fn start_with(rig: &str, config: &str, extra: &[&str]) -> Self {
        Self::spawn(rig, Some(config), extra)
    }

    fn spawn(rig: &str, config: Option<&str>, extra: &[&str]) -> Self {
        let mut cmd = Command::new(hil_binary());
        // Off the daemon's core (1 by default): a SCHED_FIFO daemon busy-polling for the
        // reply would otherwise keep the simulator from running until the poll times out.
        cmd.args(["plant-sim", "--rig", rig, "--cpu", "0"]);
        let cfg_file = config.map(|text| {
            let p = std::env::temp_dir().join(format!("{rig}-sim.toml"));
            std::fs::write(&p, text).unwrap();
            tempfile::TempPath(p)
        });
        if let Some(p) = &cfg_file {
            cmd.arg("--config").arg(p.as_ref());
        }
        let child = cmd
            .args(extra)
            .stdin(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn hil plant-sim");
        Self {
            child,
            _config: cfg_file,
        }
    }

    /// SIGKILL, as a crash would.
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for SimProcess {
    fn drop(&mut self) {
        self.kill9();
    }
}

/// Runs `exp` over iceoryx2 against the simulator serving `rig`, recording every cycle.
/// Waits (up to 10 s) until the simulator answers.
pub fn run_over_iceoryx2(rig: &str, exp: &Experiment) -> (RunOutcome, Recorder) {
    let ep = Endpoint::new(rig, "test-daemon").unwrap();
    let mut link = DaemonLink::open_daemon(&ep).unwrap();
    let mut rec = Recorder::with_capacity(exp.cycles as usize);
    let until = Instant::now() + Duration::from_secs(10);
    loop {
        let mut prep = exp.prepare().unwrap();
        let out = run_with(&mut link, &mut prep, &mut rec);
        if !matches!(out.end, hil_daemon::cycle::EndReason::NoPeer(_)) || Instant::now() > until {
            return (out, rec);
        }
        rec.records.clear();
    }
}

/// Runs `exp` in this thread against a simulator built from `sim_config`.
pub fn run_in_process(sim_config: &str, exp: &Experiment) -> (RunOutcome, Recorder) {
    let sim = Simulator::new(SimConfig::parse(sim_config, "test").unwrap());
    let mut port = Loopback::new(sim, hil_rt::monotonic_ns);
    let mut rec = Recorder::with_capacity(exp.cycles as usize);
    let mut prep = exp.prepare().unwrap();
    let out = run_with(&mut port, &mut prep, &mut rec);
    (out, rec)
}

/// One run with a fresh stop flag.
pub fn run_with<P: hil_exchange::DaemonPort, O: Observer>(
    port: &mut P,
    prep: &mut hil_daemon::experiment::Prepared,
    obs: &mut O,
) -> RunOutcome {
    let ctl = RunControl::default();
    let shutdown = std::sync::atomic::AtomicBool::new(false);
    run(port, prep, obs, &ctl, &shutdown, &Monotonic)
}

/// Top-level keys of a slow realtime run that must ride out a busy machine: hold the last
/// output through missed samples, never call the peer lost, a generous reply budget.
pub const SLOW_REALTIME: &str =
    "on_missed_sample = \"hold\"\npeer_lost_after = 100000\nreply_timeout_fraction = 0.9";

/// A lockstep PI + feedforward + inverse experiment (dissertation Table 3.1 gains) on a
/// sine of `freq` Hz and 25 µm amplitude at `rate` Hz.
pub fn table_3_1_experiment(freq: f64, rate: f64, duration: f64, periods: f64) -> Experiment {
    let text = PiFfSine::new(&format!("table-3-1-{freq}hz"), "lockstep", rate, duration)
        .frequency(freq)
        .evaluate(format!("last_periods = {periods:?}"))
        .text();
    Experiment::parse(&text, "test").unwrap()
}

/// Runs `attempt` until the simulator answers (a first run may start before it is up; the
/// ports' first use and lazy state allocate, so allocation tests warm up this way).
/// Panics on any other outcome, or after 10 s.
pub fn warm_up(mut attempt: impl FnMut() -> RunOutcome) {
    let until = Instant::now() + Duration::from_secs(10);
    loop {
        let out = attempt();
        println!("warm-up: {:?}", out.end);
        if out.end == hil_daemon::cycle::EndReason::Completed {
            return;
        }
        assert!(
            matches!(out.end, hil_daemon::cycle::EndReason::NoPeer(_)) && Instant::now() < until,
            "{:?}",
            out.end
        );
    }
}

/// One serial DAQ chain at a time within a test program: several emulators, drivers and
/// daemons on two cores would turn the tests into a measurement of the scheduler.
pub fn one_chain_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static ONE: std::sync::Mutex<()> = std::sync::Mutex::new(());
    ONE.lock().unwrap_or_else(|p| p.into_inner())
}

/// A serial DAQ chain serving `rig`: `hil daq-emulator` on a pseudo-terminal and `hil daq`
/// on its other end. Both are killed (SIGKILL) on drop if still alive.
pub struct DaqChain {
    /// The board emulator.
    pub emulator: Child,
    /// The driver.
    pub driver: Option<Child>,
    /// The emulator's log of safe/live output changes.
    pub emulator_log: PathBuf,
    /// The driver's stderr.
    pub driver_log: PathBuf,
    dir: PathBuf,
}

/// The `hil daq` configuration the chain runs with: the default scaling, `device`, the
/// in-loop reply budget and the watchdog in periods.
pub fn daq_config(
    rig: &str,
    device: &std::path::Path,
    reply_timeout_us: u64,
    watchdog_cycles: u32,
) -> String {
    hil_daq::DEFAULT_DAQ_CONFIG
        .replace("rig = \"default\"", &format!("rig = \"{rig}\""))
        .replace("/dev/ttyACM0", &device.display().to_string())
        .replace(
            "reply_timeout_us = 400",
            &format!("reply_timeout_us = {reply_timeout_us}"),
        )
        .replace("cycles = 10", &format!("cycles = {watchdog_cycles}"))
}

/// Whether this process may use SCHED_FIFO (root in CI); prints why not otherwise.
pub fn may_use_fifo() -> bool {
    let ok = hil_rt::probe(&hil_rt::RtRequest {
        priority: Some(80),
        lock_memory: true,
        ..Default::default()
    })
    .is_empty();
    if !ok {
        println!("not privileged: daemon, driver and emulator run without real-time priority");
    }
    ok
}

impl DaqChain {
    /// Starts the emulator with `plant_toml` (a `[plant]` table, or the default) and the
    /// fault list `inject`, then the driver with `daq_toml` from [`daq_config`] (its
    /// device is replaced by the emulator's link). `fifo` runs both at SCHED_FIFO 70 on
    /// core 0, off the daemon's core.
    pub fn start(
        rig: &str,
        plant_toml: Option<&str>,
        inject: &str,
        daq_toml: impl Fn(&std::path::Path) -> String,
        fifo: bool,
    ) -> Self {
        let dir = std::env::temp_dir().join(format!("{rig}-daq"));
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("board.tty");
        let emulator_log = dir.join("emulator.log");
        let driver_log = dir.join("driver.log");
        let mut cmd = Command::new(hil_binary());
        cmd.arg("daq-emulator")
            .arg("--link")
            .arg(&link)
            .arg("--log")
            .arg(&emulator_log)
            .arg("--inject")
            .arg(inject)
            .arg("--cpu")
            .arg("0");
        if fifo {
            cmd.arg("--priority").arg("70");
        }
        if let Some(p) = plant_toml {
            let cfg = dir.join("emulator.toml");
            std::fs::write(&cfg, p).unwrap();
            cmd.arg("--config").arg(&cfg);
        }
        let emu_err = std::fs::File::create(dir.join("emulator.err")).unwrap();
        let emulator = cmd
            .stdin(Stdio::null())
            .stderr(emu_err)
            .spawn()
            .expect("spawn emulator");
        let until = Instant::now() + Duration::from_secs(20);
        while !link.exists() {
            assert!(Instant::now() < until, "the emulator made no link");
            std::thread::sleep(Duration::from_millis(10));
        }
        let cfg = dir.join("daq.toml");
        std::fs::write(&cfg, daq_toml(&link)).unwrap();
        let mut chain = Self {
            emulator,
            driver: None,
            emulator_log,
            driver_log,
            dir,
        };
        chain.start_driver(&cfg, rig, fifo);
        chain
    }

    fn start_driver(&mut self, cfg: &std::path::Path, rig: &str, fifo: bool) {
        let log = std::fs::File::create(&self.driver_log).unwrap();
        let mut cmd = Command::new(hil_binary());
        cmd.arg("daq")
            .arg("--config")
            .arg(cfg)
            .arg("--rig")
            .arg(rig)
            .arg("--cpu")
            .arg("0");
        if fifo {
            cmd.arg("--priority").arg("70");
        } else {
            cmd.arg("--no-rt");
        }
        let child = cmd
            .stdin(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("spawn hil daq");
        self.driver = Some(child);
    }

    /// The emulator's log so far.
    pub fn emulator_log(&self) -> String {
        std::fs::read_to_string(&self.emulator_log).unwrap_or_default()
    }

    /// Ends the driver with SIGTERM (waiting at most 10 s, then SIGKILL); returns its stderr.
    pub fn stop_driver(&mut self) -> String {
        if let Some(mut c) = self.driver.take() {
            // SAFETY: plain kill(2) of our own child.
            unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
            let until = Instant::now() + Duration::from_secs(10);
            while c.try_wait().ok().flatten().is_none() {
                if Instant::now() > until {
                    let _ = c.kill();
                    break;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = c.wait();
        }
        std::fs::read_to_string(&self.driver_log).unwrap_or_default()
    }

    /// SIGKILL of the driver, as a crash would; returns its stderr.
    pub fn kill_driver9(&mut self) -> String {
        if let Some(mut c) = self.driver.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        std::fs::read_to_string(&self.driver_log).unwrap_or_default()
    }

    /// Whether the driver process is still running.
    pub fn driver_alive(&mut self) -> bool {
        self.driver
            .as_mut()
            .is_some_and(|c| c.try_wait().ok().flatten().is_none())
    }
}

impl Drop for DaqChain {
    fn drop(&mut self) {
        if let Some(mut c) = self.driver.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = self.emulator.kill();
        let _ = self.emulator.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Entries of an emulator log: (CLOCK_MONOTONIC ns, outputs safe).
pub fn emulator_transitions(log: &str) -> Vec<(u64, bool)> {
    log.lines()
        .filter_map(|l| {
            let t = l.strip_prefix("t_ns=")?.split(' ').next()?.parse().ok()?;
            let state = l.split(' ').find_map(|w| w.strip_prefix("state="))?;
            Some((t, state == "safe"))
        })
        .collect()
}

/// `hil daemon ARGS --output-dir DIR --once EXPERIMENT`, its output piped: one experiment,
/// then exit, as the tests run a daemon.
pub fn daemon_once(args: &[&str], output_dir: &Path, experiment: &Path) -> Command {
    let mut cmd = Command::new(hil_binary());
    cmd.arg("daemon")
        .args(args)
        .arg("--output-dir")
        .arg(output_dir)
        .arg("--once")
        .arg(experiment)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    cmd
}

/// A running `hil daemon --once <experiment>` on `rig`, real-time where privileged.
pub struct DaemonOnce {
    child: Option<Child>,
    dir: PathBuf,
}

impl DaemonOnce {
    /// Starts it with `experiment` (TOML text); results under a private directory.
    pub fn start(rig: &str, tag: &str, experiment: &str, rt: bool) -> Self {
        let dir = std::env::temp_dir().join(format!("{rig}-{tag}-daemon"));
        std::fs::create_dir_all(&dir).unwrap();
        let exp = dir.join("exp.toml");
        std::fs::write(&exp, experiment).unwrap();
        let args: &[&str] = if rt {
            &["--rig", rig]
        } else {
            &["--rig", rig, "--no-rt"]
        };
        let child = daemon_once(args, &dir, &exp)
            .spawn()
            .expect("spawn hil daemon");
        Self {
            child: Some(child),
            dir,
        }
    }

    /// Waits for the end (at most `limit`, then SIGKILL); returns the exit code and the
    /// JSON summary (Null if none was printed). The results directory goes with `self`.
    pub fn wait(mut self, limit: Duration) -> (i32, serde_json::Value, String) {
        self.wait_keeping(limit)
    }

    /// As [`DaemonOnce::wait`], keeping the results directory (the summary's
    /// `output_dir`) until `self` is dropped, for a test that reads the run's files.
    pub fn wait_keeping(&mut self, limit: Duration) -> (i32, serde_json::Value, String) {
        let mut child = self.child.take().expect("started");
        let until = Instant::now() + limit;
        while child.try_wait().ok().flatten().is_none() {
            if Instant::now() > until {
                let _ = child.kill();
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let out = child.wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout).to_string();
        let stderr = String::from_utf8_lossy(&out.stderr).to_string();
        let summary = serde_json::from_str(stdout.trim()).unwrap_or(serde_json::Value::Null);
        (out.status.code().unwrap_or(-1), summary, stderr)
    }

    /// SIGKILL, as a crash would.
    pub fn kill9(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for DaemonOnce {
    fn drop(&mut self) {
        self.kill9();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// A long-lived `hil daemon` (serving the control service, as deployed) on `rig`, without
/// real-time priority, results under `output_dir`. SIGKILLed on drop if still alive.
pub struct ServingDaemon {
    /// The child.
    pub child: Child,
    /// Its rig.
    pub rig: String,
}

impl ServingDaemon {
    /// Starts it with `config` (daemon TOML) or the built-in default, and waits (up to
    /// 20 s) until `hil status` gets an answer.
    pub fn start(rig: &str, output_dir: &std::path::Path, config: Option<&str>) -> Self {
        Self::spawn(rig, output_dir, config, false)
    }

    /// As [`ServingDaemon::start`], with the real-time priority, core and memory locking
    /// of its configuration, as the installed service runs (needs root).
    pub fn start_rt(rig: &str, output_dir: &std::path::Path) -> Self {
        Self::spawn(rig, output_dir, None, true)
    }

    fn spawn(rig: &str, output_dir: &std::path::Path, config: Option<&str>, rt: bool) -> Self {
        let mut cmd = Command::new(hil_binary());
        cmd.arg("daemon");
        if !rt {
            cmd.arg("--no-rt");
        }
        cmd.args(["--brief", "--rig", rig, "--output-dir"])
            .arg(output_dir);
        if let Some(text) = config {
            let p = std::env::temp_dir().join(format!("{rig}-daemon.toml"));
            std::fs::write(&p, text).unwrap();
            cmd.arg("--config").arg(p);
        }
        let child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .expect("spawn hil daemon");
        let mut d = Self {
            child,
            rig: rig.to_owned(),
        };
        let until = Instant::now() + Duration::from_secs(20);
        loop {
            if let Ok(Some(status)) = d.child.try_wait() {
                panic!("hil daemon exited early: {status}");
            }
            if d.hil(&["status"]).status.success() {
                return d;
            }
            assert!(
                Instant::now() < until,
                "hil daemon did not answer within 20 s"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Runs `hil --rig <rig> ARGS` to completion.
    pub fn hil(&self, args: &[&str]) -> std::process::Output {
        Command::new(hil_binary())
            .arg("--rig")
            .arg(&self.rig)
            .args(args)
            .stdin(Stdio::null())
            .output()
            .expect("run hil")
    }
}

impl ServingDaemon {
    /// Waits up to `within` for the daemon to exit; its status, or None if it still runs.
    pub fn wait_exit(&mut self, within: Duration) -> Option<std::process::ExitStatus> {
        let until = Instant::now() + within;
        loop {
            if let Ok(Some(status)) = self.child.try_wait() {
                return Some(status);
            }
            if Instant::now() >= until {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for ServingDaemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Whether every optional environment must be present (CI): a test that cannot set up
/// what it needs then fails instead of skipping.
pub fn require_all() -> bool {
    std::env::var("HIL_REQUIRE_ALL").is_ok_and(|v| v == "1")
}

/// Skips a test that cannot set up what it needs, loudly, or fails under
/// `HIL_REQUIRE_ALL=1`.
pub fn skip(test: &str, why: &str) {
    if require_all() {
        panic!("{test}: cannot run ({why}) and HIL_REQUIRE_ALL=1");
    }
    println!("\n*** SKIPPED {test}: {why} (HIL_REQUIRE_ALL=1 makes this a failure) ***\n");
    eprintln!("*** SKIPPED {test}: {why} ***");
}

/// A tmpfs mounted for one test (needs root), unmounted on drop.
pub struct Tmpfs {
    /// The mount point.
    pub dir: PathBuf,
}

impl Tmpfs {
    /// Mounts a tmpfs of `size` (as `mount -o size=`, e.g. "4m") at a fresh directory;
    /// `Err` says why it could not.
    pub fn mount(tag: &str, size: &str) -> Result<Self, String> {
        let dir = std::env::temp_dir().join(format!("{tag}-tmpfs"));
        let _ = Command::new("umount").arg(&dir).output();
        std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
        let out = Command::new("mount")
            .args([
                "-t",
                "tmpfs",
                "-o",
                &format!("size={size},mode=0755"),
                "tmpfs",
            ])
            .arg(&dir)
            .output()
            .map_err(|e| format!("mount not runnable: {e}"))?;
        if !out.status.success() {
            return Err(format!(
                "mount -t tmpfs failed: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            ));
        }
        Ok(Self { dir })
    }

    /// Makes the mount read-only.
    pub fn remount_read_only(&self) {
        let out = Command::new("mount")
            .args(["-o", "remount,ro"])
            .arg(&self.dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "remount,ro: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }

    /// Writes a file that takes all the space left; returns its size.
    pub fn fill(&self) -> u64 {
        use std::io::Write;
        let mut f = std::fs::File::create(self.dir.join("filler")).unwrap();
        let chunk = vec![0x55u8; 4096];
        let mut n = 0u64;
        while f.write_all(&chunk).is_ok() {
            n += chunk.len() as u64;
        }
        let _ = f.sync_all();
        n
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.dir).output();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Where the fault-matrix rows go: `target/fault-matrix/` of this workspace, or of
/// `CARGO_TARGET_DIR` if that is set.
pub fn fault_matrix_dir() -> PathBuf {
    let workspace = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace")
        .to_path_buf();
    let target = match std::env::var_os("CARGO_TARGET_DIR") {
        Some(t) => workspace.join(t),
        None => workspace.join("target"),
    };
    target.join("fault-matrix")
}

/// Records one row of the fault matrix (`docs/fault-matrix.md`) for the test `test`: the
/// fault, how it was injected, the outcome, the time to the safe output and the records
/// lost, as measured by that test. One JSON line in `<fault_matrix_dir>/<test>.json`,
/// replaced on each run.
pub fn fault_matrix_row(
    test: &str,
    fault: &str,
    injected: &str,
    outcome: &str,
    time_to_safe: &str,
    records_lost: &str,
) {
    let dir = fault_matrix_dir();
    std::fs::create_dir_all(&dir).unwrap();
    let row = serde_json::json!({
        "fault": fault,
        "injected": injected,
        "outcome": outcome,
        "time_to_safe": time_to_safe,
        "records_lost": records_lost,
    });
    std::fs::write(dir.join(format!("{test}.json")), format!("{row}\n")).unwrap();
}
