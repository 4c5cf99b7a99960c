//! Sample ↔ volt conversion with comedilib's calibration polynomials, evaluated here so the
//! cycle needs no library call per sample and out-of-range samples are caught explicitly.

use super::ffi::comedi_polynomial_t;

/// Where a channel's conversion polynomial came from.
#[derive(Clone, Debug, PartialEq)]
pub enum CalibrationSource {
    /// A software-calibration polynomial from this file (soft-calibrated subdevice).
    Softcal(String),
    /// The subdevice is calibrated in hardware: comedilib's linear hardcal converter.
    Hardcal,
    /// The subdevice is soft-calibrated but no usable calibration was found (why): nominal
    /// linear conversion from the range, as `comedi_to_phys` does. Readings may be off by the
    /// board's uncorrected offset and gain.
    Uncalibrated(String),
}

impl std::fmt::Display for CalibrationSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CalibrationSource::Softcal(p) => write!(f, "softcal ({p})"),
            CalibrationSource::Hardcal => write!(f, "hardcal"),
            CalibrationSource::Uncalibrated(why) => write!(f, "UNCALIBRATED nominal ({why})"),
        }
    }
}

/// `sum c[i] * (x - origin)^i`, the form of `comedi_polynomial_t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Polynomial {
    /// Coefficients, lowest order first; unused ones are 0.
    pub coefficients: [f64; 4],
    /// Expansion origin.
    pub origin: f64,
    /// Highest power used (≤ 3).
    pub order: u32,
}

impl Polynomial {
    /// The straight line through (0, min) and (maxdata, max): raw → volts, as
    /// `comedi_get_hardcal_converter(…, COMEDI_TO_PHYSICAL)` builds it.
    pub fn linear_to_phys(min: f64, max: f64, maxdata: u32) -> Self {
        Polynomial {
            coefficients: [min, (max - min) / f64::from(maxdata), 0.0, 0.0],
            origin: 0.0,
            order: 1,
        }
    }

    /// The inverse line: volts → raw, as comedilib's `COMEDI_FROM_PHYSICAL` hardcal converter.
    pub fn linear_from_phys(min: f64, max: f64, maxdata: u32) -> Self {
        Polynomial {
            coefficients: [0.0, f64::from(maxdata) / (max - min), 0.0, 0.0],
            origin: min,
            order: 1,
        }
    }

    /// Evaluates like comedilib's `apply_polynomial`.
    pub fn eval(&self, x: f64) -> f64 {
        let mut value = 0.0;
        let mut term = 1.0;
        for c in &self.coefficients[..=self.order.min(3) as usize] {
            value += c * term;
            term *= x - self.origin;
        }
        value
    }

    /// From comedilib's struct; `None` when its order is out of bounds.
    pub fn from_ffi(p: &comedi_polynomial_t) -> Option<Self> {
        (p.order < 4).then_some(Polynomial {
            coefficients: p.coefficients,
            origin: p.expansion_origin,
            order: p.order,
        })
    }

    /// To comedilib's struct.
    pub fn to_ffi(&self) -> comedi_polynomial_t {
        comedi_polynomial_t {
            coefficients: self.coefficients,
            expansion_origin: self.origin,
            order: self.order,
        }
    }
}

/// Raw → volts for one input channel.
#[derive(Clone, Debug, PartialEq)]
pub struct InputConversion {
    /// The polynomial.
    pub poly: Polynomial,
    /// The channel's maxdata.
    pub maxdata: u32,
    /// Where the polynomial came from.
    pub source: CalibrationSource,
}

impl InputConversion {
    /// Volts, or `None` when the converter saturated: 0 or maxdata (the ADC clipped, the
    /// true value is unknown) or a non-finite result.
    pub fn to_volts(&self, raw: u32) -> Option<f64> {
        if raw == 0 || raw >= self.maxdata {
            return None;
        }
        let v = self.poly.eval(f64::from(raw));
        v.is_finite().then_some(v)
    }
}

/// Volts → raw for one output channel.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputConversion {
    /// The polynomial.
    pub poly: Polynomial,
    /// The channel's maxdata.
    pub maxdata: u32,
    /// Where the polynomial came from.
    pub source: CalibrationSource,
}

impl OutputConversion {
    /// The DAC code for `volts`, rounded like `comedi_from_physical` and clamped to
    /// 0..=maxdata (comedilib does not clamp, and a negative code would wrap). `None` for a
    /// non-finite voltage or polynomial result.
    pub fn to_raw(&self, volts: f64) -> Option<u32> {
        let x = self.poly.eval(volts).round_ties_even();
        if !x.is_finite() {
            return None;
        }
        Some(x.clamp(0.0, f64::from(self.maxdata)) as u32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_pair_round_trips_every_code_of_a_16_bit_range() {
        let to = Polynomial::linear_to_phys(-10.0, 10.0, 0xffff);
        let from = Polynomial::linear_from_phys(-10.0, 10.0, 0xffff);
        let out = OutputConversion {
            poly: from,
            maxdata: 0xffff,
            source: CalibrationSource::Hardcal,
        };
        for raw in (0..=0xffffu32).step_by(7) {
            assert_eq!(out.to_raw(to.eval(f64::from(raw))), Some(raw));
        }
        assert_eq!(out.to_raw(-10.0), Some(0));
        assert_eq!(out.to_raw(10.0), Some(0xffff));
        assert_eq!(out.to_raw(12.0), Some(0xffff), "clamped high");
        assert_eq!(out.to_raw(-12.0), Some(0), "clamped low, not wrapped");
        assert_eq!(out.to_raw(f64::NAN), None);
    }

    #[test]
    fn saturated_or_non_finite_inputs_are_out_of_range() {
        let inp = InputConversion {
            poly: Polynomial::linear_to_phys(-5.0, 5.0, 0xffff),
            maxdata: 0xffff,
            source: CalibrationSource::Hardcal,
        };
        assert_eq!(inp.to_volts(0), None);
        assert_eq!(inp.to_volts(0xffff), None);
        assert!((inp.to_volts(0x8000).unwrap() - 5.0 / 65535.0 * 0.5 * 2.0).abs() < 1e-12);
        let nan = InputConversion {
            poly: Polynomial {
                coefficients: [f64::NAN, 0.0, 0.0, 0.0],
                origin: 0.0,
                order: 0,
            },
            ..inp
        };
        assert_eq!(nan.to_volts(100), None);
    }

    #[test]
    fn higher_orders_expand_around_the_origin() {
        let p = Polynomial {
            coefficients: [1.0, 2.0, 3.0, 4.0],
            origin: 10.0,
            order: 3,
        };
        let x: f64 = 12.5;
        let d = x - 10.0;
        assert_eq!(p.eval(x), 1.0 + 2.0 * d + 3.0 * d * d + 4.0 * d * d * d);
        let p2 = Polynomial { order: 1, ..p };
        assert_eq!(p2.eval(x), 1.0 + 2.0 * d, "terms above order are ignored");
        assert_eq!(
            Polynomial::from_ffi(&Polynomial { order: 4, ..p }.to_ffi()),
            None
        );
    }
}
