//! A reduced `hil reproduce`: the files appear and Table 3.1 is within 10 %.
use hil_cli::reproduce::reproduce;

#[test]
fn reduced_reproduce_writes_the_table_and_matches_table_3_1() {
    let dir = std::env::temp_dir().join(format!("hil-reproduce-{}", std::process::id()));
    let report = reproduce(&dir, Some("table-3-1"), true).unwrap();
    for f in [
        "reproduce.md",
        "reproduce.csv",
        "traces/table-3-1-50hz.csv",
        "traces/table-3-1-50hz-tracking.png",
        "traces/table-3-1-50hz-error.svg",
    ] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
    assert_eq!(report.rows.len(), 3);
    for r in &report.rows {
        assert!(
            (r.ratio() - 1.0).abs() < 0.10,
            "{}: {} vs {}",
            r.experiment,
            r.ours,
            r.paper
        );
    }
    let md = std::fs::read_to_string(dir.join("reproduce.md")).unwrap();
    assert!(
        md.contains("| Table 3.1 @ 50 Hz | max \\|e\\| (µm) | 0.3900 |"),
        "{md}"
    );
    let csv = std::fs::read_to_string(dir.join("reproduce.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}");
    assert!(reproduce(&dir, Some("no-such"), true).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}
