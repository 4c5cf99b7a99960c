//! Edardar Table 3.1, "Simulation" column, reproduced in the sampled loop.

use hil_control::hysteresis::ThresholdConvention;
use hil_control::pi_ff::Integrator;
use hil_reproduce::table_3_1::{
    linearised_spectral_radius, linearised_stability_boundary, nano_op65_slope_ratios,
    table_3_1_case, TABLE_3_1,
};

/// Fast enough that the half-sample delay of the hold costs < 4 % at 200 Hz; the error
/// converges on the paper's values as the rate grows (its simulation was continuous time).
const FS: f64 = 200e3;

#[test]
fn table_3_1_simulation_column_within_10_percent() {
    for (f, paper) in TABLE_3_1 {
        if ![1.0, 10.0, 50.0, 100.0, 200.0].contains(&f) {
            continue;
        }
        let m = table_3_1_case(
            FS,
            f,
            ThresholdConvention::FullWidth,
            Integrator::Trapezoidal,
        )
        .unwrap();
        let rel = m.max_abs_error / paper - 1.0;
        println!(
            "{f:>5} Hz: {:.4} um vs paper {paper} ({:+.1} %)",
            m.max_abs_error,
            100.0 * rel
        );
        assert!(rel.abs() < 0.10, "{f} Hz: {} vs {paper}", m.max_abs_error);
        // A 25 µm sine needs under 4 V of drive; anything near 10 V would mean oscillation.
        assert!(m.peak_abs_u < 5.0, "{f} Hz: peak |v| {}", m.peak_abs_u);
    }
}

#[test]
fn half_width_reading_does_not_reproduce_the_table() {
    // With r as the half-width the plays are twice as wide and the error ~17 % lower
    // at low frequencies: the full-width reading is the one the paper used.
    let m = table_3_1_case(
        FS,
        10.0,
        ThresholdConvention::HalfWidth,
        Integrator::Trapezoidal,
    )
    .unwrap();
    let rel = m.max_abs_error / 0.375 - 1.0;
    assert!(rel < -0.12, "{rel}");
}

#[test]
fn sampled_loop_stability_boundary() {
    // Linearised on the steepest segment (plant/model slope ratio 1.08) the loop needs
    // about 47.3 kHz; on the nominal slope 43.6 kHz.
    let worst = nano_op65_slope_ratios()[4];
    let fs_min = linearised_stability_boundary(3.0, 50.0, worst);
    assert!((47.0e3..47.6e3).contains(&fs_min), "{fs_min}");
    let nominal = linearised_stability_boundary(3.0, 50.0, 1.0);
    assert!((43.3e3..43.9e3).contains(&nominal), "{nominal}");
    assert!(linearised_spectral_radius(50e3, 3.0, 50.0, worst) < 1.0);
    // The nonlinear loop agrees: diverges at 45 kHz, converges at 48 kHz.
    let c = |fs| {
        table_3_1_case(
            fs,
            10.0,
            ThresholdConvention::FullWidth,
            Integrator::Trapezoidal,
        )
    };
    let diverged = c(45e3).unwrap().max_abs_error;
    assert!(diverged.is_nan() || diverged > 1e3, "{diverged}");
    assert!(c(48e3).unwrap().max_abs_error < 0.38);
}
