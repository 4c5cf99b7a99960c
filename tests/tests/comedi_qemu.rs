//! The comedi backend against a real comedi device: Debian's stock kernel booted under
//! qemu (TCG) with a busybox initramfs built here from installed packages, where the
//! kernel's `comedi_test` driver is a loopback board (AI reads return the last AO code;
//! 8 channels each, maxdata 0xffff, ±10 V and ±5 V). The guest runs the driver's self-test
//! through the production `ComediBackend::cycle` — this very test binary, re-run inside
//! the guest as the ignored test `guest_selftest`. Skips with a printed reason where qemu,
//! a kernel with comedi_test, busybox or comedilib is missing (CI installs them).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hil_daq::comedi::{selftest, Aref, ComediBackend, ComediSettings, SelftestOptions};
use hil_daq::{Backend, BackendError};
use hil_test_support::alloc_counter::{count_in_this_thread, is_installed, CountingAllocator};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator::new();

const GUEST_ENV: &str = "HIL_QEMU_GUEST";
const BOOT_TIMEOUT: Duration = Duration::from_secs(300);

// ---------------------------------------------------------------- guest side

fn guest_run(label: &str, s: &ComediSettings) -> bool {
    println!("--- selftest {label}: {s:?}");
    match selftest(s, &SelftestOptions::default()) {
        Ok(r) => {
            println!("{r}");
            r.passed()
        }
        Err(e) => {
            println!("cannot run: {e}");
            false
        }
    }
}

/// `cycle` allocates nothing, neither on the good path nor on an out-of-range fault.
fn cycles_do_not_allocate(s: &ComediSettings) -> bool {
    assert!(is_installed());
    let mut card = match ComediBackend::open(s) {
        Ok(c) => c,
        Err(e) => {
            println!("cannot open for the allocation check: {e}");
            return false;
        }
    };
    let n = card.channels();
    let mut out = vec![0.0; n.outputs];
    let mut inp = vec![0.0; n.inputs];
    let mut oor = 0;
    let (ok, counts) = count_in_this_thread(|| {
        let mut ok = true;
        for k in 0..1000 {
            out[0] = if k % 100 == 99 {
                12.0
            } else {
                (k as f64 * 0.01).sin() * 5.0
            };
            match card.cycle(&out, &mut inp) {
                Ok(_) => {}
                Err(BackendError::OutOfRange { .. }) => oor += 1,
                Err(_) => ok = false,
            }
        }
        ok
    });
    println!("1000 cycles ({oor} out of range): {counts:?}");
    ok && oor == 10 && counts.is_zero()
}

/// Runs inside the qemu guest only (the host test below starts it there).
#[test]
#[ignore = "runs inside the qemu guest started by comedi_backend_selftest_in_qemu"]
fn guest_selftest() {
    assert!(
        std::env::var_os(GUEST_ENV).is_some(),
        "guest_selftest needs /dev/comedi0 from comedi_test: it runs inside the qemu guest"
    );
    let wide = ComediSettings {
        ao_channels: vec![0, 1, 2],
        ai_channels: vec![0, 1, 2],
        safe_volts: vec![0.0, 0.5, -0.25],
        ..Default::default()
    };
    let narrow = ComediSettings {
        ao_subdevice: Some(1),
        ai_subdevice: Some(0),
        ao_channels: vec![7, 3],
        ai_channels: vec![7, 3],
        ao_range: 1,
        ai_range: 1,
        settling_ns: 20_000,
        safe_volts: vec![0.1, 0.0],
        ..Default::default()
    };
    let ok_wide = guest_run("±10 V, channels 0-2", &wide);
    let ok_narrow = guest_run("±5 V, channels 7,3, 20 µs settling", &narrow);
    // The checks must be able to fail: a crossed channel map (AO 0→AI 1, AO 1→AI 0).
    let crossed = ComediSettings {
        ao_channels: vec![0, 1],
        ai_channels: vec![1, 0],
        ..Default::default()
    };
    let crossed_failed = !guest_run("crossed channel map (must FAIL)", &crossed);
    // Settings the card cannot honour are refused at open, naming the setting.
    let refusals = [
        ComediSettings {
            ao_channels: vec![8],
            ..Default::default()
        },
        ComediSettings {
            ai_range: 2,
            ..Default::default()
        },
        ComediSettings {
            ao_aref: Aref::Diff,
            ..Default::default()
        },
        ComediSettings {
            ai_aref: Aref::Diff,
            ..Default::default()
        },
        ComediSettings {
            ao_subdevice: Some(0),
            ..Default::default()
        },
        ComediSettings {
            safe_volts: vec![11.0],
            ..Default::default()
        },
    ];
    let mut refused = true;
    for s in &refusals {
        match hil_daq::comedi::ComediBackend::open(s) {
            Ok(_) => {
                println!("NOT refused: {s:?}");
                refused = false;
            }
            Err(e) => println!("refused as it should be: {e}"),
        }
    }
    let no_alloc = cycles_do_not_allocate(&wide);
    let pass = ok_wide && ok_narrow && crossed_failed && refused && no_alloc;
    println!(
        "HIL-QEMU SELFTEST {} (wide {ok_wide}, narrow {ok_narrow}, crossed map caught {crossed_failed}, bad settings refused {refused}, cycle allocation-free {no_alloc})",
        if pass { "PASS" } else { "FAIL" }
    );
    assert!(pass);
}

