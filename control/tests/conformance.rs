//! Properties every controller and every plant must have, run against every
//! `ControllerSpec` and `PlantSpec` variant (a new variant fails to compile here until it
//! is listed): reset reproduces the trace, finite inputs give finite outputs, stepping
//! does not allocate; and the bumpless retunes that exist do not jump inside the loop.

use hil_control::h_infinity;
use hil_control::hysteresis::PiInverse;
use hil_control::plant::{nano_op65, nano_op65_hysteresis, NanoOp65Options};
use hil_control::reference::Reference;
use hil_control::rng::Rng;
use hil_control::sim::loop_step;
use hil_control::sim::run_trace;
use hil_control::spec::{ControllerSpec, PlantSpec};
use hil_control::{Controller, CycleInput, Plant};
use hil_test_support::alloc_counter::{count_in_this_thread, is_installed, CountingAllocator};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator::new();

const TS: f64 = 2e-5;

/// Exhaustive on purpose: adding a variant breaks this until `CONTROLLERS` covers it.
fn controller_variant(s: &ControllerSpec) -> usize {
    match s {
        ControllerSpec::PiFf(_) => 0,
        ControllerSpec::Linear(_) => 1,
        ControllerSpec::HInfinity(_) => 2,
        ControllerSpec::Pid(_) => 3,
        ControllerSpec::Smc(_) => 4,
        ControllerSpec::ChenAdd(_) => 5,
        ControllerSpec::OpenLoop(_) => 6,
        // Hwang's controllers exist only at T_c = 0.8 ms: covered by HWANG_CONTROLLERS.
        ControllerSpec::HwangForward(_) | ControllerSpec::Ivsc(_) => HWANG,
    }
}
const CONTROLLER_VARIANTS: usize = 7;
/// Marks variants tested in the Hwang block below, at their own sample period.
const HWANG: usize = usize::MAX;

fn plant_variant(s: &PlantSpec) -> usize {
    match s {
        PlantSpec::NanoOp65(_) => 0,
        PlantSpec::LinearTf(_) => 1,
        PlantSpec::Bimorph(_) => 2,
        PlantSpec::P246(_) => HWANG,
    }
}
const PLANT_VARIANTS: usize = 3;

/// Each kind, with and without inverse and limits.
const CONTROLLERS: &[&str] = &[
    "kind = \"pi-ff\"\nkp = 3.0\nki = 50.0\ninverse = \"nano-op65\"",
    "kind = \"pi-ff\"\nkp = 3.0\nki = 50.0\noutput_min = -8.0\noutput_max = 8.0\nslew_limit = 2e4",
    "kind = \"linear\"\nnum = [3.0, 50.0]\nden = [1.0, 0.0]\nfeedforward_gain = 1.0\ninverse = \"nano-op65\"",
    "kind = \"linear\"\na = [[0.0, 1.0], [-4.1e4, -376.0]]\nb = [0.0, 1.0]\nc = [1.62e6, 2700.0]\ndiscretisation = \"zoh\"",
    "kind = \"linear\"\ndomain = \"discrete\"\nsample_period = 2e-5\nnum = [0.5, -0.2]\nden = [1.0, -0.9]\noutput_max = 5.0",
    "kind = \"h-infinity\"",
    "kind = \"h-infinity\"\ninverse = \"none\"\nprewarp_frequency = 250.0\noutput_min = -8.0\noutput_max = 8.0",
    "kind = \"pid\"",
    "kind = \"pid\"\nkp = 0.2\nti = 0.002\ntd = 1e-5\nn = 10.0\nb = 1.0\ninverse = \"nano-op65\"",
    "kind = \"pid\"\nkp = 0.2\nti = 0.002\ntd = 0.0\noutput_min = -8.0\noutput_max = 8.0",
    "kind = \"smc\"",
    "kind = \"smc\"\nk0 = 0.05\nk1 = 7.0\nvelocity = \"plant\"\noutput_min = -8.0\noutput_max = 8.0\nslew_limit = 1e6",
    "kind = \"smc\"\nequivalent_control = false\ninverse = \"none\"",
    "kind = \"chen-add\"\noutput_min = -112.5\noutput_max = 112.5",
    "kind = \"chen-add\"\ndiscretisation = \"zoh\"",
    "kind = \"open-loop\"\ninverse = \"nano-op65\"\noutput_min = -8.0\noutput_max = 8.0",
];

