//! Ground truth: identification runs against the simulated Nano-OP65 with sensor noise
//! and a 16-bit ADC, in the daemon's cycle order (`hil_control::sim`), compared with the
//! simulator's own weights and dynamics.
use std::f64::consts::TAU;

use hil_control::hysteresis::nano_op65::{THRESHOLDS, WEIGHTS};
use hil_control::hysteresis::ThresholdConvention;
use hil_control::plant::{
    nano_op65, nano_op65_dynamics, Adc, NanoOp65Options, NANO_OP65_A0, NANO_OP65_A1,
};
use hil_control::reference::Reference;
use hil_control::spec::{ControllerSpec, ReferenceSpec};
use hil_identify::frf::{
    remove_zero_order_hold, resonance, stepped_sine, unwrapped_phase_deg, welch, FrfPoint,
    SineWindow,
};
use hil_identify::pi::{fit_pi, PiFitOptions, Thresholds};
use hil_identify::tf::fit_tf;
use hil_identify::IdentifyError;

/// 5 nm of sensor noise and a 16-bit ADC over ±60 µm (1.8 nm per code).
fn stage(rate: f64) -> hil_control::plant::HysteresisPlant {
    nano_op65(
        &NanoOp65Options {
            noise_std: 0.005,
            adc: Some(Adc::new(16, -60.0, 60.0).unwrap()),
            seed: 42,
            ..Default::default()
        },
        1.0 / rate,
    )
    .unwrap()
}

/// Runs `reference` open loop (through `controller`, default plain open loop) for
/// `seconds` and returns (u, y) per sample.
fn record(
    reference: &Reference,
    rate: f64,
    seconds: f64,
    controller: &str,
) -> (Vec<f64>, Vec<f64>) {
    let mut plant = stage(rate);
    let spec: ControllerSpec = toml::from_str(controller).unwrap();
    let mut c = spec.build(1.0 / rate).unwrap();
    let n = (seconds * rate).round() as usize;
    let (mut u, mut y) = (Vec::with_capacity(n), Vec::with_capacity(n));
    hil_control::sim::run(&mut plant, c.as_mut(), reference, 1.0 / rate, n, |s| {
        u.push(s.u);
        y.push(s.y);
    })
    .unwrap();
    (u, y)
}

const OPEN: &str = "kind = \"open-loop\"";

fn triangles() -> Reference {
    let spec: ReferenceSpec = toml::from_str(
        "kind = \"triangles\"\namplitudes = [5.0, 4.0, 3.0, 2.0, 1.0]\nfrequency = 1.0",
    )
    .unwrap();
    spec.build_for(10e3, 5.0).unwrap()
}

#[test]
fn play_weights_are_within_5_percent_of_the_simulators() {
    let (u, y) = record(&triangles(), 10e3, 5.0, OPEN);
    let fit = fit_pi(
        &u,
        &y,
        &PiFitOptions {
            thresholds: Thresholds::Given(THRESHOLDS.to_vec()),
            convention: ThresholdConvention::FullWidth,
            ..Default::default()
        },
    )
    .unwrap();
    for (i, (got, want)) in fit.weights.iter().zip(WEIGHTS).enumerate() {
        let err = (got / want - 1.0).abs();
        eprintln!(
            "w{i}: identified {got:.4}, true {want}, error {:.3} %",
            100.0 * err
        );
        assert!(err < 0.05, "w{i}: {got} vs {want}");
    }
    assert!(
        fit.rms_residual < 0.02,
        "rms residual {} µm",
        fit.rms_residual
    );
    // Thresholds spread over the swing, not knowing the true ones: ten plays fit the
    // 87 µm loop within a fraction of a percent.
    let spread = fit_pi(
        &u,
        &y,
        &PiFitOptions {
            thresholds: Thresholds::Spread(10),
            ..Default::default()
        },
    )
    .unwrap();
    eprintln!(
        "10 spread plays: rms residual {:.4} µm",
        spread.rms_residual
    );
    assert!(spread.rms_residual < 0.15, "{}", spread.rms_residual);
}

