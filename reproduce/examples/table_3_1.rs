//! Prints the "Simulation" column of Edardar Table 3.1 as reproduced here, for every
//! threshold convention and integrator discretisation at the given sample rates, or the
//! sampled loop's stability boundary.
//!
//! `cargo run -p hil-reproduce --release --example table_3_1 -- [fs_hz ...]`
//! `cargo run -p hil-reproduce --release --example table_3_1 -- stability`

use hil_control::hysteresis::ThresholdConvention;
use hil_control::pi_ff::Integrator;
use hil_reproduce::table_3_1::{
    linearised_stability_boundary, nano_op65_slope_ratios, table_3_1_case, TABLE_3_1,
};

fn stability() {
    for rho in [1.0].into_iter().chain(nano_op65_slope_ratios()) {
        let fs = linearised_stability_boundary(3.0, 50.0, rho);
        println!("linearised, plant/model slope ratio {rho:.4}: stable above {fs:.0} Hz");
    }
    for fs in [
        40e3, 44e3, 45e3, 45.5e3, 46e3, 46.5e3, 47e3, 47.5e3, 48e3, 50e3, 60e3,
    ] {
        let m = table_3_1_case(
            fs,
            10.0,
            ThresholdConvention::FullWidth,
            Integrator::Trapezoidal,
        )
        .unwrap();
        println!(
            "simulated fs={fs:>7}: 10 Hz max|e| = {:.4e} um",
            m.max_abs_error
        );
    }
}

fn main() {
    if std::env::args().nth(1).as_deref() == Some("stability") {
        stability();
        return;
    }
    let rates: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("sample rate in Hz"))
        .collect();
    let rates = if rates.is_empty() { vec![200e3] } else { rates };
    for &fs in &rates {
        for conv in [
            ThresholdConvention::FullWidth,
            ThresholdConvention::HalfWidth,
        ] {
            for integ in [Integrator::ForwardEuler, Integrator::Trapezoidal] {
                print!("fs={fs:>8} {conv:?} {integ:?}:");
                for (f, paper) in TABLE_3_1 {
                    let e = table_3_1_case(fs, f, conv, integ).unwrap().max_abs_error;
                    print!(" {f}Hz {e:.4} ({:+.1}%)", 100.0 * (e / paper - 1.0));
                }
                println!();
            }
        }
    }
}