// ---------------------------------------------------------------- host side

fn which(cmd: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .chain([PathBuf::from("/usr/sbin"), PathBuf::from("/sbin")])
        .map(|d| d.join(cmd))
        .find(|p| p.is_file())
}

/// The newest /boot/vmlinuz-V whose /lib/modules/V has comedi_test.
fn kernel() -> Option<(PathBuf, PathBuf)> {
    let mut found = Vec::new();
    for e in std::fs::read_dir("/boot").ok()?.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(v) = name.strip_prefix("vmlinuz-") {
            let dir = Path::new("/lib/modules")
                .join(v)
                .join("kernel/drivers/comedi");
            if find_module(&dir.join("drivers"), "comedi_test").is_some() {
                found.push((e.path(), dir));
            }
        }
    }
    found.sort();
    found.pop()
}

fn find_module(dir: &Path, name: &str) -> Option<PathBuf> {
    ["ko", "ko.xz", "ko.zst", "ko.gz"]
        .iter()
        .map(|ext| dir.join(format!("{name}.{ext}")))
        .find(|p| p.is_file())
}

/// A module as busybox insmod needs it: uncompressed.
fn module_bytes(path: &Path) -> Vec<u8> {
    let s = path.to_string_lossy();
    let tool = if s.ends_with(".xz") {
        Some("xz")
    } else if s.ends_with(".zst") {
        Some("zstd")
    } else if s.ends_with(".gz") {
        Some("gzip")
    } else {
        None
    };
    match tool {
        None => std::fs::read(path).unwrap(),
        Some(t) => {
            let out = Command::new(t).arg("-dc").arg(path).output().unwrap();
            assert!(out.status.success(), "{t} -dc {s} failed");
            out.stdout
        }
    }
}

fn comedilib_path() -> Option<PathBuf> {
    let out = Command::new("ldconfig").arg("-p").output().ok();
    if let Some(out) = out {
        for line in String::from_utf8_lossy(&out.stdout).lines() {
            if line.trim_start().starts_with("libcomedi.so.0 ") {
                if let Some((_, p)) = line.rsplit_once("=> ") {
                    return Some(PathBuf::from(p.trim()));
                }
            }
        }
    }
    [
        "/usr/lib/libcomedi.so.0",
        "/usr/lib/x86_64-linux-gnu/libcomedi.so.0",
    ]
    .iter()
    .map(PathBuf::from)
    .find(|p| p.exists())
}

/// The shared objects `bin` loads, as absolute paths (ldd), interpreter included.
fn shared_libs(bin: &Path) -> Vec<PathBuf> {
    let Ok(out) = Command::new("ldd").arg(bin).output() else {
        return Vec::new();
    };
    String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .filter(|w| w.starts_with('/'))
        .map(PathBuf::from)
        .collect()
}

/// An initramfs in the kernel's "newc" cpio format, uncompressed (the kernel takes it so).
#[derive(Default)]
struct Cpio {
    out: Vec<u8>,
    ino: u32,
    dirs: std::collections::BTreeSet<String>,
}