const PLANTS: &[&str] = &[
    "kind = \"nano-op65\"\nweight_perturbation = 0.15\nnoise_std = 0.005\nadc_bits = 18\nadc_range = [-40.0, 40.0]\nseed = 11",
    "kind = \"linear-tf\"\nnum = [1.717e8]\nden = [1.0, 5.743e3, 1.717e8]\nnoise_std = 0.001\nseed = 2",
    "kind = \"bimorph\"\nnoise_std = 1e-9\nadc_bits = 16\nadc_range = [-1e-4, 1e-4]\nseed = 3",
];

fn controller_specs() -> Vec<ControllerSpec> {
    let specs: Vec<ControllerSpec> = CONTROLLERS
        .iter()
        .map(|s| toml::from_str(s).expect(s))
        .collect();
    for v in 0..CONTROLLER_VARIANTS {
        assert!(
            specs.iter().any(|s| controller_variant(s) == v),
            "controller variant {v} untested"
        );
    }
    specs
}

fn plant_specs() -> Vec<PlantSpec> {
    let specs: Vec<PlantSpec> = PLANTS.iter().map(|s| toml::from_str(s).expect(s)).collect();
    for v in 0..PLANT_VARIANTS {
        assert!(
            specs.iter().any(|s| plant_variant(s) == v),
            "plant variant {v} untested"
        );
    }
    specs
}

fn nano() -> Box<dyn Plant> {
    toml::from_str::<PlantSpec>(PLANTS[0])
        .unwrap()
        .build(TS)
        .unwrap()
}

#[test]
fn every_controller_reset_reproduces_the_trace() {
    let r = Reference::sine(25.0, 20.0, 0.0, 0.0).unwrap();
    for (spec, text) in controller_specs().iter().zip(CONTROLLERS) {
        let mut c = spec.build(TS).expect(text);
        let mut p = nano();
        let a = run_trace(p.as_mut(), c.as_mut(), &r, TS, 10_000).unwrap();
        p.reset();
        c.reset();
        let b = run_trace(p.as_mut(), c.as_mut(), &r, TS, 10_000).unwrap();
        assert_eq!(a, b, "{text}");
    }
}

#[test]
fn every_controller_gives_finite_outputs_on_finite_inputs() {
    for (spec, text) in controller_specs().iter().zip(CONTROLLERS) {
        let mut c = spec.build(TS).expect(text);
        let mut rng = Rng::new(5);
        for k in 0..20_000 {
            let u = c.step(&CycleInput {
                t: k as f64 * TS,
                r: 1e3 * rng.gaussian(),
                r_dot: 1e3 * rng.gaussian(),
                r_ddot: 0.0,
                y: 1e3 * rng.gaussian(),
            });
            assert!(u.is_finite(), "{text}: step {k} gave {u}");
            c.applied(u.clamp(-100.0, 100.0));
        }
    }
}

#[test]
fn every_controller_and_plant_steps_without_allocating() {
    assert!(is_installed());
    let mut ctrls: Vec<Box<dyn Controller>> = controller_specs()
        .iter()
        .map(|s| s.build(TS).unwrap())
        .collect();
    let mut plants: Vec<Box<dyn Plant>> =
        plant_specs().iter().map(|s| s.build(TS).unwrap()).collect();
    let r = Reference::sine(10.0, 50.0, 0.0, 0.0).unwrap();
    let steps = 20_000;
    let (sink, counts) = count_in_this_thread(|| {
        let mut sink = 0.0;
        for k in 0..steps {
            let t = k as f64 * TS;
            let rs = r.eval(t);
            for (i, c) in ctrls.iter_mut().enumerate() {
                let p = &mut plants[i % PLANTS.len()];
                let (_, u) = loop_step(&mut **p, &mut *c, &rs, t);
                c.applied(u);
                sink += p.true_output() + u;
            }
        }
        sink
    });
    assert!(sink.is_finite());
    assert!(
        counts.is_zero(),
        "{counts:?} in {steps} cycles of {} controllers",
        ctrls.len()
    );
}

