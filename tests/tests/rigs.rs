//! Which rigs run here: `hil rigs` lists a serving daemon and its state, and a client
//! pointed at a rig no daemon serves is told so at once, with the rigs that do exist.
use hil_tests::*;

#[test]
fn hil_rigs_lists_a_serving_daemon_and_a_wrong_rig_names_the_real_ones() {
    let rig = rig("rigs");
    let dir = std::env::temp_dir().join(&rig);
    let _sim = SimProcess::start(&rig, None);
    let daemon = ServingDaemon::start(&rig, &dir.join("runs"), None);
    let out = daemon.hil(&["rigs"]);
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{text}");
    let line = text
        .lines()
        .find(|l| l.starts_with(&rig))
        .unwrap_or_else(|| panic!("{rig} not listed:\n{text}"));
    assert!(line.ends_with("idle"), "{line}");

    let wrong = format!("{rig}x");
    let out = std::process::Command::new(hil_binary())
        .args(["--rig", &wrong, "status"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("no hil-daemon serves rig {wrong:?}")) && err.contains(&rig),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
