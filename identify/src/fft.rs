//! An in-place radix-2 FFT, enough for Welch's averaged spectra.
use nalgebra::Complex;
use std::f64::consts::TAU;

/// Forward DFT of `x` in place, `X_k = Σ x_n e^{−2πi kn/N}`; `x.len()` must be a power
/// of two.
pub fn fft(x: &mut [Complex<f64>]) {
    let n = x.len();
    assert!(n.is_power_of_two(), "FFT length {n} is not a power of two");
    let mut j = 0;
    for i in 1..n {
        let mut bit = n >> 1;
        while j & bit != 0 {
            j ^= bit;
            bit >>= 1;
        }
        j |= bit;
        if i < j {
            x.swap(i, j);
        }
    }
    let mut len = 2;
    while len <= n {
        let w = Complex::from_polar(1.0, -TAU / len as f64);
        for start in (0..n).step_by(len) {
            let mut wk = Complex::new(1.0, 0.0);
            for k in 0..len / 2 {
                let a = x[start + k];
                let b = x[start + k + len / 2] * wk;
                x[start + k] = a + b;
                x[start + k + len / 2] = a - b;
                wk *= w;
            }
        }
        len <<= 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_direct_dft() {
        let n = 16;
        let x: Vec<Complex<f64>> = (0..n)
            .map(|k| Complex::new((k as f64 * 0.7).sin(), (k as f64 * 0.3).cos()))
            .collect();
        let mut y = x.clone();
        fft(&mut y);
        for (k, yk) in y.iter().enumerate() {
            let d: Complex<f64> = x
                .iter()
                .enumerate()
                .map(|(i, xi)| xi * Complex::from_polar(1.0, -TAU * (k * i) as f64 / n as f64))
                .sum();
            assert!((d - yk).norm() < 1e-10);
        }
    }
}