#[test]
fn every_plant_reset_reproduces_and_stays_finite() {
    for (spec, text) in plant_specs().iter().zip(PLANTS) {
        let mut p = spec.build(TS).expect(text);
        let mut rng = Rng::new(8);
        let inputs: Vec<f64> = (0..5_000).map(|_| 50.0 * rng.gaussian()).collect();
        let run = |p: &mut Box<dyn Plant>| -> Vec<(f64, f64)> {
            inputs
                .iter()
                .map(|&u| {
                    let y = p.measure();
                    p.step(u);
                    (y, p.true_output())
                })
                .collect()
        };
        let a = run(&mut p);
        p.reset();
        let b = run(&mut p);
        assert_eq!(a, b, "{text}");
        assert!(
            a.iter().all(|(y, t)| y.is_finite() && t.is_finite()),
            "{text}"
        );
    }
}

#[test]
fn h_infinity_feedforward_change_in_the_loop_is_bumpless() {
    let mut plant = nano_op65(
        &NanoOp65Options {
            weight_perturbation: 0.15,
            ..Default::default()
        },
        TS,
    )
    .unwrap();
    let inv = PiInverse::new(&nano_op65_hysteresis(Default::default()));
    let mut c = h_infinity::controller(TS, Some(inv)).unwrap();
    let r = Reference::sine(25.0, 10.0, 0.0, 0.0).unwrap();
    let mut u_d = Vec::new();
    let step =
        |plant: &mut dyn Plant, c: &mut hil_control::tf_controller::LinearController, k: usize| {
            let rs = r.eval(k as f64 * TS);
            let y = plant.measure();
            let u = c.step(&CycleInput {
                t: k as f64 * TS,
                r: rs.r,
                y,
                ..Default::default()
            });
            plant.step(u);
            c.last_u_d()
        };
    // Switch at the sine's peak (k·T = 25 ms), where |Δg·r| is largest.
    for k in 0..1250 {
        u_d.push(step(&mut plant, &mut c, k));
    }
    let typical = u_d[u_d.len() - 200..]
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max);
    let before = *u_d.last().unwrap();
    c.retune(c.params().with_feedforward_gain(0.5).unwrap())
        .unwrap();
    let after = step(&mut plant, &mut c, 1250);
    let jump = (after - before).abs();
    // A plain switch would jump by |Δg·r| = 0.5 · 25 = 12.5.
    assert!(
        jump < 1.5 * typical + 1e-9,
        "jump {jump}, typical {typical}"
    );
    assert!(typical < 0.1, "{typical}");
}

// Hwang, Jan & Chen: controllers and plant identified at T_c = 0.8 ms only.

use hil_control::hwang::dvsc::DvscParams;
use hil_control::hwang::forward::ForwardParams;
use hil_control::hwang::ivsc::Ivsc;
use hil_control::hwang::model::{ModelParams, TC};
use hil_control::hwang::plant::{p246, P246Options};

const HWANG_CONTROLLERS: &[&str] = &[
    "kind = \"hwang-forward\"",
    "kind = \"hwang-forward\"\nn_rho = 100\noutput_min = -60.0\noutput_max = 60.0\nslew_limit = 1e5",
    "kind = \"ivsc\"",
    "kind = \"ivsc\"\nsurface = [-0.3, 0.1, 0.02]\nbeta = 0.1\nk_max = 0.01\nlambda = 0.5\nn_rho = 5\noutput_min = -60.0\noutput_max = 60.0",
];

const HWANG_PLANTS: &[&str] = &[
    "kind = \"p246\"",
    "kind = \"p246\"\ngain = 1.1\noffset = 2.0\nnoise_std = 0.005\nadc_bits = 14\nadc_range = [-57.344, 57.344]\nseed = 5",
];

fn hwang_controller_specs() -> Vec<ControllerSpec> {
    let specs: Vec<ControllerSpec> = HWANG_CONTROLLERS
        .iter()
        .map(|s| toml::from_str(s).expect(s))
        .collect();
    assert!(specs
        .iter()
        .any(|s| matches!(s, ControllerSpec::HwangForward(_))));
    assert!(specs.iter().any(|s| matches!(s, ControllerSpec::Ivsc(_))));
    assert!(specs.iter().all(|s| controller_variant(s) == HWANG));
    specs
}

