//! Ground truth for the Bouc–Wen fit: Chen et al.'s bimorph simulated with sensor noise
//! and a 16-bit ADC, driven open loop by slow triangles.
use hil_control::bouc_wen::BimorphParams;
use hil_control::spec::{ControllerSpec, PlantSpec, ReferenceSpec};
use hil_identify::bouc_wen::fit_bouc_wen;

#[test]
fn bouc_wen_parameters_come_back_from_a_noisy_quasi_static_loop() {
    let rate = 10e3;
    let ts = 1.0 / rate;
    let plant: PlantSpec = toml::from_str(
        "kind = \"bimorph\"\nnoise_std = 1e-9\nadc_bits = 16\nadc_range = [-1e-4, 1e-4]\nseed = 8",
    )
    .unwrap();
    let mut plant = plant.build(ts).unwrap();
    let reference: ReferenceSpec = toml::from_str(
        "kind = \"triangles\"\namplitudes = [100.0, 80.0, 60.0, 40.0, 20.0]\nfrequency = 1.0",
    )
    .unwrap();
    let reference = reference.build_for(rate, 5.0).unwrap();
    let spec: ControllerSpec = toml::from_str("kind = \"open-loop\"").unwrap();
    let mut c = spec.build(ts).unwrap();
    let (mut u, mut y) = (Vec::new(), Vec::new());
    hil_control::sim::run(plant.as_mut(), c.as_mut(), &reference, ts, 50_000, |s| {
        u.push(s.u);
        y.push(s.y);
    })
    .unwrap();
    let fit = fit_bouc_wen(&u, &y, 1).unwrap();
    let p = BimorphParams::CHEN;
    let rel = |a: f64, b: f64| (a / b - 1.0).abs();
    eprintln!(
        "d {:.5e} ({:.2} %), alpha {:.4} ({:.2} %), beta {:.5} ({:.2} %), gamma {:.5} (true {}), rms {:.2e} m",
        fit.d,
        100.0 * rel(fit.d, p.d),
        fit.alpha,
        100.0 * rel(fit.alpha, p.alpha),
        fit.beta,
        100.0 * rel(fit.beta, p.beta),
        fit.gamma,
        p.gamma,
        fit.rms_residual
    );
    assert!(rel(fit.d, p.d) < 0.05);
    assert!(rel(fit.alpha, p.alpha) < 0.05);
    assert!(rel(fit.beta, p.beta) < 0.05);
    // γ is a twelfth of β here: only its size relative to β is asked for.
    assert!((fit.gamma - p.gamma).abs() < 0.1 * p.beta);
    // The mechanics lag the 1 Hz loop by about 0.3 ms: ~60 nm of the 140 µm span.
    assert!(fit.rms_residual < 2e-7);
}