impl Cpio {
    fn entry(&mut self, name: &str, mode: u32, rdev: (u32, u32), data: &[u8]) {
        self.ino += 1;
        let fields = [
            self.ino,
            mode,
            0,
            0,
            1,
            0,
            data.len() as u32,
            0,
            0,
            rdev.0,
            rdev.1,
            name.len() as u32 + 1,
            0,
        ];
        self.out.extend_from_slice(b"070701");
        for f in fields {
            self.out.extend_from_slice(format!("{f:08x}").as_bytes());
        }
        self.out.extend_from_slice(name.as_bytes());
        self.out.push(0);
        self.pad();
        self.out.extend_from_slice(data);
        self.pad();
    }

    fn pad(&mut self) {
        while !self.out.len().is_multiple_of(4) {
            self.out.push(0);
        }
    }

    fn dir(&mut self, path: &str) {
        let mut acc = String::new();
        for part in path.split('/').filter(|p| !p.is_empty()) {
            if !acc.is_empty() {
                acc.push('/');
            }
            acc.push_str(part);
            if self.dirs.insert(acc.clone()) {
                let name = acc.clone();
                self.entry(&name, 0o040755, (0, 0), &[]);
            }
        }
    }

    fn file(&mut self, path: &str, mode: u32, data: &[u8]) {
        let path = path.trim_start_matches('/');
        if let Some((parent, _)) = path.rsplit_once('/') {
            self.dir(parent);
        }
        self.entry(path, 0o100000 | mode, (0, 0), data);
    }

    fn finish(mut self) -> Vec<u8> {
        self.entry("TRAILER!!!", 0, (0, 0), &[]);
        self.out
    }
}

/// A binary without its debug info (the guest's RAM holds the whole initramfs).
fn stripped(bin: &Path, scratch: &Path) -> Vec<u8> {
    let out = scratch.join(bin.file_name().unwrap());
    let ok = Command::new("objcopy")
        .arg("--strip-debug")
        .arg(bin)
        .arg(&out)
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    std::fs::read(if ok { &out } else { bin }).unwrap()
}

const INIT: &str = r#"#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin
mkdir -p /proc /sys /dev /tmp
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
mkdir -p /dev/shm
mount -t tmpfs shm /dev/shm
mount -t tmpfs tmp /tmp
echo "HIL-QEMU: init at $(cut -d' ' -f1 /proc/uptime) s"
# comedi_test auto-attaches as /dev/comedi0 unless noauto=1; no comedi_config needed.
insmod /modules/comedi.ko && insmod /modules/comedi_test.ko
i=0; while [ ! -e /dev/comedi0 ] && [ $i -lt 50 ]; do sleep 0.1; i=$((i+1)); done
dmesg | grep -i comedi
ls -l /dev/comedi*
HIL_QEMU_GUEST=1 RUST_BACKTRACE=1 /bin/comedi_qemu --ignored --exact guest_selftest --nocapture --test-threads=1
echo "HIL-QEMU selftest exit $?"
hil daq --config /etc/daq.toml --selftest
echo "HIL-QEMU hil daq --selftest exit $?"
# The short closed loop: daemon <-> hil daq <-> comedi_test, over iceoryx2 in /dev/shm.
hil daq --config /etc/daq.toml > /tmp/daq.log 2>&1 &
DAQ=$!
sleep 1
hil daemon --rig qemu --no-rt --output-dir /tmp/runs --once /etc/loop.toml > /tmp/summary.json 2> /tmp/daemon.log
echo "HIL-QEMU loop exit $?"
kill -INT $DAQ
wait $DAQ
echo "HIL-QEMU daq exit $?"
cat /tmp/daemon.log /tmp/daq.log
echo "HIL-QEMU SUMMARY BEGIN"
cat /tmp/summary.json
echo "HIL-QEMU SUMMARY END"
echo "HIL-QEMU: done at $(cut -d' ' -f1 /proc/uptime) s"
poweroff -f
"#;

/// The driver on comedi_test: one ±10 V output looped back to one input read as a
/// 10 µm/V sensor, so the "stage" is a static gain of 10 µm/V.
const DAQ_TOML: &str = r#"
rig = "qemu"
backend = "comedi"
[comedi]
device = "/dev/comedi0"
ao_channels = [0]
ai_channels = [0]
[watchdog]
cycles = 1000
watch_daemon_node = true
[[output]]
channel = 0
volts_per_unit = 1.0
offset_v = 0.0
min = -10.0
max = 10.0
safe = 0.0
[[input]]
channel = 0
um_per_volt = 10.0
offset_um = 0.0
"#;