fn hwang_plants() -> Vec<Box<dyn Plant>> {
    HWANG_PLANTS
        .iter()
        .map(|s| {
            let spec: PlantSpec = toml::from_str(s).expect(s);
            assert_eq!(plant_variant(&spec), HWANG);
            spec.build(TC).expect(s)
        })
        .collect()
}

#[test]
fn hwang_controllers_reset_reproduces_the_trace() {
    // 6 µm: inside the range of the printed model's falling branch; 36 µm: outside it.
    for amplitude in [6.0, 36.0] {
        let r = Reference::sine(amplitude, 25.0, 0.0, 0.0).unwrap();
        for (spec, text) in hwang_controller_specs().iter().zip(HWANG_CONTROLLERS) {
            let mut c = spec.build(TC).expect(text);
            let mut p = hwang_plants().remove(1);
            let a = run_trace(p.as_mut(), c.as_mut(), &r, TC, 2_000).unwrap();
            p.reset();
            c.reset();
            let b = run_trace(p.as_mut(), c.as_mut(), &r, TC, 2_000).unwrap();
            assert_eq!(a, b, "{text}");
            assert!(
                a.iter().all(|s| s.u.is_finite() && s.y.is_finite()),
                "{text}"
            );
        }
    }
}

#[test]
fn hwang_controllers_give_finite_outputs_on_finite_inputs() {
    for (spec, text) in hwang_controller_specs().iter().zip(HWANG_CONTROLLERS) {
        let mut c = spec.build(TC).expect(text);
        let mut rng = Rng::new(5);
        for k in 0..20_000 {
            let u = c.step(&CycleInput {
                t: k as f64 * TC,
                r: 1e3 * rng.gaussian(),
                r_dot: 1e3 * rng.gaussian(),
                r_ddot: 1e3 * rng.gaussian(),
                y: 1e3 * rng.gaussian(),
            });
            assert!(u.is_finite(), "{text}: step {k} gave {u}");
            c.applied(u.clamp(-100.0, 100.0));
        }
    }
}

#[test]
fn hwang_controllers_and_plant_step_without_allocating() {
    assert!(is_installed());
    let mut ctrls: Vec<Box<dyn Controller>> = hwang_controller_specs()
        .iter()
        .map(|s| s.build(TC).unwrap())
        .collect();
    let mut plants: Vec<Box<dyn Plant>> = (0..ctrls.len())
        .flat_map(|_| hwang_plants().into_iter().take(1))
        .collect();
    let r = Reference::sine(36.0, 25.0, 0.0, 0.0).unwrap();
    let steps = 20_000;
    let (sink, counts) = count_in_this_thread(|| {
        let mut sink = 0.0;
        for k in 0..steps {
            let t = k as f64 * TC;
            let rs = r.eval(t);
            for (c, p) in ctrls.iter_mut().zip(plants.iter_mut()) {
                let (_, u) = loop_step(&mut **p, &mut *c, &rs, t);
                c.applied(u);
                sink += p.true_output() + u;
            }
        }
        sink
    });
    assert!(sink.is_finite());
    assert!(counts.is_zero(), "{counts:?} in {steps} cycles");
}

#[test]
fn hwang_plant_reset_reproduces_and_stays_finite() {
    for (mut p, text) in hwang_plants().into_iter().zip(HWANG_PLANTS) {
        let mut rng = Rng::new(8);
        let inputs: Vec<f64> = (0..5_000).map(|_| 50.0 * rng.gaussian()).collect();
        let run = |p: &mut Box<dyn Plant>| -> Vec<(f64, f64)> {
            inputs
                .iter()
                .map(|&u| {
                    let y = p.measure();
                    p.step(u);
                    (y, p.true_output())
                })
                .collect()
        };
        let a = run(&mut p);
        p.reset();
        let b = run(&mut p);
        assert_eq!(a, b, "{text}");
        assert!(
            a.iter().all(|(y, t)| y.is_finite() && t.is_finite()),
            "{text}"
        );
    }
}

