//! The program end to end: files written, read back by `report`, Ctrl-C keeps partial
//! results, `ipc` round trips over iceoryx2, `live` reads a publisher's telemetry.
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hil-jitter"))
}

fn temp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hil-jitter-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn ok(out: &std::process::Output) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "status {}\nstdout:\n{stdout}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

#[test]
fn timer_files_read_back_by_report() {
    let dir = temp("timer");
    let out = bin()
        .args([
            "timer",
            "--no-rt",
            "--keep-idle-states",
            "--period-us",
            "500",
            "--loops",
            "400",
            "-o",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    ok(&out);
    let out = bin()
        .arg("report")
        .arg(dir.join("timer.hgrm"))
        .arg(dir.join("timer.cyclictest"))
        .arg(dir.join("timer.json"))
        .args(["--labels", "hgrm,cyclictest,json"])
        .output()
        .unwrap();
    let table = ok(&out);
    let samples = table.lines().find(|l| l.starts_with("samples")).unwrap();
    assert_eq!(samples.matches("400").count(), 3, "{table}");
    assert!(table.lines().next().unwrap().contains("vs hgrm"), "{table}");
}

#[test]
fn ctrl_c_keeps_partial_results() {
    let mut child = bin()
        .args([
            "timer",
            "--no-rt",
            "--keep-idle-states",
            "--duration-s",
            "600",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the first progress line, then interrupt.
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    while !line.starts_with("timer:") {
        line.clear();
        assert!(err.read_line(&mut line).unwrap() > 0, "no progress line");
    }
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(130));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("interrupted: partial results"), "{text}");
    assert!(!text.contains("n=0 "), "{text}");
}

#[test]
fn ipc_round_trips_both_ways() {
    let dir = temp("ipc");
    let out = bin()
        .args([
            "ipc",
            "--no-rt",
            "--period-us",
            "1000",
            "--loops",
            "300",
            "-o",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let table = ok(&out);
    assert!(
        table.contains("ipc busy") && table.contains("ipc event"),
        "{table}"
    );
    for mode in ["busy", "event"] {
        let text = std::fs::read_to_string(dir.join(format!("ipc-{mode}.hgrm"))).unwrap();
        let d = hil_latency::parse_hgrm(&text, 1000.0).unwrap();
        // Every request is either answered (recorded) or counted lost, never neither.
        let line = table
            .lines()
            .find(|l| l.starts_with(&format!("ipc {mode}: ")))
            .unwrap_or_else(|| panic!("{table}"));
        let lost: u64 = line
            .split("lost ")
            .nth(1)
            .and_then(|r| r.split(',').next())
            .unwrap()
            .parse()
            .unwrap();
        assert_eq!(d.total_count + lost, 300, "{line}");
        assert!(d.total_count > 0);
    }
}

#[test]
fn live_shows_a_publishers_timing() {
    use shm_schema::{Header, Telemetry};
    let rig = format!("t-live-{}", std::process::id());
    let ep = hil_exchange::Endpoint::new(&rig, "test-publisher").unwrap();
    let mut publisher = hil_exchange::TelemetryPublisher::open(&ep).unwrap();
    let child = bin()
        .args([
            "live",
            "--rig",
            &rig,
            "--interval-s",
            "0.5",
            "--duration-s",
            "4",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Publish ~1 kHz for the live view's whole run; every record says 12.3 µs wake-up.
    let mut seq = 0u64;
    let until = std::time::Instant::now() + Duration::from_millis(3500);
    while std::time::Instant::now() < until {
        let mut t = Telemetry::new(Header::new(seq, 0, 0));
        t.wake_latency_ns = 12_300;
        t.exchange_ns = 40_000;
        t.compute_ns = 2_000;
        t.overruns = seq / 1000;
        // Skip one record in a thousand: the live view must count it lost.
        seq += if seq % 1000 == 500 { 2 } else { 1 };
        publisher.publish(&t);
        publisher.flush();
        std::thread::sleep(Duration::from_millis(1));
    }
    let out = child.wait_with_output().unwrap();
    let text = ok(&out);
    let busy: Vec<&str> = text
        .lines()
        .filter(|l| l.contains("| wake") && !l.contains("no telemetry"))
        .collect();
    assert!(!busy.is_empty(), "{text}");
    assert!(busy.iter().all(|l| l.contains("   12.3")), "{text}");
    let last = text.lines().last().unwrap();
    let lost: u64 = last.rsplit("lost ").next().unwrap().trim().parse().unwrap();
    assert!(lost >= 1, "{text}");
}