/// The same stage for plant-sim: 10 µm/V behind a 1e7 rad/s pole (a plant needs degree
/// ≥ 1), which at 1 kHz is a static gain to double precision.
const SIM_TOML: &str = r#"
rig = "qemu-host"
[plant]
kind = "linear-tf"
num = [1.0e8]
den = [1.0, 1.0e7]
[io]
safe_output = 0.0
output_min = -10.0
output_max = 10.0
"#;

/// Integral action only (no feedforward; no inverse when none is given), so the tracking depends on the
/// feedback really passing through the card: about 12 % error on a 10 Hz sine (the
/// loop settles in ~2 ms, so 0.3 s with the last 2 periods evaluated is steady state;
/// short because each lockstep exchange between two emulated CPUs costs milliseconds).
const LOOP_TOML: &str = r#"
name = "qemu-comedi-loop"
mode = "lockstep"
rate_hz = 1000.0
duration_s = 0.3
seed = 1
lockstep_timeout_ms = 5000.0
[evaluation]
last_periods = 2.0
[limits]
safe_output = 0.0
output_min = -10.0
output_max = 10.0
[reference]
kind = "sine"
amplitude = 25.0
frequency = 10.0
[controller]
kind = "linear"
num = [50.0]
den = [1.0, 0.0]
feedforward_gain = 0.0
"#;

/// 16 bits over ±10 V: 0.305 mV per code, 3 nm through the 10 µm/V sensor, on both the
/// output and the input. Allow 10 codes' worth for their effect through the loop.
const QUANTISATION_TOL_UM: f64 = 10.0 * 20.0 / 65535.0 * 10.0;