fn small_signal_sweep(rate: f64) -> (Vec<FrfPoint>, Vec<f64>) {
    // 0.25 V stays inside the narrowest non-zero play (0.315 V half-width): from rest
    // the stage is exactly w0 · G(s) here.
    let spec: ReferenceSpec = toml::from_str(
        "kind = \"stepped-sine\"\namplitude = 0.25\nstart_frequency = 20.0\nend_frequency = 3000.0\nsteps = 25\nperiods = 20\nsettle_periods = 10",
    )
    .unwrap();
    let r = spec.build_for(rate, 1.0).unwrap();
    let hil_control::reference::Waveform::Excitation(
        hil_control::excitation::Excitation::SteppedSine { segments, .. },
    ) = r.waveform()
    else {
        panic!()
    };
    let end = segments.last().unwrap().end;
    let (u, y) = record(&r, rate, end, OPEN);
    let windows: Vec<SineWindow> = segments
        .iter()
        .map(|s| SineWindow {
            frequency: s.frequency,
            from: (s.measure_from * rate).ceil() as usize,
            to: ((s.end * rate).floor() as usize).min(u.len()),
        })
        .collect();
    let freqs = windows.iter().map(|w| w.frequency).collect();
    (stepped_sine(&u, &y, rate, &windows).unwrap(), freqs)
}

#[test]
fn frequency_response_matches_the_analytic_one_to_2_khz() {
    let rate = 50e3;
    let (pts, _) = small_signal_sweep(rate);
    let w0 = WEIGHTS[0];
    let sampled = nano_op65_dynamics().zoh(1.0 / rate).unwrap();
    let continuous = remove_zero_order_hold(&pts, rate);
    let (mut worst_db, mut worst_deg) = (0.0f64, 0.0f64);
    let upto = pts.iter().filter(|p| p.frequency <= 2000.0 + 1e-9).count();
    assert!(upto >= 20);
    for (p, q) in pts.iter().zip(&continuous).take(upto) {
        let w = TAU * p.frequency;
        // As measured, against the sampled stage; held-free, against G(s) itself.
        let exact_d = sampled.frequency_response(w).unwrap() * w0;
        let exact_c = nano_op65_dynamics().frequency_response(w).unwrap() * w0;
        for (h, want) in [(p.h, exact_d), (q.h, exact_c)] {
            let r = h / want;
            let db = 20.0 * r.norm().log10();
            let deg = r.arg().to_degrees();
            worst_db = worst_db.max(db.abs());
            worst_deg = worst_deg.max(deg.abs());
            assert!(
                db.abs() < 0.5 && deg.abs() < 3.0,
                "{} Hz: {db} dB, {deg}°",
                p.frequency
            );
        }
    }
    eprintln!("worst: {worst_db:.4} dB, {worst_deg:.4}° up to 2 kHz");
    let phases = unwrapped_phase_deg(&continuous);
    assert!(*phases.last().unwrap() < -60.0, "{phases:?}");
    let (fr, _) = resonance(&continuous).expect("the Nano-OP65 peaks near 2 kHz");
    let wn = NANO_OP65_A0.sqrt();
    let zeta = NANO_OP65_A1 / (2.0 * wn);
    let want = wn * (1.0 - 2.0 * zeta * zeta).sqrt() / TAU;
    eprintln!("resonance {fr:.1} Hz, analytic {want:.1} Hz");
    assert!((fr / want - 1.0).abs() < 0.02, "{fr} vs {want}");
}