#[test]
fn ivsc_retune_in_the_loop_is_bumpless() {
    // 4 µm: well inside the falling branch's range (at 6 µm the printed model already
    // throws the loop off at the peaks). Switch β, k_max, λ and n_ρ on the rising flank.
    let mut plant = p246(&P246Options::default(), TC).unwrap();
    let mut c = Ivsc::new(
        ModelParams::appendix_b(),
        ForwardParams::new(20).unwrap(),
        DvscParams::section_v(),
        TC,
    )
    .unwrap();
    let r = Reference::sine(4.0, 10.0, 0.0, 0.0).unwrap();
    let step = |plant: &mut dyn Plant, c: &mut Ivsc, k: usize| {
        let rs = r.eval(k as f64 * TC);
        let (_, u) = loop_step(&mut *plant, &mut *c, &rs, k as f64 * TC);
        u
    };
    let switch = 1250 + 10; // 1 s (an upward zero crossing) plus 8 ms
    let us: Vec<f64> = (0..switch).map(|k| step(&mut plant, &mut c, k)).collect();
    let typical = us[us.len() - 20..]
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max);
    c.retune(
        ForwardParams::new(60).unwrap(),
        DvscParams::new(&[-0.4, 0.04], 0.05, 0.002, 0.2).unwrap(),
    );
    let after = step(&mut plant, &mut c, switch);
    let jump = (after - us[switch - 1]).abs();
    assert!(
        jump < 1.5 * typical + 1e-9,
        "jump {jump}, typical {typical}"
    );
    // A rebuilt controller (state lost) would restart from u = 0.
    assert!(
        us[switch - 1].abs() > 5.0 * typical,
        "{} {typical}",
        us[switch - 1]
    );
}

#[test]
fn smc_retune_in_the_loop_is_bumpless() {
    use hil_control::smc::{Smc, SmcParams, VelocitySource};
    let ts = 5e-6;
    let mut plant = nano_op65(
        &NanoOp65Options {
            weight_perturbation: 0.15,
            ..Default::default()
        },
        ts,
    )
    .unwrap();
    let inv = PiInverse::new(&nano_op65_hysteresis(Default::default()));
    let mut c = Smc::new(SmcParams::edardar_4_5(), ts, Some(inv)).unwrap();
    let r = Reference::sine(25.0, 20.0, 0.0, 0.0).unwrap();
    let mut u_d = Vec::new();
    let mut s = Vec::new();
    let step = |plant: &mut dyn Plant, c: &mut Smc, k: usize| {
        let rs = r.eval(k as f64 * ts);
        loop_step(&mut *plant, &mut *c, &rs, k as f64 * ts);
        (c.last_u_d(), c.sliding_variable())
    };
    let switch = 20_000;
    for k in 0..switch {
        let (a, b) = step(&mut plant, &mut c, k);
        u_d.push(a);
        s.push(b);
    }
    let typical = u_d[u_d.len() - 200..]
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max);
    // Halve σ0 and double σ1: a plain switch would move s by Δσ1 e1 + Δσ0 e0.
    let (s0, s1, mu) = c.params().surface();
    let (k0, k1) = c.params().bound();
    let p = SmcParams::new(
        hil_control::plant::NANO_OP65_A0,
        hil_control::plant::NANO_OP65_A1,
        0.5 * s0,
        2.0 * s1,
        mu,
        k0,
        k1,
        0.0,
        true,
        VelocitySource::Observer,
        1.0,
    )
    .unwrap();
    c.retune(p);
    let (after, s_after) = step(&mut plant, &mut c, switch);
    let jump = (after - u_d[switch - 1]).abs();
    let s_typical = s[s.len() - 200..]
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max);
    // With twice σ1 the next increment of s is itself up to ~2x the old typical one; a
    // plain switch would jump by Δσ1 e1 + Δσ0 e0, hundreds of times that, and leave the
    // boundary layer |s| <= μ.
    assert!(
        (s_after - s[switch - 1]).abs() < 5.0 * s_typical + 1e-9,
        "s jumped {} (typical {s_typical})",
        s_after - s[switch - 1]
    );
    assert!(s_after.abs() < mu, "{s_after}");
    // u_eq itself changes with σ by (Δσ1 e2 + Δσ0 e1)/a0 (eq. 4.7): e2 is the velocity
    // error, a few hundred µm/s here, so ~0.2 µm (< 1 % of the 25 µm amplitude) remains.
    assert!(jump < 0.02 * 25.0, "u_d jump {jump}, typical {typical}");
}