#[test]
fn comedi_backend_selftest_in_qemu() {
    use hil_test_support::skip;
    let Some(qemu) = which("qemu-system-x86_64") else {
        return skip("qemu-system-x86_64 is missing (install qemu-system-x86)");
    };
    let Some((vmlinuz, comedi_dir)) = kernel() else {
        return skip(
            "no /boot/vmlinuz-* with comedi_test.ko in /lib/modules (install linux-image-amd64)",
        );
    };
    if std::fs::File::open(&vmlinuz).is_err() {
        return skip(format!(
            "{} is not readable (run as root)",
            vmlinuz.display()
        ));
    }
    let busybox = ["/bin/busybox", "/usr/bin/busybox"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.exists());
    let Some(busybox) = busybox else {
        return skip("busybox is missing (install busybox-static)");
    };
    let Some(comedilib) = comedilib_path() else {
        return skip("libcomedi.so.0 is missing (install libcomedi0)");
    };
    let started = Instant::now();
    let scratch = std::env::temp_dir().join(format!("hil-qemu-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).unwrap();

    let me = std::env::current_exe().unwrap();
    let mut cpio = Cpio::default();
    for d in ["bin", "dev", "proc", "sys", "tmp", "modules", "etc"] {
        cpio.dir(d);
    }
    cpio.entry("dev/console", 0o020600, (5, 1), &[]);
    cpio.file("init", 0o755, INIT.as_bytes());
    cpio.file("bin/busybox", 0o755, &std::fs::read(&busybox).unwrap());
    cpio.file("bin/comedi_qemu", 0o755, &stripped(&me, &scratch));
    let hil = hil_tests::hil_binary();
    cpio.file("bin/hil", 0o755, &stripped(&hil, &scratch));
    cpio.file("etc/daq.toml", 0o644, DAQ_TOML.as_bytes());
    cpio.file("etc/loop.toml", 0o644, LOOP_TOML.as_bytes());
    cpio.file("etc/passwd", 0o644, b"root:x:0:0:root:/:/bin/sh\n");
    cpio.file("etc/group", 0o644, b"root:x:0:\n");
    let comedi_ko = find_module(&comedi_dir, "comedi").unwrap();
    let test_ko = find_module(&comedi_dir.join("drivers"), "comedi_test").unwrap();
    cpio.file("modules/comedi.ko", 0o644, &module_bytes(&comedi_ko));
    cpio.file("modules/comedi_test.ko", 0o644, &module_bytes(&test_ko));
    let mut libs = std::collections::BTreeSet::new();
    for bin in [
        busybox.as_path(),
        me.as_path(),
        hil.as_path(),
        comedilib.as_path(),
    ] {
        libs.extend(shared_libs(bin));
    }
    libs.insert(comedilib.clone());
    for lib in &libs {
        let real = std::fs::canonicalize(lib).unwrap();
        cpio.file(&lib.to_string_lossy(), 0o755, &std::fs::read(real).unwrap());
    }
    let initrd = scratch.join("initrd.cpio");
    std::fs::write(&initrd, cpio.finish()).unwrap();
    let log = scratch.join("guest.log");
    println!(
        "booting {} with {} ({} KiB initramfs: busybox, comedi.ko, comedi_test.ko, this test, {} libraries)",
        vmlinuz.display(),
        qemu.display(),
        std::fs::metadata(&initrd).unwrap().len() / 1024,
        libs.len()
    );
    let mut child = Command::new(&qemu)
        .args(["-accel", "tcg", "-m", "1024", "-smp", "2"])
        .args([
            "-nodefaults",
            "-no-user-config",
            "-display",
            "none",
            "-no-reboot",
        ])
        .arg("-serial")
        .arg(format!("file:{}", log.display()))
        .arg("-kernel")
        .arg(&vmlinuz)
        .arg("-initrd")
        .arg(&initrd)
        .args(["-append", "console=ttyS0 panic=-1 quiet loglevel=4"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn qemu");
    let boot = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break Some(s);
        }
        if boot.elapsed() > BOOT_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let guest_time = boot.elapsed();
    let out = child.wait_with_output().unwrap();
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    println!("===== guest serial console =====\n{text}\n===== end of guest log =====");
    println!(
        "qemu {status:?} after {:.1} s (whole test {:.1} s); qemu stderr: {}",
        guest_time.as_secs_f64(),
        started.elapsed().as_secs_f64(),
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&scratch);
    assert!(
        status.is_some(),
        "the guest did not power off within {BOOT_TIMEOUT:?}"
    );
    assert!(
        text.contains("HIL-QEMU SELFTEST PASS") && text.contains("HIL-QEMU selftest exit 0"),
        "the comedi self-test did not pass in the guest (log above)"
    );

    assert!(
        text.contains("HIL-QEMU hil daq --selftest exit 0"),
        "hil daq --selftest did not pass in the guest (log above)"
    );

    // The closed loop, against the same experiment on plant-sim's static 10 µm/V stage.
    assert!(
        text.contains("HIL-QEMU loop exit 0"),
        "the closed loop in the guest failed (log above)"
    );
    assert!(
        text.contains("HIL-QEMU daq exit 0"),
        "hil daq did not stop cleanly (log above)"
    );
    let json = text
        .split("HIL-QEMU SUMMARY BEGIN")
        .nth(1)
        .and_then(|t| t.split("HIL-QEMU SUMMARY END").next())
        .expect("summary in the guest log");
    let s: serde_json::Value = serde_json::from_str(json.trim()).expect("summary JSON");
    let exp = hil_daemon::experiment::Experiment::parse(LOOP_TOML, "loop").unwrap();
    let (sim, _) = hil_tests::run_in_process(SIM_TOML, &exp);
    let guest_rms = s["tracking"]["rms_error"].as_f64().unwrap();
    let guest_max = s["tracking"]["max_abs_error"].as_f64().unwrap();
    println!(
        "closed loop in the guest: {} of {} cycles, {} missed, io {}; rms e {guest_rms:.4} µm (plant-sim {:.4}), max|e| {guest_max:.4} µm (plant-sim {:.4}), tolerance {QUANTISATION_TOL_UM:.3} µm",
        s["cycles_done"], s["cycles_planned"], s["missed_samples"], s["io_source"],
        sim.metrics.rms_error, sim.metrics.max_abs_error
    );
    assert_eq!(s["end"]["reason"], "completed", "{s}");
    assert_eq!(s["fault"], false, "{s}");
    assert_eq!(s["missed_samples"], 0, "{s}");
    assert_eq!(s["cycles_done"], s["cycles_planned"], "{s}");
    assert!(
        s["io_source"].as_str().unwrap().starts_with("comedi:"),
        "{s}"
    );
    assert!(
        (guest_rms - sim.metrics.rms_error).abs() <= QUANTISATION_TOL_UM,
        "{s}"
    );
    assert!(
        (guest_max - sim.metrics.max_abs_error).abs() <= QUANTISATION_TOL_UM,
        "{s}"
    );
}