#[test]
fn a1_and_a0_are_within_5_percent_from_a_stepped_sine_and_from_prbs() {
    let rate = 50e3;
    let (pts, _) = small_signal_sweep(rate);
    let fit = fit_tf(&remove_zero_order_hold(&pts, rate), 2, 0).unwrap();
    let (a1, a0) = (fit.den[1], fit.den[2]);
    eprintln!(
        "stepped sine: a1 = {a1:.1} ({:.3} %), a0 = {a0:.4e} ({:.3} %), gain {:.4}",
        100.0 * (a1 / NANO_OP65_A1 - 1.0),
        100.0 * (a0 / NANO_OP65_A0 - 1.0),
        fit.dc_gain()
    );
    assert!((a1 / NANO_OP65_A1 - 1.0).abs() < 0.05);
    assert!((a0 / NANO_OP65_A0 - 1.0).abs() < 0.05);
    assert!((fit.dc_gain() / WEIGHTS[0] - 1.0).abs() < 0.05);

    let prbs: ReferenceSpec =
        toml::from_str("kind = \"prbs\"\namplitude = 0.25\nclock_frequency = 25000.0\norder = 12")
            .unwrap();
    let (u, y) = record(&prbs.build_for(rate, 4.0).unwrap(), rate, 4.0, OPEN);
    let pts = welch(&u, &y, rate, 4096).unwrap();
    let usable: Vec<FrfPoint> = remove_zero_order_hold(&pts, rate)
        .into_iter()
        .filter(|p| p.frequency <= 4000.0 && p.coherence > 0.9)
        .collect();
    let fit = fit_tf(&usable, 2, 0).unwrap();
    let (a1, a0) = (fit.den[1], fit.den[2]);
    eprintln!(
        "PRBS: a1 = {a1:.1} ({:.3} %), a0 = {a0:.4e} ({:.3} %), {} points",
        100.0 * (a1 / NANO_OP65_A1 - 1.0),
        100.0 * (a0 / NANO_OP65_A0 - 1.0),
        usable.len()
    );
    assert!((a1 / NANO_OP65_A1 - 1.0).abs() < 0.05);
    assert!((a0 / NANO_OP65_A0 - 1.0).abs() < 0.05);
}

#[test]
fn bad_records_are_refused_saying_what_is_missing() {
    let opts = PiFitOptions::default();
    // Too short: a tenth of a second of the loop.
    let (u, y) = record(&triangles(), 10e3, 0.01, OPEN);
    let e = fit_pi(&u, &y, &opts).unwrap_err();
    assert!(matches!(e, IdentifyError::TooShort { .. }), "{e}");
    assert!(e.to_string().contains("needs at least"), "{e}");
    // Saturated: the open loop's output limit clips the 5 V triangle at 3 V.
    let (u, y) = record(
        &triangles(),
        10e3,
        5.0,
        "kind = \"open-loop\"\noutput_max = 3.0\noutput_min = -3.0",
    );
    let e = fit_pi(&u, &y, &opts).unwrap_err();
    assert!(matches!(e, IdentifyError::SaturatedInput { .. }), "{e}");
    assert!(e.to_string().contains("saturated"), "{e}");
    // No reversals: a ramp up.
    let ramp = Reference::excitation(
        hil_control::excitation::Excitation::samples(vec![0.0, 5.0], 1.0).unwrap(),
        0.0,
    )
    .unwrap();
    let (u, y) = record(&ramp, 10e3, 1.0, OPEN);
    let e = fit_pi(&u, &y, &opts).unwrap_err();
    assert_eq!(
        e.to_string(),
        "identify: the record has no input reversals; a quasi-static loop needs at least one"
    );
    // A chirp beyond Nyquist never runs.
    let chirp: ReferenceSpec = toml::from_str(
        "kind = \"chirp\"\namplitude = 0.2\nstart_frequency = 10.0\nend_frequency = 60000.0\nduration = 1.0",
    )
    .unwrap();
    assert_eq!(
        chirp.build_for(50e3, 1.0).unwrap_err().to_string(),
        "reference.end_frequency: 60000 Hz is beyond Nyquist (25000 Hz at 50 kHz)"
    );
    // An input with no energy at a stepped-sine frequency.
    let z = vec![0.0; 1000];
    let e = stepped_sine(
        &z,
        &z,
        1000.0,
        &[SineWindow {
            frequency: 10.0,
            from: 0,
            to: 1000,
        }],
    )
    .unwrap_err();
    assert!(e.to_string().contains("no energy at 10 Hz"), "{e}");
}
