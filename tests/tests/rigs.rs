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

/// The iceoryx2 service files that name `rig`.
fn services_of(rig: &str) -> Vec<String> {
    let needle = format!("piezo-hil/{rig}/");
    std::fs::read_dir("/tmp/iceoryx2/services")
        .map(|d| {
            d.filter_map(|e| std::fs::read(e.ok()?.path()).ok())
                .filter_map(|b| {
                    let t = String::from_utf8_lossy(&b).into_owned();
                    t.lines()
                        .find(|l| l.starts_with("service_name") && l.contains(&needle))
                        .map(str::to_owned)
                })
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn a_daemon_that_shuts_down_leaves_no_service_of_its_rig_behind() {
    // A service file left without its shared segment made every later process that
    // opens the service fail with iceoryx2's SystemInFlux: hil-daq could not start on a
    // rig whose daemon had run and stopped.
    let rig = rig("rig-clean");
    let dir = std::env::temp_dir().join(&rig);
    let mut daemon = ServingDaemon::start(&rig, &dir.join("runs"), None);
    assert!(
        !services_of(&rig).is_empty(),
        "the daemon opened no service"
    );
    let out = daemon.hil(&["shutdown"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let status = daemon.wait_exit(std::time::Duration::from_secs(20));
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
    // A client's own teardown may lag behind the daemon's on a loaded machine, and a
    // process that died attached is cleaned up by the next one to start (`hil rigs`
    // here); a service file left without its segment survives both, as it did.
    let until = std::time::Instant::now() + std::time::Duration::from_secs(10);
    let mut cleaned = false;
    while !services_of(&rig).is_empty() && std::time::Instant::now() < until {
        if !cleaned && std::time::Instant::now() + std::time::Duration::from_secs(5) > until {
            let _ = daemon.hil(&["rigs"]);
            cleaned = true;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    assert_eq!(services_of(&rig), Vec::<String>::new());
    // And the I/O process starts on the rig afterwards.
    let _sim = SimProcess::start(&rig, None);
    std::thread::sleep(std::time::Duration::from_millis(500));
    let _ = std::fs::remove_dir_all(&dir);
}
