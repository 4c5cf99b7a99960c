//! `hil freqresp` and `hil identify` as a lab would use them, on the simulated stages:
//! runs go through the real daemon and simulator processes (`hil demo`, lockstep) or the
//! daemon's cycle in-process (`--sim`), and the results are checked against the
//! simulator's own parameters.
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use hil_control::bouc_wen::BimorphParams;
use hil_reproduce::cases::{Case, Metric, Quantity, Stated};
use hil_reproduce::run::run_case;

fn hil(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hil-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn examples(file: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples")
        .join(file)
        .display()
        .to_string()
}

/// Runs `experiment` text through `hil demo` against `sim` and returns the run directory.
fn demo(dir: &Path, name: &str, experiment: &str, sim: &str) -> PathBuf {
    let exp = dir.join(format!("{name}.toml"));
    std::fs::write(&exp, experiment).unwrap();
    let runs = dir.join("runs");
    let o = hil(&[
        "demo",
        "--experiment",
        exp.to_str().unwrap(),
        "--plant-config",
        sim,
        "--output-dir",
        runs.to_str().unwrap(),
        "--no-rt",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let found: Vec<PathBuf> = std::fs::read_dir(&runs)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(&format!("{name}-"))
        })
        .collect();
    assert_eq!(found.len(), 1, "{found:?}");
    found[0].clone()
}

fn table_3_1_case(f: f64, inverse: &str) -> Case {
    let duration = f64::max(1.0, 3.0 / f) + 2.0 / f;
    Case {
        name: format!("Table 3.1 @ {f} Hz"),
        stem: format!("t31-{f}"),
        experiment: format!(
            "name = \"t31-{f}\"\nmode = \"lockstep\"\nrate_hz = 200000.0\nduration_s = {duration}\n\
             [evaluation]\nlast_periods = 2.0\n[limits]\noutput_min = -20.0\noutput_max = 20.0\n\
             [reference]\nkind = \"sine\"\namplitude = 25.0\nfrequency = {f:.1}\n\
             [controller]\nkind = \"pi-ff\"\nkp = 3.0\nki = 50.0\ng = 1.0\n{inverse}\n"
        ),
        simulator: "[plant]\nkind = \"nano-op65\"\nweight_perturbation = 0.15\n".into(),
        quantities: vec![Quantity {
            label: "max |e| (µm)",
            metric: Metric::MaxAbsError,
            paper: 0.0,
            note: String::new(),
            stated: Stated::Value,
        }],
        plot: false,
        unit: "µm",
    }
}

fn identified_inverse(dir: &Path, run: &Path, how: &[&str]) -> String {
    let out = dir.join(format!(
        "model-{}",
        how.join("").replace([',', '-', '.'], "")
    ));
    let mut args = vec![
        "identify",
        run.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(how);
    let o = hil(&args);
    assert!(o.status.success(), "{}", text(&o));
    let line = std::fs::read_to_string(out.join("inverse.toml"))
        .unwrap()
        .lines()
        .find(|l| l.starts_with("inverse = "))
        .unwrap()
        .to_owned();
    for f in ["loop.png", "loop-residual.png", "identify.md"] {
        assert!(out.join(f).exists(), "{f}");
    }
    line
}

#[test]
fn the_identified_inverse_tracks_table_3_1_within_10_percent_of_the_nominal() {
    let dir = scratch("identify-t31");
    let loop_text = std::fs::read_to_string(examples("identify-loop.toml")).unwrap();
    let run = demo(
        &dir,
        "identify-loop",
        &loop_text,
        &examples("identify-sim.toml"),
    );
    let given = identified_inverse(&dir, &run, &["--thresholds", "0,0.63,1.27,2.54,4.45"]);
    // Not knowing the stage's thresholds: 40 plays spread over the swing (10 are within
    // 1 % at 10 Hz but about 10 % high at 100 Hz, where the narrow plays matter).
    let spread = identified_inverse(&dir, &run, &["--plays", "40"]);
    for f in [10.0, 100.0, 200.0] {
        let nominal = run_case(&table_3_1_case(f, "inverse = \"nano-op65\""))
            .unwrap()
            .0
            .metrics
            .max_abs_error;
        for (label, inv) in [("paper's thresholds", &given), ("40 spread plays", &spread)] {
            let ours = run_case(&table_3_1_case(f, inv))
                .unwrap()
                .0
                .metrics
                .max_abs_error;
            let ratio = ours / nominal;
            eprintln!("{f} Hz, {label}: identified {ours:.4} µm, nominal {nominal:.4} µm, ratio {ratio:.4}");
            assert!(
                (ratio - 1.0).abs() < 0.10,
                "{f} Hz {label}: {ours} vs {nominal}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_loop_and_a_stepped_sine_give_a_plant_the_simulator_takes_and_that_behaves_as_the_stage() {
    let dir = scratch("identify-plant");
    let sim = examples("identify-sim.toml");
    let loop_text = std::fs::read_to_string(examples("identify-loop.toml")).unwrap();
    let looped = demo(&dir, "identify-loop", &loop_text, &sim);
    let stepped_text = std::fs::read_to_string(examples("freqresp-stepped.toml")).unwrap();
    let stepped = demo(&dir, "freqresp-stepped", &stepped_text, &sim);
    let out = dir.join("model");
    let o = hil(&[
        "identify",
        looped.to_str().unwrap(),
        stepped.to_str().unwrap(),
        "--thresholds",
        "0,0.63,1.27,2.54,4.45",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let plant_text = std::fs::read_to_string(out.join("plant.toml")).unwrap();
    let table: toml::Table = toml::from_str(&plant_text).unwrap();
    let spec: hil_control::spec::PlantSpec = table["plant"].clone().try_into().unwrap();
    let hil_control::spec::PlantSpec::LinearTf(tf) = &spec else {
        panic!("{plant_text}")
    };
    assert!(tf.hysteresis.is_some(), "{plant_text}");
    // Driven as the stage is, the model follows it: a 10 Hz sine of 0..10 V, noise-free.
    let ts = 2e-5;
    let mut model = spec.build(ts).unwrap();
    let mut stage = hil_control::plant::nano_op65(&Default::default(), ts).unwrap();
    let r = hil_control::reference::Reference::sine(5.0, 10.0, 5.0, 0.0).unwrap();
    let mut worst: f64 = 0.0;
    let mut peak: f64 = 0.0;
    for k in 0..20_000 {
        let u = r.eval(k as f64 * ts).r;
        hil_control::Plant::step(&mut *model, u);
        hil_control::Plant::step(&mut stage, u);
        let y = hil_control::Plant::true_output(&stage);
        worst = worst.max((model.true_output() - y).abs());
        peak = peak.max(y.abs());
    }
    eprintln!("identified plant against the stage: max |dy| {worst:.4} µm of {peak:.2} µm");
    assert!(worst < 0.005 * peak, "{worst} of {peak}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn freqresp_gives_the_bimorphs_small_signal_resonance_within_2_percent() {
    let dir = scratch("freqresp-bimorph");
    let sim = dir.join("bimorph.toml");
    std::fs::write(
        &sim,
        "[plant]\nkind = \"bimorph\"\nnoise_std = 1e-9\nadc_bits = 16\nadc_range = [-2e-5, 2e-5]\nseed = 5\n",
    )
    .unwrap();
    let exp = dir.join("sweep.toml");
    std::fs::write(
        &exp,
        "name = \"bimorph-sweep\"\nmode = \"lockstep\"\nrate_hz = 10000.0\nduration_s = 17.0\n\
         [limits]\noutput_min = -5.0\noutput_max = 5.0\n\
         [reference]\nkind = \"stepped-sine\"\namplitude = 0.5\nstart_frequency = 50.0\nend_frequency = 130.0\nsteps = 25\nperiods = 20\nsettle_periods = 30\n\
         [controller]\nkind = \"open-loop\"\n",
    )
    .unwrap();
    let out = dir.join("fr");
    let o = hil(&[
        "freqresp",
        exp.to_str().unwrap(),
        "--sim",
        sim.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    let fr: f64 = t
        .split("resonance ")
        .nth(1)
        .and_then(|s| s.split(" Hz").next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no resonance in: {t}"));
    let p = BimorphParams::CHEN;
    let wn = (p.k / p.m).sqrt();
    let zeta = p.b / (2.0 * (p.k * p.m).sqrt());
    let linear = wn * (1.0 - 2.0 * zeta * zeta).sqrt() / std::f64::consts::TAU;
    eprintln!("bimorph: freqresp resonance {fr} Hz, linear part {linear:.3} Hz");
    assert!((fr / linear - 1.0).abs() < 0.02, "{fr} vs {linear}");
    for f in ["freqresp.csv", "bode-magnitude.png", "bode-phase.png"] {
        assert!(out.join(f).exists(), "{f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_records_and_requests_are_refused_saying_what_is_missing() {
    let dir = scratch("identify-refusals");
    let sim = examples("identify-sim.toml");
    let loop_text = std::fs::read_to_string(examples("identify-loop.toml")).unwrap();
    let refused = |run: &Path, want: &str| {
        let out = dir.join("model");
        let o = hil(&[
            "identify",
            run.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let t = text(&o);
        assert!(!o.status.success(), "{t}");
        assert!(t.contains(want), "wanted {want:?} in: {t}");
        assert!(
            !out.join("inverse.toml").exists(),
            "a model was written: {t}"
        );
    };
    let short = demo(
        &dir,
        "short",
        &loop_text
            .replace("name = \"identify-loop\"", "name = \"short\"")
            .replace("duration_s = 5.0", "duration_s = 0.01"),
        &sim,
    );
    refused(
        &short,
        "samples; a PI fit of this many plays needs at least",
    );
    let clipped = demo(
        &dir,
        "clipped",
        &loop_text
            .replace("name = \"identify-loop\"", "name = \"clipped\"")
            .replace(
                "kind = \"open-loop\"",
                "kind = \"open-loop\"\noutput_max = 3.0\noutput_min = -3.0",
            ),
        &sim,
    );
    refused(&clipped, "the record is saturated");
    let ramp = dir.join("ramp.csv");
    std::fs::write(&ramp, "0.0\n5.0\n").unwrap();
    let monotonic = demo(
        &dir,
        "ramp",
        &format!(
            "name = \"ramp\"\nmode = \"lockstep\"\nrate_hz = 10000.0\nduration_s = 1.0\n\
             [limits]\noutput_min = -10.0\noutput_max = 10.0\n\
             [reference]\nkind = \"file\"\npath = {:?}\nrate_hz = 1.0\n\
             [controller]\nkind = \"open-loop\"\n",
            ramp.display().to_string()
        ),
        &sim,
    );
    refused(
        &monotonic,
        "identify: the record has no input reversals; a quasi-static loop needs at least one",
    );
    let exp = dir.join("chirp.toml");
    std::fs::write(
        &exp,
        "name = \"chirp\"\nmode = \"lockstep\"\nrate_hz = 50000.0\nduration_s = 1.0\n\
         [limits]\noutput_min = -1.0\noutput_max = 1.0\n\
         [reference]\nkind = \"chirp\"\namplitude = 0.2\nstart_frequency = 10.0\nend_frequency = 60000.0\nduration = 1.0\n\
         [controller]\nkind = \"open-loop\"\n",
    )
    .unwrap();
    let o = hil(&[
        "freqresp",
        exp.to_str().unwrap(),
        "--sim",
        &sim,
        "--out",
        dir.join("fr").to_str().unwrap(),
    ]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(
        t.contains("reference.end_frequency: 60000 Hz is beyond Nyquist (25000 Hz at 50 kHz)"),
        "{t}"
    );
    // `hil check` (and so `hil run`) refuses it too, before any daemon sees it.
    let o = hil(&["check", exp.to_str().unwrap()]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(t.contains("60000 Hz is beyond Nyquist"), "{t}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bouc_wen_identification_writes_a_bimorph_plant_the_simulator_takes() {
    let dir = scratch("identify-bouc-wen");
    let loop_text = std::fs::read_to_string(examples("bimorph-loop.toml")).unwrap();
    let run = demo(
        &dir,
        "bimorph-loop",
        &loop_text,
        &examples("bimorph-sim.toml"),
    );
    // Driven open loop by its reference (volts, the position in metres): no tracking
    // error is claimed, in the summary or the report.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["tracking"]["reference_is_drive"], true, "{summary}");
    assert!(summary["tracking"]["max_abs_error"].is_null(), "{summary}");
    let o = hil(&["report", run.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let md = std::fs::read_to_string(run.join("report/report.md")).unwrap();
    assert!(md.contains("– (open loop: r is the drive)"), "{md}");
    assert!(
        !md.contains("error.png") && !md.contains("error-zoom.png"),
        "{md}"
    );
    assert!(
        md.contains("control.png") && md.contains("hysteresis.png"),
        "{md}"
    );
    let out = dir.join("model");
    let o = hil(&[
        "identify",
        run.to_str().unwrap(),
        "--hysteresis",
        "bouc-wen",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let plant_text = std::fs::read_to_string(out.join("plant.toml")).unwrap();
    let table: toml::Table = toml::from_str(&plant_text).unwrap();
    let spec: hil_control::spec::PlantSpec = table["plant"].clone().try_into().unwrap();
    spec.build(1e-4).unwrap();
    let hil_control::spec::PlantSpec::Bimorph(b) = spec else {
        panic!("{plant_text}")
    };
    let p = BimorphParams::CHEN;
    for (name, got, want) in [
        ("d", b.d, p.d),
        ("alpha", b.alpha, p.alpha),
        ("beta", b.beta, p.beta),
    ] {
        eprintln!("{name}: identified {got:.5e}, true {want:.5e}");
        assert!((got / want - 1.0).abs() < 0.05, "{name}: {got} vs {want}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Children this test started, killed (by their own pid) when it ends, however it ends.
struct Rig(Vec<std::process::Child>);

impl Drop for Rig {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

#[test]
fn freqresp_on_a_rig_submits_the_experiment_and_reads_its_recording() {
    let dir = scratch("freqresp-rig");
    let rig = format!("freqresp-{}", std::process::id());
    let runs = dir.join("runs");
    let spawn = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_hil"))
            .args(args)
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap()
    };
    let sim = examples("identify-sim.toml");
    let mut children = Rig(vec![spawn(&["plant-sim", "--rig", &rig, "--config", &sim])]);
    children.0.push(spawn(&[
        "daemon",
        "--rig",
        &rig,
        "--output-dir",
        runs.to_str().unwrap(),
        "--no-rt",
        "--brief",
    ]));
    let exp = dir.join("sweep.toml");
    std::fs::write(
        &exp,
        "name = \"rig-sweep\"\nmode = \"lockstep\"\nrate_hz = 50000.0\nduration_s = 0.6\n\
         [limits]\noutput_min = -1.0\noutput_max = 1.0\n\
         [reference]\nkind = \"stepped-sine\"\namplitude = 0.25\nfrequencies = [200.0, 2000.0]\nperiods = 40\nsettle_periods = 10\n\
         [controller]\nkind = \"open-loop\"\n",
    )
    .unwrap();
    let out = dir.join("fr");
    // The daemon's control service may take a moment to come up: `hil` waits for it.
    let mut o = hil(&[
        "--rig",
        &rig,
        "freqresp",
        exp.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    for _ in 0..20 {
        if o.status.success() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(250));
        o = hil(&[
            "--rig",
            &rig,
            "freqresp",
            exp.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
    }
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("rig-sweep: 2 points"), "{t}");
    let csv = std::fs::read_to_string(out.join("freqresp.csv")).unwrap();
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    // w0 · G(j 2π 200 Hz), held-free: 5.88 (15.39 dB) and a 2.2° lag.
    let s = hil_control::plant::nano_op65_dynamics()
        .frequency_response(std::f64::consts::TAU * 200.0)
        .unwrap()
        * 5.88;
    assert!((rows[0][1] - 20.0 * s.norm().log10()).abs() < 0.5, "{csv}");
    assert!((rows[0][2] - s.arg().to_degrees()).abs() < 3.0, "{csv}");
    let _ = hil(&["--rig", &rig, "shutdown"]);
    drop(children);
    let _ = std::fs::remove_dir_all(&dir);
}
