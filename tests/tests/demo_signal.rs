//! Ctrl-C on `hil demo`: the terminal sends SIGINT to its whole foreground process group.
//! The demo's children must not get it; the client stops the run, prints the summary,
//! exits non-zero and ends its children.
use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hil_tests::*;

fn experiment() -> String {
    PiFfSine::new("demo-sigint", "realtime", 1000.0, 60.0)
        .kp(0.0)
        .set(SLOW_REALTIME)
        .text()
}

/// Processes whose command line names `rig`.
fn processes_on(rig: &str) -> Vec<String> {
    let mut found = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        if cmd.contains(rig) {
            found.push(format!("{}: {cmd}", e.file_name().to_string_lossy()));
        }
    }
    found
}

#[test]
fn ctrl_c_on_demo_stops_the_run_prints_the_summary_and_exits_nonzero() {
    let tag = rig("demo-sigint");
    let dir = std::env::temp_dir().join(&tag);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let exp = dir.join("exp.toml");
    std::fs::write(&exp, experiment()).unwrap();
    let runs = dir.join("runs");
    // A process group of its own, as a shell's foreground job has.
    let demo = Command::new(hil_binary())
        .args(["demo", "--no-rt", "--experiment"])
        .arg(&exp)
        .arg("--output-dir")
        .arg(&runs)
        .process_group(0)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = demo.id() as i32;
    let demo_rig = format!("demo-{pid}");
    // Wait until the run records, so the run is live when the signal comes.
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        let live = std::fs::read_dir(&runs)
            .ok()
            .and_then(|mut d| d.next())
            .and_then(|e| e.ok())
            .is_some_and(|e| e.path().join("telemetry.npy").exists());
        if live {
            break;
        }
        assert!(Instant::now() < until, "the demo's run never started");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    let sent = Instant::now();
    // What the terminal does on Ctrl-C: SIGINT to the foreground process group.
    // SAFETY: kill(2) of the group we just created.
    assert_eq!(unsafe { libc::kill(-pid, libc::SIGINT) }, 0);
    let out = demo.wait_with_output().unwrap();
    let took = sent.elapsed();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("demo stdout:\n{stdout}\ndemo stderr:\n{stderr}\nended {took:?} after SIGINT");
    assert!(
        stdout.contains("experiment demo-sigint (") && stdout.contains("stopped on request"),
        "no summary of the stopped run:\n{stdout}\n{stderr}"
    );
    assert!(
        !stdout.contains("stopped by a signal"),
        "the daemon got the SIGINT:\n{stdout}"
    );
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    // The children are gone too (SIGTERM from the client), not left running.
    let until = Instant::now() + Duration::from_secs(5);
    while !processes_on(&demo_rig).is_empty() {
        assert!(
            Instant::now() < until,
            "children left running: {:?}",
            processes_on(&demo_rig)
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let summary: serde_json::Value = {
        let d = std::fs::read_dir(&runs)
            .unwrap()
            .next()
            .unwrap()
            .unwrap()
            .path();
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap()
    };
    assert_eq!(summary["end"]["reason"], "stopped", "{summary}");
    fault_matrix_row(
        "demo-sigint",
        "Ctrl-C on hil demo",
        "SIGINT to the demo's process group, as a terminal sends it",
        "run stopped by the client, summary printed, exit 130, children ended",
        &format!(
            "{:.0} ms from SIGINT to the demo's exit",
            took.as_secs_f64() * 1e3
        ),
        &summary["recording"]["records_lost"].to_string(),
    );
    let _ = std::fs::remove_dir_all(&dir);
}
