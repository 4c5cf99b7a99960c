//! Submissions to one long-lived daemon from many clients at once: exactly one runs, every
//! other client is refused by its own experiment's name, and the one that runs is told
//! about its own run and no other.
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hil_tests::*;

/// A realtime run at 1 kHz that lasts until it is stopped: long enough that every other
/// submission arrives while it runs. Lenient on misses, since twenty clients start at
/// once on this machine's two cores.
fn long_run(name: &str) -> String {
    PiFfSine::new(name, "realtime", 1000.0, 60.0)
        .kp(0.0)
        .set(SLOW_REALTIME)
        .text()
}

#[test]
fn twenty_concurrent_submissions_run_exactly_one_and_refuse_the_rest_by_name() {
    const N: usize = 20;
    let rig = rig("submit20");
    let dir = std::env::temp_dir().join(&rig);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let _sim = SimProcess::start(&rig, None);
    let runs = dir.join("runs");
    let mut daemon = ServingDaemon::start(&rig, &runs, None);

    let names: Vec<String> = (0..N).map(|i| format!("concurrent-{i:02}")).collect();
    let files: Vec<_> = names
        .iter()
        .map(|n| {
            let p = dir.join(format!("{n}.toml"));
            std::fs::write(&p, long_run(n)).unwrap();
            p
        })
        .collect();
    let mut clients: Vec<Option<std::process::Child>> = files
        .iter()
        .enumerate()
        .map(|(i, f)| {
            // Every other client asks for JSON: its stdout must then be JSON alone.
            let json: &[&str] = if i % 2 == 1 { &["--json"] } else { &[] };
            Some(
                Command::new(hil_binary())
                    .args(["--rig", &rig, "run"])
                    .args(json)
                    .arg(f)
                    .stdin(Stdio::null())
                    .stdout(Stdio::piped())
                    .stderr(Stdio::piped())
                    .spawn()
                    .unwrap(),
            )
        })
        .collect();

    // Every refused client ends by itself; the one that runs goes on.
    let until = Instant::now() + Duration::from_secs(60);
    let mut outputs: Vec<Option<std::process::Output>> = (0..N).map(|_| None).collect();
    let running = loop {
        let mut alive = Vec::new();
        for (i, c) in clients.iter_mut().enumerate() {
            if let Some(child) = c {
                if child.try_wait().unwrap().is_none() {
                    alive.push(i);
                } else {
                    outputs[i] = Some(c.take().unwrap().wait_with_output().unwrap());
                }
            }
        }
        if alive.len() <= 1 {
            break alive.first().copied();
        }
        assert!(
            Instant::now() < until,
            "{} clients still running after 60 s",
            alive.len()
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let winner = running.expect("one submission must still be running");

    // While it runs, status names it, and shows no stale heartbeat answer.
    let st = daemon.hil(&["status"]);
    let st_out = String::from_utf8_lossy(&st.stdout).to_string();
    println!("hil status during the run:\n{st_out}");
    assert!(st.status.success(), "{st_out}");
    assert!(st_out.contains("state running"), "{st_out}");
    assert!(st_out.contains(&names[winner]), "{st_out}");
    assert!(
        !st_out.contains("last answer"),
        "stale heartbeat shown: {st_out}"
    );

    let stop = daemon.hil(&["stop"]);
    assert!(
        stop.status.success(),
        "{}",
        String::from_utf8_lossy(&stop.stderr)
    );
    outputs[winner] = Some(clients[winner].take().unwrap().wait_with_output().unwrap());
    // Stopping an idle rig is where a stop would leave it: success, said in words.
    let again = daemon.hil(&["stop"]);
    let said = String::from_utf8_lossy(&again.stdout);
    assert!(
        again.status.success() && said.contains("nothing is running"),
        "{said}"
    );

    let mut ran = 0;
    let mut refused = 0;
    for (i, out) in outputs.iter().enumerate() {
        let out = out.as_ref().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        if out.status.success() {
            ran += 1;
            assert_eq!(i, winner);
            // Its own experiment's summary, and no other's.
            let report = if i % 2 == 1 {
                let v: serde_json::Value = serde_json::from_str(&stdout)
                    .unwrap_or_else(|e| panic!("--json gave more than JSON ({e}):\n{stdout}"));
                assert_eq!(v["experiment"], names[i].as_str(), "{v}");
                assert_eq!(v["end"]["reason"], "stopped", "{v}");
                let dir = v["output_dir"].as_str().expect("output_dir in the JSON");
                assert!(
                    std::path::Path::new(dir).join("summary.json").is_file(),
                    "{dir}"
                );
                stderr.to_string()
            } else {
                stdout.to_string()
            };
            assert!(
                report.contains(&format!("experiment {} (", names[i])),
                "client {i} printed another run's summary:\n{report}"
            );
            assert!(report.contains("stopped on request"), "{report}");
            assert!(report.contains("results written to "), "{report}");
        } else {
            refused += 1;
            assert!(
                stderr.contains(&format!("experiment {:?} refused", names[i])),
                "client {i} ({}) was not refused by its own name:\n{stderr}{stdout}",
                names[i]
            );
            assert!(
                !stdout.contains("experiment "),
                "a refused client printed a summary:\n{stdout}"
            );
        }
    }
    assert_eq!((ran, refused), (1, N - 1));
    let dirs: Vec<String> = std::fs::read_dir(&runs)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(dirs.len(), 1, "exactly one run directory: {dirs:?}");
    assert!(
        dirs[0].starts_with(&format!("{}-", names[winner])),
        "{dirs:?}"
    );
    fault_matrix_row(
        "submission-concurrent",
        "20 concurrent submissions to one daemon",
        "20 `hil run` started at once on one rig",
        &format!(
            "1 ran ({}), {} refused naming their own experiment",
            names[winner],
            N - 1
        ),
        "no change: refused runs never drive the outputs",
        "0",
    );

    // The same daemon takes a second run to its end, then `hil shutdown` ends it.
    let second = dir.join("second.toml");
    let text = PiFfSine::new("second-run", "lockstep", 10_000.0, 0.2)
        .kp(0.0)
        .text();
    std::fs::write(&second, text).unwrap();
    let out = daemon.hil(&["run", second.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("experiment second-run (") && stdout.contains("completed"),
        "{stdout}"
    );
    assert!(stdout.contains("results written to "), "{stdout}");
    let out = daemon.hil(&["shutdown"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let status = daemon
        .wait_exit(Duration::from_secs(10))
        .expect("the daemon exits after hil shutdown");
    assert!(status.success(), "{status}");
    drop(daemon);
    let _ = std::fs::remove_dir_all(&dir);
}
