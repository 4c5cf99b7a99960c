//! Helpers for the cross-process tests: locate the `hil` binary cargo built beside the
//! test executable, start simulator processes on a private rig, build experiments.
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use hil_daemon::cycle::{run, Monotonic, Observer, Recorder, RunControl, RunOutcome};
use hil_daemon::experiment::Experiment;
use hil_exchange::{DaemonLink, Endpoint, Loopback};
use hil_plant_sim::{SimConfig, Simulator};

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
        let mut cmd = Command::new(hil_binary());
        // Off the daemon's core (1 by default): a SCHED_FIFO daemon busy-polling for the
        // reply would otherwise keep the simulator from running until the poll times out.
        cmd.arg("plant-sim")
            .arg("--rig")
            .arg(rig)
            .arg("--cpu")
            .arg("0");
        let cfg_file = config.map(|text| {
            let p = std::env::temp_dir().join(format!("{rig}-sim.toml"));
            std::fs::write(&p, text).unwrap();
            tempfile::TempPath(p)
        });
        if let Some(p) = &cfg_file {
            cmd.arg("--config").arg(p.as_ref());
        }
        let child = cmd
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

/// A lockstep PI + feedforward + inverse experiment (dissertation Table 3.1 gains) on a
/// sine of `freq` Hz and 25 µm amplitude at `rate` Hz.
pub fn table_3_1_experiment(freq: f64, rate: f64, duration: f64, periods: f64) -> Experiment {
    let text = format!(
        r#"
name = "table-3-1-{freq}hz"
mode = "lockstep"
rate_hz = {rate:.1}
duration_s = {duration}
[evaluation]
last_periods = {periods:.1}
[limits]
output_min = -20.0
output_max = 150.0
[reference]
kind = "sine"
amplitude = 25.0
frequency = {freq:.1}
[controller]
kind = "pi-ff"
kp = 3.0
ki = 50.0
g = 1.0
inverse = "nano-op65"
"#
    );
    Experiment::parse(&text, "test").unwrap()
}
