//! ns per `Controller::step` for every controller kind, and the same as a multiple of two
//! anchors measured in the same run: one step of a 2-state `DiscreteSs` and one update of
//! the 5-play Nano-OP65 PI operator. The ratios travel between machines better than the
//! nanoseconds. Run: `cargo bench -p hil-control --bench step` (on a quiet machine).
//!
//! std `Instant` + `black_box`, best of several repeats, no benchmark framework: the
//! numbers are a few ns to a few hundred ns and only need to be comparable.
use std::hint::black_box;
use std::time::Instant;

use hil_control::hysteresis::{nano_op65, PiOperator, ThresholdConvention};
use hil_control::linear::ContinuousSs;
use hil_control::spec::ControllerSpec;
use hil_control::CycleInput;

const TS: f64 = 5e-6;
const N: usize = 200_000;
const REPEATS: usize = 7;

fn inputs() -> Vec<CycleInput> {
    (0..N)
        .map(|k| {
            let t = k as f64 * TS;
            let w = 2.0 * std::f64::consts::PI * 50.0;
            CycleInput {
                t,
                r: 25.0 * (w * t).sin(),
                r_dot: 25.0 * w * (w * t).cos(),
                r_ddot: -25.0 * w * w * (w * t).sin(),
                y: 24.9 * (w * t - 0.01).sin(),
            }
        })
        .collect()
}

/// Best-of-`REPEATS` ns per call of `f` over `N` calls.
fn time(mut f: impl FnMut(usize) -> f64) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..REPEATS {
        let start = Instant::now();
        let mut sink = 0.0;
        for k in 0..N {
            sink += f(k);
        }
        black_box(sink);
        best = best.min(start.elapsed().as_nanos() as f64 / N as f64);
    }
    best
}

fn main() {
    let inp = inputs();
    let mut ss = ContinuousSs::from_tf(&[1.717e8], &[1.0, 5.743e3, 1.717e8])
        .unwrap()
        .zoh(TS)
        .unwrap();
    let anchor_ss = time(|k| ss.step(black_box(inp[k].r)));
    let mut pi = PiOperator::new(
        &nano_op65::THRESHOLDS,
        &nano_op65::WEIGHTS,
        ThresholdConvention::FullWidth,
    )
    .unwrap();
    let anchor_pi = time(|k| pi.apply(black_box(0.1 * inp[k].r)));
    println!("anchor  2-state DiscreteSs step      {anchor_ss:8.1} ns");
    println!("anchor  5-play PI operator update    {anchor_pi:8.1} ns");
    println!();
    println!(
        "{:<46} {:>9} {:>10} {:>10}",
        "controller", "ns/step", "x DiscSs", "x PI-op"
    );
    for (label, text) in [
        ("pi-ff", "kind = \"pi-ff\"\nkp = 3.0\nki = 50.0"),
        ("pi-ff + inverse", "kind = \"pi-ff\"\nkp = 3.0\nki = 50.0\ninverse = \"nano-op65\""),
        ("pi-ff + inverse + limits", "kind = \"pi-ff\"\nkp = 3.0\nki = 50.0\ninverse = \"nano-op65\"\noutput_min = -10.0\noutput_max = 10.0\nslew_limit = 1e5"),
        ("linear (PI as a TF)", "kind = \"linear\"\nnum = [3.0, 50.0]\nden = [1.0, 0.0]"),
        ("h-infinity + inverse", "kind = \"h-infinity\""),
        ("pid", "kind = \"pid\""),
        ("pid + inverse", "kind = \"pid\"\ninverse = \"nano-op65\""),
        ("smc + inverse (observer)", "kind = \"smc\""),
        ("smc, no inverse", "kind = \"smc\"\ninverse = \"none\""),
        ("chen-add", "kind = \"chen-add\""),
        // Hwang et al.'s model and controllers exist only at their T_c = 0.8 ms.
        ("hwang-forward (at 0.8 ms)", "kind = \"hwang-forward\""),
        ("ivsc (at 0.8 ms)", "kind = \"ivsc\""),
    ] {
        let spec: ControllerSpec = toml::from_str(text).unwrap();
        let ts = if label.contains("0.8 ms") {
            hil_control::hwang::model::TC
        } else {
            TS
        };
        let mut c = spec.build(ts).unwrap();
        let ns = time(|k| c.step(black_box(&inp[k])));
        println!(
            "{label:<46} {ns:9.1} {:10.2} {:10.2}",
            ns / anchor_ss,
            ns / anchor_pi
        );
    }
}
