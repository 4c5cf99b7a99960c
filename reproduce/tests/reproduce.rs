//! A reduced `hil reproduce`: the files appear and Table 3.1 is within 10 %.
use hil_reproduce::run::reproduce;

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
    assert!(md.starts_with("# Reproducing the papers\n"), "{md}");
    assert!(
        md.contains(&format!(
            "`hil reproduce --out {} --only table-3-1 --quick`",
            dir.display()
        )),
        "{md}"
    );
    assert!(
        md.contains("| Table 3.1 @ 50 Hz | max \\|e\\| (µm) | 0.3900 |"),
        "{md}"
    );
    let csv = std::fs::read_to_string(dir.join("reproduce.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}");
    assert!(reproduce(&dir, Some("no-such"), true).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The simulator's velocity channel reaches the SMC through the daemon's cycle, and the
/// settling band is reported.
#[test]
fn velocity_channel_and_settling_band_through_the_daemon_cycle() {
    use hil_reproduce::cases::Case;
    use hil_reproduce::run::run_case;
    let case = |velocity: &str| Case {
        name: format!("smc-{velocity}"),
        stem: String::new(),
        experiment: format!(
            "name = \"smc\"\nmode = \"lockstep\"\nrate_hz = 200000.0\nduration_s = 0.1\n\
             [evaluation]\nlast_periods = 2.0\nsettling_band = 1.0\n\
             [limits]\noutput_min = -20.0\noutput_max = 20.0\n\
             [reference]\nkind = \"sine\"\namplitude = 25.0\nfrequency = 50.0\noffset = 10.0\n\
             [controller]\nkind = \"smc\"\nvelocity = \"{velocity}\"\n"
        ),
        simulator: "[plant]\nkind = \"nano-op65\"\nweight_perturbation = 0.15\n".into(),
        quantities: Vec::new(),
        plot: false,
        unit: "µm",
    };
    let (plant, _) = run_case(&case("plant")).unwrap();
    let (observer, _) = run_case(&case("observer")).unwrap();
    let (p, o) = (plant.metrics.max_abs_error, observer.metrics.max_abs_error);
    println!("max |e|: true velocity {p:.4} µm, observer {o:.4} µm");
    assert!(p < 0.3 && o < 0.3, "{p} {o}");
    // The channel reached the controller: the two runs differ.
    assert_ne!(p, o);
    assert_eq!(plant.settling_band, Some(1.0));
    let t = plant.settling_time_s.expect("settles into ±1 µm");
    assert!(t > 0.0 && t < 0.05, "{t}");
    assert!(plant.peak_abs_u_run >= plant.metrics.peak_abs_u);
}
