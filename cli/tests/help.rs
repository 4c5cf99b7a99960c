//! Every program of the rig is reachable from `hil`, and `hil --help` says so.
use std::process::Command;

#[test]
fn hil_help_names_every_program_and_each_answers_its_own_help() {
    let hil = env!("CARGO_BIN_EXE_hil");
    let out = Command::new(hil).arg("--help").output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    for program in ["daemon", "plant-sim", "daq", "daq-emulator", "jitter"] {
        assert!(
            text.lines().any(|l| l.trim_start().starts_with(program)),
            "{program} missing from hil --help:\n{text}"
        );
        let own = Command::new(hil)
            .args([program, "--help"])
            .output()
            .unwrap();
        assert!(own.status.success(), "hil {program} --help failed");
        assert!(
            String::from_utf8_lossy(&own.stdout).contains("Usage"),
            "{program}"
        );
    }
}
