//! The deployment in deploy/: install.sh stages a complete installation, the units it
//! writes pass `systemd-analyze verify` without a single message, the hardening stays
//! where it is, and uninstall.sh removes what was installed.
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_owned()
}

fn temp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hil-deploy-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Stand-ins for the release binaries, so the test needs no release build.
fn fake_bins(dir: &Path) -> PathBuf {
    let bins = dir.join("bins");
    std::fs::create_dir_all(&bins).unwrap();
    for b in [
        "hil",
        "hil-daemon",
        "hil-plant-sim",
        "hil-jitter",
        "hil-daq",
        "hil-daq-emulator",
    ] {
        let p = bins.join(b);
        std::fs::write(&p, "#!/bin/sh\nexit 0\n").unwrap();
        Command::new("chmod").arg("755").arg(&p).status().unwrap();
    }
    bins
}

fn install(root: &Path, extra: &[&str]) -> std::process::Output {
    let bins = fake_bins(root);
    Command::new("bash")
        .arg(repo().join("deploy/install.sh"))
        .arg("--prefix")
        .arg(root.join("usr"))
        .arg("--etc")
        .arg(root.join("etc"))
        .args(["--no-user", "--no-build", "--bin-dir"])
        .arg(bins)
        .args(extra)
        .output()
        .expect("run install.sh")
}

fn units(root: &Path) -> Vec<PathBuf> {
    let u = root.join("etc/systemd/system");
    vec![
        u.join("hil-daemon.service"),
        u.join("hil-io@sim.service"),
        u.join("hil-io@daq.service"),
    ]
}

fn systemd_analyze() -> bool {
    let ok = Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        hil_test_support::skip("systemd-analyze is not installed (Debian package systemd)");
    }
    ok
}

