//! `hil reproduce` as users type it: the subcommand reaches the reproduction crate, prints
//! the Markdown table and writes its files.
use std::process::Command;

#[test]
fn hil_reproduce_quick_prints_the_table_and_writes_the_files() {
    let dir = std::env::temp_dir().join(format!("hil-cli-reproduce-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(["reproduce", "--quick", "--only", "table-3-1", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("| Table 3.1 @ 50 Hz | max \\|e\\| (µm) | 0.3900 |"),
        "{stdout}"
    );
    assert!(dir.join("reproduce.md").exists() && dir.join("reproduce.csv").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn readme_mode_refuses_the_reduced_sets() {
    // The README states full-run numbers: a quick run must not be able to rewrite them.
    let out = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(["reproduce", "--quick", "--readme", "/nonexistent/README.md"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("cannot be used with"), "{stderr}");
}
