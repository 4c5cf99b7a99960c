//! Closed-loop properties: reset reproduces a run, bumpless retune inside the loop, finite
//! outputs on finite inputs.

use hil_control::hysteresis::PiInverse;
use hil_control::metrics::evaluate;
use hil_control::pi_ff::{Integrator, PiFf, PiFfParams};
use hil_control::plant::{nano_op65, nano_op65_hysteresis, NanoOp65Options};
use hil_control::reference::Reference;
use hil_control::rng::Rng;
use hil_control::sim::loop_step;
use hil_control::sim::{run, run_trace};
use hil_control::spec::{ControllerSpec, PlantSpec};
use hil_control::{Controller, CycleInput, Plant};

const TS: f64 = 2e-5;

fn loop_parts() -> (Box<dyn Plant>, Box<dyn Controller>) {
    let plant: PlantSpec = toml::from_str(
        "kind = \"nano-op65\"\nweight_perturbation = 0.15\nnoise_std = 0.005\nadc_bits = 18\nadc_range = [-40.0, 40.0]\nseed = 11",
    )
    .unwrap();
    let ctrl: ControllerSpec = toml::from_str(
        "kind = \"pi-ff\"\nkp = 3.0\nki = 50.0\ninverse = \"nano-op65\"\noutput_min = -8.0\noutput_max = 8.0\nslew_limit = 2e4",
    )
    .unwrap();
    (plant.build(TS).unwrap(), ctrl.build(TS).unwrap())
}

#[test]
fn reset_then_rerun_gives_the_identical_trace() {
    let (mut p, mut c) = loop_parts();
    let r = Reference::sine(25.0, 20.0, 0.0, 0.0).unwrap();
    let a = run_trace(p.as_mut(), c.as_mut(), &r, TS, 20_000).unwrap();
    p.reset();
    c.reset();
    let b = run_trace(p.as_mut(), c.as_mut(), &r, TS, 20_000).unwrap();
    assert_eq!(a, b);
    let m = evaluate(&a, 10_000);
    assert!(m.max_abs_error < 1.0, "{m:?}");
}

#[test]
fn retune_in_the_loop_is_bumpless() {
    let conv = Default::default();
    let mut plant = nano_op65(
        &NanoOp65Options {
            weight_perturbation: 0.15,
            ..Default::default()
        },
        TS,
    )
    .unwrap();
    let inv = PiInverse::new(&nano_op65_hysteresis(conv));
    let p0 = PiFfParams::new(3.0, 50.0, 1.0, Integrator::Trapezoidal).unwrap();
    let mut c = PiFf::new(p0, TS, Some(inv)).unwrap();
    let r = Reference::sine(25.0, 10.0, 0.0, 0.0).unwrap();
    let mut last_ud = Vec::new();
    let step = |plant: &mut dyn Plant, c: &mut PiFf, k: usize| {
        let t = k as f64 * TS;
        let rs = r.eval(t);
        loop_step(plant, c, &rs, t);
        c.last_u_d()
    };
    for k in 0..31_250 {
        last_ud.push(step(&mut plant, &mut c, k));
    }
    // Largest sample-to-sample change of u_d in steady tracking, for scale.
    let typical = last_ud[last_ud.len() - 5_000..]
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max);
    c.retune(PiFfParams::new(1.0, 400.0, 0.9, Integrator::Trapezoidal).unwrap());
    let after = step(&mut plant, &mut c, 31_250);
    let jump = (after - last_ud[last_ud.len() - 1]).abs();
    assert!(jump < 1.5 * typical, "jump {jump} vs typical {typical}");
    // At the peak of the sine, a plain switch would have jumped by at least |Δg·r| = 2.5 µm.
    let rs = r.eval(31_250.0 * TS);
    assert!(
        0.1 * rs.r.abs() > 50.0 * typical,
        "switch at a peak: r = {}, typical {typical}",
        rs.r
    );
}

#[test]
fn outputs_stay_finite_on_finite_inputs() {
    let (_, mut c) = loop_parts();
    let mut plant_box = loop_parts().0;
    let mut rng = Rng::new(5);
    for k in 0..50_000 {
        let y = 1e3 * rng.gaussian();
        let u = c.step(&CycleInput {
            t: k as f64 * TS,
            r: 1e3 * rng.gaussian(),
            r_dot: 0.0,
            r_ddot: 0.0,
            y,
        });
        assert!(u.is_finite() && (-8.0..=8.0).contains(&u), "{u}");
        plant_box.step(u);
        assert!(plant_box.measure().is_finite());
    }
    // Extreme but finite references through the unlimited controller and the plant.
    let ctrl: ControllerSpec =
        toml::from_str("kind = \"pi-ff\"\nkp = 3.0\nki = 50.0\ninverse = \"nano-op65\"").unwrap();
    let mut c = ctrl.build(TS).unwrap();
    let mut p = loop_parts().0;
    let r = Reference::sine(1e6, 100.0, 0.0, 0.0).unwrap();
    let mut all_finite = true;
    run(p.as_mut(), c.as_mut(), &r, TS, 10_000, |s| {
        all_finite &= s.u.is_finite() && s.y.is_finite()
    })
    .unwrap();
    assert!(all_finite);
}

#[test]
fn mismatched_sample_period_is_rejected() {
    let (mut p, mut c) = loop_parts();
    let r = Reference::constant(1.0).unwrap();
    let err = run(p.as_mut(), c.as_mut(), &r, 1e-4, 10, |_| {}).unwrap_err();
    assert_eq!(err.field, "plant.sample_period");
}
