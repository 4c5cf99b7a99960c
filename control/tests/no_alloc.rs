//! Every real-time `step` and `Reference::eval` must not allocate, checked with the
//! project's counting allocator over 100 000+ cycles (counted per thread, so the test
//! harness's other threads do not interfere).

use hil_control::sim::loop_step;
use hil_control::spec::{ControllerSpec, PlantSpec, ReferenceSpec};
use hil_control::{Controller, Plant};
use hil_test_support::alloc_counter::{count_in_this_thread, is_installed, CountingAllocator};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator::new();

const STEPS: usize = 120_000;
const TS: f64 = 2e-5;

fn references() -> Vec<ReferenceSpec> {
    [
        "kind = \"sine\"\namplitude = 25.0\nfrequency = 50.0",
        "kind = \"sum-of-sines\"\ncomponents = [{ amplitude = 10.0, frequency = 25.0 }, { amplitude = 5.0, frequency = 50.0 }]",
        "kind = \"triangle\"\namplitude = 20.0\nfrequency = 5.0",
        "kind = \"sawtooth\"\namplitude = 20.0\nfrequency = 5.0",
        "kind = \"constant\"\nvalue = 3.0",
        "kind = \"step\"\namplitude = 1.0\ndelay = 0.1\nsettle = 0.2",
        "kind = \"chirp\"\namplitude = 1.0\nstart_frequency = 10.0\nend_frequency = 5000.0\nduration = 2.0\nsweep = \"logarithmic\"",
        "kind = \"prbs\"\namplitude = 1.0\nclock_frequency = 10000.0",
        "kind = \"multisine\"\namplitude = 1.0\nband = [10.0, 1000.0]\nresolution = 10.0",
        "kind = \"stepped-sine\"\namplitude = 1.0\nstart_frequency = 10.0\nend_frequency = 2000.0\nsteps = 10\nperiods = 2\nsettle_periods = 1",
        "kind = \"triangles\"\namplitudes = [5.0, 4.0, 3.0]\nfrequency = 2.0",
    ]
    .iter()
    .map(|s| toml::from_str(s).unwrap())
    .collect()
}

fn controllers() -> Vec<Box<dyn Controller>> {
    [
        "kind = \"pi-ff\"\nkp = 3.0\nki = 50.0\ninverse = \"nano-op65\"",
        "kind = \"pi-ff\"\nkp = 3.0\nki = 50.0\ninverse = \"nano-op65\"\noutput_min = -1.0\noutput_max = 1.0\nslew_limit = 1000.0",
        "kind = \"pi-ff\"\nkp = 0.5\nki = 10.0\nintegrator = \"forward-euler\"",
        "kind = \"linear\"\nnum = [3.0, 50.0]\nden = [1.0, 0.0]\nfeedforward_gain = 1.0",
        "kind = \"h-infinity\"\noutput_min = -10.0\noutput_max = 10.0",
        "kind = \"pid\"\nkp = 1e5\nti = 0.01\ntd = 1e-4\nb = 1.0\noutput_min = -112.5\noutput_max = 112.5",
        "kind = \"smc\"\nvelocity = \"plant\"\noutput_min = -10.0\noutput_max = 10.0",
        "kind = \"chen-add\"\noutput_min = -112.5\noutput_max = 112.5",
        "kind = \"open-loop\"\ninverse = \"nano-op65\"\noutput_min = -10.0\noutput_max = 10.0",
    ]
    .iter()
    .map(|s| toml::from_str::<ControllerSpec>(s).unwrap().build(TS).unwrap())
    .collect()
}

fn plants() -> Vec<Box<dyn Plant>> {
    [
        "kind = \"nano-op65\"\nweight_perturbation = 0.15",
        "kind = \"nano-op65\"\nnoise_std = 0.01\nadc_bits = 16\nadc_range = [-50.0, 50.0]\nseed = 4",
        "kind = \"linear-tf\"\nnum = [1.717e8]\nden = [1.0, 5.743e3, 1.717e8]\nnoise_std = 0.001",
        "kind = \"linear-tf\"\nnum = [1.717e8]\nden = [1.0, 5.743e3, 1.717e8]",
        "kind = \"nano-op65\"",
        "kind = \"bimorph\"\nnoise_std = 1e-9\nadc_bits = 16\nadc_range = [-1e-4, 1e-4]",
        "kind = \"nano-op65\"\nweight_perturbation = 0.15",
        "kind = \"bimorph\"",
        "kind = \"nano-op65\"\nnoise_std = 0.005\nadc_bits = 16\nadc_range = [-60.0, 60.0]",
    ]
    .iter()
    .map(|s| toml::from_str::<PlantSpec>(s).unwrap().build(TS).unwrap())
    .collect()
}

#[test]
fn steps_and_eval_do_not_allocate() {
    let refs: Vec<_> = references().iter().map(|s| s.build().unwrap()).collect();
    let mut ctrls = controllers();
    let mut plants = plants();
    assert_eq!(ctrls.len(), plants.len());
    assert!(is_installed());
    let (sink, counts) = count_in_this_thread(|| {
        let mut sink = 0.0;
        for k in 0..STEPS {
            let t = k as f64 * TS;
            for r in &refs {
                sink += r.eval(t).r_ddot;
            }
            for (i, c) in ctrls.iter_mut().enumerate() {
                let p = &mut plants[i];
                let rs = refs[i % refs.len()].eval(t);
                let (_, u) = loop_step(&mut **p, &mut *c, &rs, t);
                c.applied(u);
                sink += p.true_output();
            }
        }
        sink
    });
    assert!(sink.is_finite());
    assert!(counts.is_zero(), "{counts:?} in {STEPS} cycles");
}

// Hwang, Jan & Chen: identified at T_c = 0.8 ms only, so stepped at that period.
#[test]
fn hwang_steps_do_not_allocate() {
    use hil_control::hwang::model::TC;
    let mut ctrls: Vec<Box<dyn Controller>> = [
        "kind = \"hwang-forward\"",
        "kind = \"ivsc\"",
        "kind = \"ivsc\"\noutput_min = -60.0\noutput_max = 60.0\nslew_limit = 1e5",
    ]
    .iter()
    .map(|s| {
        toml::from_str::<ControllerSpec>(s)
            .unwrap()
            .build(TC)
            .unwrap()
    })
    .collect();
    let mut plants: Vec<Box<dyn Plant>> = [
        "kind = \"p246\"",
        "kind = \"p246\"\nnoise_std = 0.005\nadc_bits = 14\nadc_range = [-57.344, 57.344]\nseed = 2",
        "kind = \"p246\"\ngain = 0.9\noffset = 1.0",
    ]
    .iter()
    .map(|s| toml::from_str::<PlantSpec>(s).unwrap().build(TC).unwrap())
    .collect();
    let refs: Vec<_> = references().iter().map(|s| s.build().unwrap()).collect();
    assert!(is_installed());
    let (sink, counts) = count_in_this_thread(|| {
        let mut sink = 0.0;
        for k in 0..STEPS {
            let t = k as f64 * TC;
            for (i, (c, p)) in ctrls.iter_mut().zip(plants.iter_mut()).enumerate() {
                let rs = refs[i % refs.len()].eval(t);
                let (_, u) = loop_step(&mut **p, &mut *c, &rs, t);
                c.applied(u);
                sink += p.true_output();
            }
        }
        sink
    });
    assert!(sink.is_finite());
    assert!(counts.is_zero(), "{counts:?} in {STEPS} cycles");
}
