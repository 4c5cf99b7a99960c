//! Changing a running experiment from a terminal, as a control engineer tunes a stage:
//! `hil set` against a long-lived daemon and the simulator. Each change lands at one
//! cycle k (flagged in the recorded telemetry, listed in the summary with who, old and
//! new), u does not jump where kp changes, a value the file could not have is refused in
//! words, and the lockstep run is reproduced bit for bit by its summary's changes given
//! back as `[[tuning]]`.
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use shm_schema::TELEMETRY_RETUNED;

use hil_tests::*;

/// Lockstep at 50 kHz (where Table 3.1's kp = 3 is stable) for 1 000 000 cycles: long
/// enough in wall time for `hil set` to arrive while it runs, even on a host that steps
/// the loop at half a million cycles a second.
const CYCLES: u64 = 1_000_000;
/// Where the scheduled kp change lands: late enough that the run cannot have passed it
/// when the commands before it are done, and far from the immediate change.
const KP_AT: u64 = 800_000;

fn experiment(name: &str) -> String {
    PiFfSine::new(name, "lockstep", 50_000.0, CYCLES as f64 / 50_000.0)
        .kp(3.0)
        .frequency(10.0)
        .text()
}

fn run_json(rig: &str, file: &std::path::Path) -> std::process::Child {
    Command::new(hil_binary())
        .args(["--rig", rig, "run", "--json"])
        .arg(file)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn summary_of(child: std::process::Child) -> serde_json::Value {
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "hil run failed: {}{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

fn records(summary: &serde_json::Value) -> Vec<hil_recorder::Record> {
    let dir = std::path::PathBuf::from(summary["output_dir"].as_str().unwrap());
    hil_recorder::read_npy(&dir.join(hil_recorder::NPY_FILE)).unwrap()
}

fn text(out: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

#[test]
fn hil_set_changes_a_running_loop_at_one_cycle_bumplessly_and_the_run_replays_from_its_summary() {
    let rig = rig("tuning");
    let dir = std::env::temp_dir().join(&rig);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let _sim = SimProcess::start(&rig, None);
    let daemon = ServingDaemon::start(&rig, &dir.join("runs"), None);

    let nothing = daemon.hil(&["set", "kp", "1"]);
    assert!(!nothing.status.success());
    assert!(
        text(&nothing).contains("nothing is running"),
        "{}",
        text(&nothing)
    );

    let file = dir.join("tuned.toml");
    let base = experiment("tuned");
    std::fs::write(&file, &base).unwrap();
    let run = run_json(&rig, &file);
    let until = Instant::now() + Duration::from_secs(30);
    while !text(&daemon.hil(&["status"])).contains("state running") {
        assert!(Instant::now() < until, "the run did not start");
        std::thread::sleep(Duration::from_millis(10));
    }

    // The immediate change first, while the run is surely young; the scheduled one last.
    let out = daemon.hil(&["set", "reference.amplitude", "20"]);
    assert!(out.status.success(), "{}", text(&out));
    let list = daemon.hil(&["set"]);
    assert!(list.status.success(), "{}", text(&list));
    assert!(text(&list).contains("kp"), "{}", text(&list));
    assert!(
        text(&list).contains("reference.frequency"),
        "{}",
        text(&list)
    );
    let refused = daemon.hil(&["set", "kp", "-1"]);
    assert!(!refused.status.success());
    assert!(
        text(&refused).contains("kp = -1 refused: must be finite and >= 0, got -1"),
        "{}",
        text(&refused)
    );
    let at = KP_AT.to_string();
    let out = daemon.hil(&["set", "kp", "2", "--at-cycle", &at]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains(&format!("kp: 3 -> 2 at cycle {KP_AT}")),
        "{}",
        text(&out)
    );

    let live = summary_of(run);
    assert_eq!(live["end"]["reason"], "completed", "{live}");
    let changes = live["changes"].as_array().unwrap().clone();
    assert_eq!(changes.len(), 2, "{live}");
    let named = |n: &str| changes.iter().find(|c| c["name"] == n).unwrap().clone();
    let (amp, kp) = (named("reference.amplitude"), named("kp"));
    assert_eq!(
        (kp["k"].as_u64(), kp["old"].as_f64()),
        (Some(KP_AT), Some(3.0))
    );
    assert!(kp["who"].as_str().unwrap().starts_with("hil set"), "{kp}");
    let k_amp = amp["k"].as_u64().unwrap();
    assert!(k_amp < KP_AT, "{amp}");

    let recs = records(&live);
    let flagged: Vec<u64> = recs
        .iter()
        .filter(|r| r.flags & TELEMETRY_RETUNED != 0)
        .map(|r| r.seq)
        .collect();
    assert_eq!(flagged, [k_amp, KP_AT]);
    // Bumpless: the step of u across the kp change is no larger than the largest step of
    // the cycles before it.
    let at = recs.iter().position(|r| r.seq == KP_AT).unwrap();
    let du = |i: usize| (recs[i].u - recs[i - 1].u).abs();
    let before = (at - 2_000..at).map(du).fold(0.0, f64::max);
    assert!(
        du(at) <= before,
        "|Δu| at the kp change {} V, largest of the 2000 cycles before {before} V",
        du(at)
    );

    // The same run again from its summary's changes, as [[tuning]]: the same trace.
    let mut replay = base.replace("name = \"tuned\"", "name = \"replayed\"");
    let mut in_order = changes.clone();
    in_order.sort_by_key(|c| c["k"].as_u64());
    for c in &in_order {
        replay.push_str(&format!(
            "\n[[tuning]]\nat_cycle = {}\nname = {}\nvalue = {}\n",
            c["k"], c["name"], c["new"]
        ));
    }
    let file = dir.join("replayed.toml");
    std::fs::write(&file, &replay).unwrap();
    let again = summary_of(run_json(&rig, &file));
    let again_recs = records(&again);
    assert_eq!(again["changes"].as_array().unwrap().len(), 2, "{again}");
    assert!(
        again["changes"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c["who"] == "experiment file"),
        "{again}"
    );
    assert_eq!(recs.len(), again_recs.len());
    let trace = |r: &hil_recorder::Record| {
        (
            r.seq,
            r.r.to_bits(),
            r.y.to_bits(),
            r.u.to_bits(),
            r.flags & TELEMETRY_RETUNED,
        )
    };
    let differ = recs
        .iter()
        .zip(&again_recs)
        .position(|(a, b)| trace(a) != trace(b));
    assert_eq!(
        differ, None,
        "the replay differs from the live run at record {differ:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