#[test]
fn installed_units_verify_without_a_message() {
    if !systemd_analyze() {
        return;
    }
    let root = temp("verify");
    let out = install(&root, &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = Command::new("systemd-analyze")
        .args(["verify", "--man=no"])
        .args(units(&root))
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&v.stdout),
        String::from_utf8_lossy(&v.stderr)
    );
    assert!(
        v.status.success() && text.trim().is_empty(),
        "verify:\n{text}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn verify_catches_a_broken_unit() {
    // The check above can fail: a unit pointing at a missing program is reported.
    if !systemd_analyze() {
        return;
    }
    let root = temp("broken");
    assert!(install(&root, &[]).status.success());
    std::fs::remove_file(root.join("usr/bin/hil-daemon")).unwrap();
    let v = Command::new("systemd-analyze")
        .args(["verify", "--man=no"])
        .arg(&units(&root)[0])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&v.stderr);
    assert!(text.contains("hil-daemon"), "{text}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn hardening_leaves_only_the_realtime_capabilities() {
    if !systemd_analyze() {
        return;
    }
    let root = temp("security");
    assert!(install(&root, &[]).status.success());
    for unit in units(&root) {
        let text = std::fs::read_to_string(if unit.exists() {
            unit.clone()
        } else {
            unit.with_file_name("hil-io@.service")
        })
        .unwrap();
        for needed in [
            "CapabilityBoundingSet=CAP_SYS_NICE CAP_IPC_LOCK",
            "LimitRTPRIO=99",
            "LimitMEMLOCK=infinity",
            "RemoveIPC=no",
            "PrivateTmp=no",
            "User=piezo-hil",
            "CPUAffinity=",
        ] {
            assert!(
                text.contains(needed),
                "{}: {needed} missing",
                unit.display()
            );
        }
        let s = Command::new("systemd-analyze")
            .args(["security", "--offline=true", "--man=no"])
            .arg(&unit)
            .output()
            .unwrap();
        let out = String::from_utf8_lossy(&s.stdout);
        let level: f64 = out
            .lines()
            .find_map(|l| l.split("exposure level for ").nth(1))
            .and_then(|r| r.split(": ").nth(1))
            .and_then(|r| r.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no exposure level in:\n{out}"));
        // 1.8-1.9 when written; above 3 means a hardening line was lost.
        assert!(level <= 3.0, "{}: exposure {level}\n{out}", unit.display());
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn dry_run_changes_nothing_and_uninstall_removes_everything() {
    let root = temp("dry");
    let out = install(&root, &["--dry-run"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains("+ install -D -m 0755"), "{said}");
    assert!(!root.join("usr").exists() && !root.join("etc").exists());

    assert!(install(&root, &[]).status.success());
    assert!(root.join("etc/piezo-hil/daemon.toml").is_file());
    // What a lab engineer reaches for after the install: the emulator, the examples, the
    // docs, and a template for the card's configuration (never daq.toml itself).
    assert!(root.join("usr/bin/hil-daq-emulator").is_file());
    let doc = root.join("usr/share/doc/piezo-hil");
    for f in [
        "README.md",
        "lab-pc.md",
        "daq.md",
        "console.md",
        "identify.md",
    ] {
        assert!(doc.join(f).is_file(), "{f} not installed");
    }
    for e in std::fs::read_dir(repo().join("examples")).unwrap() {
        let name = e.unwrap().file_name();
        assert!(
            doc.join("examples").join(&name).is_file(),
            "{name:?} not installed"
        );
    }
    assert!(root.join("etc/piezo-hil/daq.toml.example").is_file());
    assert!(!root.join("etc/piezo-hil/daq.toml").exists());
    let tmpfiles = std::fs::read_to_string(root.join("etc/tmpfiles.d/piezo-hil.conf")).unwrap();
    assert!(
        tmpfiles.contains("d /tmp/iceoryx2 0750 piezo-hil piezo-hil -"),
        "{tmpfiles}"
    );
    let link = std::fs::read_link(root.join("usr/lib/piezo-hil/io/sim")).unwrap();
    assert_eq!(link, root.join("usr/bin/hil-plant-sim"));
    // An edited configuration survives a reinstall.
    std::fs::write(root.join("etc/piezo-hil/daemon.toml"), "# mine\n").unwrap();
    assert!(install(&root, &[]).status.success());
    assert_eq!(
        std::fs::read_to_string(root.join("etc/piezo-hil/daemon.toml")).unwrap(),
        "# mine\n"
    );
    let un = Command::new("bash")
        .arg(repo().join("deploy/uninstall.sh"))
        .arg("--prefix")
        .arg(root.join("usr"))
        .output()
        .unwrap();
    assert!(
        un.status.success(),
        "{}",
        String::from_utf8_lossy(&un.stderr)
    );
    assert!(!root.join("usr/bin/hil-daemon").exists());
    assert!(!root.join("etc/systemd/system/hil-daemon.service").exists());
    assert!(!doc.exists(), "{} is left behind", doc.display());
    assert!(!root.join("etc/piezo-hil/daq.toml.example").exists());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn installed_configs_are_the_ones_the_programs_accept() {
    let text = std::fs::read_to_string(repo().join("deploy/config/daemon.toml")).unwrap();
    let cfg = hil_daemon::config::DaemonConfig::parse(&text, "deploy/config/daemon.toml").unwrap();
    // Absolute: the unit's working directory must not decide where results go.
    assert_eq!(cfg.output_dir, "/var/lib/piezo-hil/runs");
    let sim = std::fs::read_to_string(repo().join("deploy/config/sim.toml")).unwrap();
    hil_plant_sim::SimConfig::parse(&sim, "deploy/config/sim.toml").unwrap();
}

#[test]
fn run_with_sudo_the_build_is_the_invoking_users() {
    // As root with SUDO_USER set (what `sudo deploy/install.sh` gives), cargo runs as that
    // user with their rustup cargo on PATH; root's own PATH may have no cargo at all.
    if unsafe { libc::geteuid() } != 0 {
        hil_test_support::skip("not root: sudo's environment cannot be reproduced");
        return;
    }
    let root = temp("sudo");
    let out = Command::new("bash")
        .arg(repo().join("deploy/install.sh"))
        .arg("--dry-run")
        .arg("--destdir")
        .arg(&root)
        .env("SUDO_USER", "nobody")
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let build = said
        .lines()
        .find(|l| l.contains("cargo build"))
        .unwrap_or_else(|| panic!("no build in:\n{said}"));
    assert!(
        build.starts_with("+ sudo -u nobody -H env PATH="),
        "{build}"
    );
    assert!(build.contains("/.cargo/bin:"), "{build}");
    assert!(build.contains("-p hil-daq --bins"), "{build}");
    let _ = std::fs::remove_dir_all(&root);
}
