//! `hil check` and `hil run` refuse the same hostile files, by key and its line, before
//! any daemon sees them, and `hil check` never reads more than an experiment can be.
use std::process::{Command, Stdio};
use std::time::Instant;

use hil_daemon::experiment::DEFAULT_EXPERIMENT;
use hil_tests::*;

fn hil(args: &[&str], file: &std::path::Path) -> (bool, String) {
    let out = Command::new(hil_binary())
        .args(args)
        .arg(file)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout),
    )
}

#[test]
fn hostile_experiment_files_are_refused_by_check_and_run_naming_the_key() {
    let dir = std::env::temp_dir().join(rig("check-refuses"));
    std::fs::create_dir_all(&dir).unwrap();
    let name_line = DEFAULT_EXPERIMENT
        .lines()
        .find(|l| l.starts_with("name ="))
        .unwrap();
    let line = |key: &str| {
        DEFAULT_EXPERIMENT
            .lines()
            .find(|l| l.starts_with(key))
            .unwrap()
            .to_owned()
    };
    let long_name = format!("name = \"{}\"", "n".repeat(300));
    let padded = format!("{DEFAULT_EXPERIMENT}\n#{}\n", "x".repeat(17 * 1024));
    // (matrix row, fault, the file, what the refusal must name)
    let cases: Vec<(&str, &str, String, &str)> = vec![
        (
            "check-duration-1e300",
            "duration_s = 1e300 (disk-check bypass)",
            DEFAULT_EXPERIMENT.replace(&line("duration_s"), "duration_s = 1e300"),
            "duration_s",
        ),
        (
            "check-amplitude-1e308",
            "amplitude = 1e308 (infinite RMS)",
            DEFAULT_EXPERIMENT.replace(&line("amplitude"), "amplitude = 1e308"),
            "reference.amplitude",
        ),
        (
            "check-name-300",
            "300-character name",
            DEFAULT_EXPERIMENT.replace(name_line, &long_name),
            "name",
        ),
        (
            "check-name-dotdot",
            "name \"..\"",
            DEFAULT_EXPERIMENT.replace(name_line, "name = \"..\""),
            "name",
        ),
        (
            "check-17kb",
            "17 KB experiment file",
            padded,
            "at most 16384",
        ),
    ];
    for (row, fault, text, key) in &cases {
        let p = dir.join(format!("{row}.toml"));
        std::fs::write(&p, text).unwrap();
        for args in [&["check"][..], &["--rig", "t-nonexistent-rig", "run"][..]] {
            let (ok, out) = hil(args, &p);
            assert!(!ok, "{row}: hil {args:?} accepted it:\n{out}");
            assert!(
                out.contains(key),
                "{row}: hil {args:?} did not name {key}:\n{out}"
            );
            // Refused by validation, not by the missing daemon.
            assert!(!out.contains("no answer"), "{row}: {out}");
            // A refused key is pointed at: the file, the key's line, the key.
            if !key.starts_with("at most") {
                let leaf = key.rsplit('.').next().unwrap();
                let at = text
                    .lines()
                    .position(|l| l.starts_with(&format!("{leaf} =")))
                    .unwrap()
                    + 1;
                let want = format!("{}:{at}: {key}:", p.display());
                assert!(
                    out.contains(&want),
                    "{row}: hil {args:?} did not say {want}:\n{out}"
                );
            }
        }
        fault_matrix_row(
            row,
            fault,
            "experiment file given to hil check and hil run",
            &if key.starts_with("at most") {
                "refused by both: larger than the 16384 bytes a submission carries".to_owned()
            } else {
                format!("refused by both, naming `{key}`; nothing submitted")
            },
            "n/a (never ran)",
            "0",
        );
    }
    // A device: refused at once, not read until memory runs out.
    let t = Instant::now();
    let (ok, out) = hil(&["check"], std::path::Path::new("/dev/zero"));
    assert!(!ok && out.contains("not a regular file"), "{out}");
    fault_matrix_row(
        "check-dev-zero",
        "hil check /dev/zero",
        "a character device as experiment file",
        "refused before reading: not a regular file",
        &format!(
            "n/a (never ran; refused in {:.0} ms)",
            t.elapsed().as_secs_f64() * 1e3
        ),
        "0",
    );
    let _ = std::fs::remove_dir_all(&dir);
}
