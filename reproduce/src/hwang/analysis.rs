//! Linear checks of the printed model: the frequency response of its linear part and the
//! stability of PID (52) around it, used to explain Table I's rerun.

use hil_control::hwang::model::{ModelParams, TC};
use hil_control::pid::{PidCoefficients, PidParams};

/// `q⁻¹ B(q⁻¹)/A(q⁻¹)` at `frequency` Hz: (gain, phase in degrees).
pub fn linear_response(m: &ModelParams, frequency: f64) -> (f64, f64) {
    let w = std::f64::consts::TAU * frequency * TC;
    // Σ c_i e^{-j w (i + shift)}.
    let poly = |c: &[f64], shift: f64| {
        c.iter().enumerate().fold((0.0, 0.0), |(re, im), (i, x)| {
            let k = (i as f64 + shift) * w;
            (re + x * k.cos(), im - x * k.sin())
        })
    };
    let a = m.a();
    let (nr, ni) = poly(&m.b(), 1.0);
    let (ar, ai) = poly(&[1.0, a[0], a[1], a[2]], 0.0);
    let den = ar * ar + ai * ai;
    let (hr, hi) = ((nr * ar + ni * ai) / den, (ni * ar - nr * ai) / den);
    ((hr * hr + hi * hi).sqrt(), hi.atan2(hr).to_degrees())
}

/// Spectral radius of PID (52) in loop with the linear part behind a static gain
/// `slope` (the local slope of `N̄`; both printed branches have slope ≈ 1 at `u = 0`),
/// `r = 0`. With `printed_s0` the paper's `s0 = k_p (a_d + b_d + b_i a_d)` is used instead
/// of the corrected one. Above 1: the loop is unstable there.
pub fn pid_spectral_radius(m: &ModelParams, p: &PidParams, slope: f64, printed_s0: bool) -> f64 {
    use nalgebra::DMatrix;
    let c = PidCoefficients::new(p, TC).expect("T_c is a valid period");
    let s0 = if printed_s0 {
        PidCoefficients::printed_s0(p, TC)
    } else {
        c.s[0]
    };
    let [a1, a2, a3] = m.a();
    let [b0, b1, b2] = m.b();
    // x = [y(k), y(k−1), y(k−2), u(k−1), u(k−2)], u(k) = K x.
    let k = [-s0, -c.s[1], -c.s[2], 1.0 + c.ad, -c.ad];
    let mut a = DMatrix::<f64>::zeros(5, 5);
    let plant = [-a1, -a2, -a3, slope * b1, slope * b2];
    for j in 0..5 {
        a[(0, j)] = plant[j] + slope * b0 * k[j];
        a[(3, j)] = k[j];
    }
    a[(1, 0)] = 1.0;
    a[(2, 1)] = 1.0;
    a[(4, 3)] = 1.0;
    a.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

/// The largest slope (to 1e-6, searched in 0..2) below which PID (52) with (52e) is
/// stable on the linear part, with the corrected `s0`.
pub fn pid_critical_slope(m: &ModelParams) -> f64 {
    let p = PidParams::hwang_52e();
    let (mut lo, mut hi) = (0.0, 2.0);
    while hi - lo > 1e-6 {
        let mid = 0.5 * (lo + hi);
        if pid_spectral_radius(m, &p, mid, false) < 1.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

#[cfg(test)]
mod tests {
    use super::*;
    use hil_control::hwang::model::{Branch, Neuron, C_P};

    #[test]
    fn linear_part_has_unit_delay_and_dc_gain_0_94() {
        let m = ModelParams::appendix_b();
        let (g0, p0) = linear_response(&m, 0.0);
        assert!((g0 - m.dc_gain()).abs() < 1e-12 && p0.abs() < 1e-12);
        let (g5, p5) = linear_response(&m, 5.0);
        assert!((g5 - 0.9416).abs() < 1e-4, "{g5}");
        assert!((p5 + 1.49).abs() < 0.01, "{p5}");
        let (_, p40) = linear_response(&m, 40.0);
        assert!((p40 + 11.93).abs() < 0.01, "{p40}");
    }

    #[test]
    fn rising_branch_alone_gives_table_ii_open_loop_magnitude_within_0_15_db() {
        // Table II, open loop, 5 Hz: −1.26 dB. The rising branch at 36 µm times the
        // linear gain: 0.907 · 0.9416 = 0.854, −1.37 dB.
        let m = ModelParams::appendix_b();
        let n = Neuron::new(C_P).unwrap();
        let db = 20.0 * (n.apply(36.0) / 36.0 * linear_response(&m, 5.0).0).log10();
        assert!((db + 1.26).abs() < 0.15, "{db}");
        assert_eq!(m.neuron(Branch::Rising), &n);
    }

    #[test]
    fn pid_52e_is_unstable_on_the_linear_part_at_the_branches_slope() {
        let m = ModelParams::appendix_b();
        let p = PidParams::hwang_52e();
        // Slopes of N̄p and N̄n at u = 0.
        for c in [
            hil_control::hwang::model::C_P,
            hil_control::hwang::model::C_N,
        ] {
            let n = Neuron::new(c).unwrap();
            let slope = (n.apply(1e-4) - n.apply(-1e-4)) / 2e-4;
            assert!((slope - 1.0).abs() < 0.03, "{slope}");
            let rho = pid_spectral_radius(&m, &p, slope, false);
            assert!(rho > 1.1, "{rho}");
        }
        let crit = pid_critical_slope(&m);
        assert!(crit > 0.5 && crit < 0.9, "{crit}");
        // The printed s0 is unstable even at small slopes (S(1) of the wrong sign).
        assert!(pid_spectral_radius(&m, &p, 0.1, true) > 1.0005);
        assert!(pid_spectral_radius(&m, &p, 0.1, false) < 1.0);
    }
}
