//! Reproduces the "Simulation" column of Edardar Table 3.1 and prints it, for every
//! threshold convention and integrator discretisation at the given sample rates.
//!
//! `cargo run -p hil-control --release --example table_3_1 -- [fs_hz ...]`

use hil_control::hysteresis::{PiInverse, ThresholdConvention};
use hil_control::metrics::{evaluate, last_periods_start};
use hil_control::pi_ff::{Integrator, PiFf, PiFfParams};
use hil_control::plant::{nano_op65, nano_op65_hysteresis, NanoOp65Options};
use hil_control::reference::Reference;
use hil_control::sim::run_trace;

const PAPER: [(f64, f64); 9] = [
    (1.0, 0.177),
    (10.0, 0.375),
    (20.0, 0.38),
    (50.0, 0.39),
    (80.0, 0.41),
    (100.0, 0.42),
    (150.0, 0.475),
    (200.0, 0.53),
    (400.0, 0.82),
];

fn max_error(conv: ThresholdConvention, integ: Integrator, fs: f64, f: f64) -> f64 {
    let ts = 1.0 / fs;
    let mut plant = nano_op65(
        &NanoOp65Options {
            weight_perturbation: 0.15,
            convention: conv,
            ..Default::default()
        },
        ts,
    )
    .unwrap();
    let inv = PiInverse::new(&nano_op65_hysteresis(conv));
    let mut c = PiFf::new(
        PiFfParams::new(3.0, 50.0, 1.0, integ).unwrap(),
        ts,
        Some(inv),
    )
    .unwrap();
    let reference = Reference::sine(25.0, f, 0.0, 0.0).unwrap();
    let settle = 1.0f64.max(3.0 / f);
    let eval = 2.0 / f;
    let n = ((settle + eval) * fs).round() as usize;
    let trace = run_trace(&mut plant, &mut c, &reference, ts, n).unwrap();
    let m = evaluate(&trace, last_periods_start(ts, n, f, 2.0));
    m.max_abs_error
}

fn main() {
    let rates: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().unwrap())
        .collect();
    let rates = if rates.is_empty() { vec![100e3] } else { rates };
    for &fs in &rates {
        for conv in [
            ThresholdConvention::FullWidth,
            ThresholdConvention::HalfWidth,
        ] {
            for integ in [Integrator::ForwardEuler, Integrator::Trapezoidal] {
                print!("fs={fs:>8} {conv:?} {integ:?}:");
                for (f, paper) in PAPER {
                    let e = max_error(conv, integ, fs, f);
                    print!(" {f}Hz {e:.4} ({:+.1}%)", 100.0 * (e / paper - 1.0));
                }
                println!();
            }
        }
    }
}
