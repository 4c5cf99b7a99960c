//! Zero heap allocations per cycle in realtime mode with the daemon's whole telemetry path
//! attached: the ring, the thread that publishes over iceoryx2, the recorder writing the
//! run's files, a live subscriber (as `hil-jitter live` is) that attaches mid-run, and the
//! lab console (`hil console`, its own process) subscribed throughout.
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use hil_daemon::cycle::{run, EndReason, Monotonic, RunControl};
use hil_daemon::experiment::Experiment;
use hil_exchange::{telemetry_ring, DaemonLink, Endpoint, TelemetryPublisher, TelemetrySubscriber};
use hil_recorder::{Recording, RecordingOptions};
use hil_test_support::alloc_counter::{count_in_this_thread, is_installed, CountingAllocator};
use hil_tests::*;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator::new();

fn realtime_experiment(cycles: u64) -> Experiment {
    let text = PiFfSine::new(
        "alloc-realtime",
        "realtime",
        10_000.0,
        cycles as f64 / 10_000.0,
    )
    .kp(0.0)
    .set("on_missed_sample = \"hold\"\npeer_lost_after = 100000")
    // Extra recorded signals are filled by the cycle: counted with the rest.
    .signals(&["integral", "command", "velocity"])
    .text();
    Experiment::parse(&text, "test").unwrap()
}

#[test]
fn a_realtime_cycle_with_recorder_and_live_subscriber_does_not_allocate() {
    assert!(is_installed(), "counting allocator not installed");
    let rig = rig("allocrt");
    let _sim = SimProcess::start(&rig, None);
    let ep = Endpoint::new(&rig, "test-daemon").unwrap();
    let mut link = DaemonLink::open_daemon(&ep).unwrap();
    let (mut feed, mut tap) = telemetry_ring(hil_exchange::TELEMETRY_RING);
    let done = Arc::new(AtomicBool::new(false));
    let forwarder = {
        let rig = rig.clone();
        let done = done.clone();
        std::thread::spawn(move || {
            let ep = Endpoint::new(&rig, "test-telemetry").unwrap();
            let mut publisher = TelemetryPublisher::open(&ep).unwrap();
            let mut n = 0u64;
            while !done.load(Ordering::Relaxed) {
                publisher.connect();
                n += tap.forward(&mut publisher) as u64;
                std::thread::sleep(Duration::from_micros(500));
            }
            n + tap.forward(&mut publisher) as u64
        })
    };
    let console = Console::start(&rig);
    let shutdown = AtomicBool::new(false);
    let out_dir = std::env::temp_dir().join(format!("{rig}-runs"));
    let mut measure = |cycles: u64, live: bool| {
        let exp = realtime_experiment(cycles);
        let mut prep = exp.prepare().unwrap();
        let dir = out_dir.join(format!("run-{cycles}-{live}"));
        std::fs::create_dir_all(&dir).unwrap();
        let recording = Recording::start(RecordingOptions {
            rig: rig.clone(),
            dir,
            csv: false,
            progress_every: None,
            avoid_cpu: None,
            label: "alloc".into(),
            on_failure: None,
            signals: prep.experiment.file.recording.signals.clone(),
        })
        .unwrap();
        // A live view, from another process's point of view: another thread with its own
        // node, reading from a third of the way in. The run waits until its port is open:
        // on a loaded machine the open took longer than the run, and the view saw nothing.
        let (opened_tx, opened) = std::sync::mpsc::channel();
        let attach = live.then(|| {
            let rig = rig.clone();
            std::thread::spawn(move || {
                let ep = Endpoint::new(&rig, "test-live").unwrap();
                let mut sub = TelemetrySubscriber::open(&ep).unwrap();
                opened_tx.send(()).unwrap();
                std::thread::sleep(Duration::from_secs_f64(cycles as f64 / 30_000.0));
                let until = std::time::Instant::now() + Duration::from_millis(300);
                let mut got = 0u64;
                while std::time::Instant::now() < until {
                    while let Ok(Some(_)) = sub.try_recv() {
                        got += 1;
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
                got
            })
        });
        if attach.is_some() {
            opened
                .recv_timeout(Duration::from_secs(30))
                .expect("the live view opened its port");
            // The forwarder connects new subscribers every 64 rounds of ~1 ms.
            std::thread::sleep(Duration::from_millis(150));
        }
        let ctl = RunControl::default();
        let (out, counts) = count_in_this_thread(|| {
            run(&mut link, &mut prep, &mut feed, &ctl, &shutdown, &Monotonic)
        });
        let live_got = attach.map(|h| h.join().unwrap());
        let stats = recording.finish(out.cycles_done).unwrap();
        (out, counts, live_got, stats)
    };
    warm_up(|| measure(2_000, false).0);
    // Same experiment, two lengths, a live subscriber attaching during both: setup and
    // teardown allocate the same either way, so any difference is the extra cycles'.
    let mut counts = Vec::new();
    for cycles in [5_000u64, 15_000] {
        let (out, c, live_got, stats) = measure(cycles, true);
        assert_eq!(out.end, EndReason::Completed, "{:?}", out.end);
        println!(
            "{cycles} cycles: {c:?}; live subscriber got {:?} records; recorder wrote {} of {}",
            live_got, stats.records_written, stats.records_expected
        );
        assert!(live_got.unwrap() > 0, "the live subscriber saw the run");
        assert!(stats.records_written > 0, "the recorder wrote the run");
        counts.push((cycles, c));
    }
    let seen = console.records_seen();
    println!("the console received {seen} telemetry records");
    assert!(seen > 0.0, "the console was subscribed to the runs");
    done.store(true, Ordering::Relaxed);
    let forwarded = forwarder.join().unwrap();
    assert!(forwarded > 0);
    let (n_short, short) = counts[0];
    let (n_long, long) = counts[1];
    assert_eq!(
        (long.allocs, long.reallocs),
        (short.allocs, short.reallocs),
        "{} extra realtime cycles allocated {} times",
        n_long - n_short,
        long.allocs as i64 - short.allocs as i64
    );
    let _ = std::fs::remove_dir_all(&out_dir);
}

/// `hil console` on the rig, stopped on drop.
struct Console {
    child: std::process::Child,
    addr: String,
}

impl Console {
    fn start(rig: &str) -> Self {
        use std::io::BufRead;
        let mut child = std::process::Command::new(hil_binary())
            .args(["console", "--rig", rig, "--port", "0", "--rt-cpu", "1"])
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .expect("start hil console");
        let mut line = String::new();
        std::io::BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .expect("the console's address line");
        let addr = line
            .split("http://")
            .nth(1)
            .and_then(|r| r.split('/').next())
            .unwrap_or_else(|| panic!("no address in {line:?}"))
            .to_owned();
        Self { child, addr }
    }

    /// `hil_console_telemetry_records_total` from its /metrics.
    fn records_seen(&self) -> f64 {
        use std::io::{Read, Write};
        let mut s = std::net::TcpStream::connect(&self.addr).unwrap();
        write!(
            s,
            "GET /metrics HTTP/1.1\r\nHost: {}\r\nConnection: close\r\n\r\n",
            self.addr
        )
        .unwrap();
        let mut body = String::new();
        s.read_to_string(&mut body).unwrap();
        body.lines()
            .find_map(|l| l.strip_prefix("hil_console_telemetry_records_total{"))
            .and_then(|rest| rest.split("} ").nth(1))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or_else(|| panic!("no record count in the console's metrics:\n{body}"))
    }
}

impl Drop for Console {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
