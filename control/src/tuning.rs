//! Numbers a running experiment may change (gains, the reference's amplitude, frequency
//! and offset): each with the range a file's value must have, so a change made while the
//! loop runs is checked exactly as the file was. Checking happens off the real-time path;
//! applying a checked value never allocates.
use serde::Serialize;

use crate::error::ParamError;

/// One changeable number and its admissible range.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Tunable {
    /// Its name, as in the experiment file (`kp`, `mu`, `amplitude`).
    pub name: &'static str,
    /// Lowest value.
    pub min: f64,
    /// Whether `min` itself is admitted.
    pub min_inclusive: bool,
    /// Highest value.
    pub max: f64,
    /// Whether `max` itself is admitted.
    pub max_inclusive: bool,
    /// Why the range is what it is, for the refusal.
    pub why: &'static str,
}

impl Tunable {
    /// Any finite value in `[min, max]`.
    pub const fn closed(name: &'static str, min: f64, max: f64) -> Self {
        Self {
            name,
            min,
            min_inclusive: true,
            max,
            max_inclusive: true,
            why: "",
        }
    }

    /// Any finite value `>= 0`.
    pub const fn non_negative(name: &'static str) -> Self {
        Self::closed(name, 0.0, f64::MAX)
    }

    /// Any finite value `> 0`.
    pub const fn positive(name: &'static str) -> Self {
        Self {
            min_inclusive: false,
            ..Self::closed(name, 0.0, f64::MAX)
        }
    }

    /// Any finite value.
    pub const fn finite(name: &'static str) -> Self {
        Self::closed(name, f64::MIN, f64::MAX)
    }

    /// The same with `max` excluded.
    pub const fn below(mut self, max: f64) -> Self {
        self.max = max;
        self.max_inclusive = false;
        self
    }

    /// The same with a reason given for its range.
    pub const fn because(mut self, why: &'static str) -> Self {
        self.why = why;
        self
    }

    /// The range in words: `>= 0`, `in [0, 1)`, `finite`.
    pub fn range(&self) -> String {
        let lo = self.min > f64::MIN;
        let hi = self.max < f64::MAX;
        let (open, close) = (
            if self.min_inclusive { '[' } else { '(' },
            if self.max_inclusive { ']' } else { ')' },
        );
        match (lo, hi) {
            (true, true) => format!("in {open}{}, {}{close}", self.min, self.max),
            (true, false) if self.min_inclusive => format!(">= {}", self.min),
            (true, false) => format!("> {}", self.min),
            (false, true) if self.max_inclusive => format!("<= {}", self.max),
            (false, true) => format!("< {}", self.max),
            (false, false) => "finite".into(),
        }
    }

    /// `value` if it is finite and in range, else the error the file's value would get.
    pub fn check(&self, value: f64) -> Result<f64, ParamError> {
        let above = if self.min_inclusive {
            value >= self.min
        } else {
            value > self.min
        };
        let below = if self.max_inclusive {
            value <= self.max
        } else {
            value < self.max
        };
        if value.is_finite() && above && below {
            return Ok(value);
        }
        let why = if self.why.is_empty() {
            String::new()
        } else {
            format!(" ({})", self.why)
        };
        Err(ParamError::new(
            self.name,
            format!("must be finite and {}{why}, got {value}", self.range()),
        ))
    }

    /// The index of `name` in `list`.
    pub fn find(list: &[Tunable], name: &str) -> Option<usize> {
        list.iter().position(|t| t.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_admit_what_files_admit_and_refusals_say_the_range() {
        let kp = Tunable::non_negative("kp");
        assert_eq!(kp.check(0.0), Ok(0.0));
        let e = kp.check(-1.0).unwrap_err();
        assert_eq!(e.to_string(), "kp: must be finite and >= 0, got -1");
        assert!(kp.check(f64::NAN).is_err());
        assert!(kp.check(f64::INFINITY).is_err());
        let mu = Tunable::positive("mu");
        assert!(mu.check(0.0).is_err());
        assert_eq!(mu.check(1e-9), Ok(1e-9));
        let k0 = Tunable::closed("k0", 0.0, 1.0)
            .below(1.0)
            .because("eq. 4.17 divides by 1 − k0");
        assert!(k0.check(1.0).is_err());
        assert_eq!(
            k0.check(1.5).unwrap_err().to_string(),
            "k0: must be finite and in [0, 1) (eq. 4.17 divides by 1 − k0), got 1.5"
        );
        assert_eq!(Tunable::finite("g").range(), "finite");
        assert_eq!(Tunable::find(&[kp, mu], "mu"), Some(1));
    }
}
