//! Segments of a Prandtl–Ishlinskii loop and the two inversion-error bounds of Edardar
//! chapter 2: slope–intercept (eqs. 2.9–2.12) and weight–threshold (eqs. 2.22–2.26).
//! Both bound `|d| <= k1 + k0 |u_d|` for the error `d` between the desired output `u_d`
//! and what the perturbed plant hysteresis makes of `Γ_m^{-1}[u_d]`.
//!
//! These are analysis helpers (they allocate); nothing here runs in a cycle.

use super::{PiInverse, PiOperator};

/// One straight piece of a loop branch: `u = slope · v + intercept` for
/// `v_start <= v < v_end`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Input where the piece starts.
    pub v_start: f64,
    /// Input where it ends (the branch's turning point for the last piece).
    pub v_end: f64,
    /// `m_j = Σ_{i<=j} w_i` (eq. 2.27).
    pub slope: f64,
    /// `γ_j`, the output at `v = 0` of the line through the piece.
    pub intercept: f64,
}

/// The ascending branch of the periodic loop between `v_min` and `v_max`: the plays
/// start the branch at their lower states `v_min + h_i` and play `i` starts to move
/// once `v > v_min + 2 h_i`. Only pieces inside `[v_min, v_max]` are returned.
pub fn ascending_segments(op: &PiOperator, v_min: f64, v_max: f64) -> Vec<Segment> {
    let w = op.weights();
    let h = op.half_widths();
    let n = w.len();
    let mut out = Vec::with_capacity(n);
    for j in 0..n {
        let v_start = v_min + 2.0 * h[j];
        if v_start >= v_max {
            break;
        }
        let v_end = if j + 1 < n {
            (v_min + 2.0 * h[j + 1]).min(v_max)
        } else {
            v_max
        };
        let slope: f64 = w[..=j].iter().sum();
        let moving: f64 = (0..=j).map(|i| w[i] * h[i]).sum();
        let resting: f64 = (j + 1..n).map(|i| w[i] * (v_min + h[i])).sum();
        out.push(Segment {
            v_start,
            v_end,
            slope,
            intercept: resting - moving,
        });
    }
    out
}

/// The slope and intercept uncertainties of a perturbed loop against the nominal one,
/// segment by segment (both loops over the same input range).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentUncertainty {
    /// Smallest nominal slope `m_min`.
    pub m_min: f64,
    /// Largest nominal slope `m_max`.
    pub m_max: f64,
    /// `max_j |Δm_j|`.
    pub dm_max: f64,
    /// `min_j |Δm_j|`.
    pub dm_min: f64,
    /// `max_j |γ_j|` (nominal).
    pub gamma_max: f64,
    /// `max_j |Δγ_j|`.
    pub dgamma_max: f64,
}

impl SegmentUncertainty {
    /// Compares `perturbed` with `nominal` segment by segment.
    ///
    /// Panics if either is empty (a loop always has its first segment).
    pub fn between(nominal: &[Segment], perturbed: &[Segment]) -> Self {
        assert!(!nominal.is_empty() && !perturbed.is_empty());
        let mut u = Self {
            m_min: f64::INFINITY,
            m_max: 0.0,
            dm_max: 0.0,
            dm_min: f64::INFINITY,
            gamma_max: 0.0,
            dgamma_max: 0.0,
        };
        for (a, b) in nominal.iter().zip(perturbed) {
            u.m_min = u.m_min.min(a.slope);
            u.m_max = u.m_max.max(a.slope);
            let dm = (b.slope - a.slope).abs();
            u.dm_max = u.dm_max.max(dm);
            u.dm_min = u.dm_min.min(dm);
            u.gamma_max = u.gamma_max.max(a.intercept.abs());
            u.dgamma_max = u.dgamma_max.max((b.intercept - a.intercept).abs());
        }
        u
    }

    /// Eq. (2.11): `|Δ_dc,max| <= (|Δm_max γ_max| + |m_max Δγ_max|) / m_min`.
    pub fn dc_max(&self) -> f64 {
        (self.dm_max * self.gamma_max + self.m_max * self.dgamma_max) / self.m_min
    }

    /// Eq. (2.9): `|Δγ_max| + |γ_max| |Δm_max| / m_min`, the per-segment form.
    pub fn dc_max_per_segment(&self) -> f64 {
        self.dgamma_max + self.gamma_max * self.dm_max / self.m_min
    }

    /// The slope–intercept bound (2.12): `k0 = |Δm_max| / m_min`, `k1 = |Δ_dc,max|` by (2.11).
    pub fn bound(&self) -> InversionBound {
        InversionBound {
            k0: self.dm_max / self.m_min,
            k1: self.dc_max(),
        }
    }
}

/// `|d| <= k1 + k0 |u_d|`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InversionBound {
    /// Gain on `|u_d|`.
    pub k0: f64,
    /// Constant part.
    pub k1: f64,
}

impl InversionBound {
    /// The bound at `|u_d| = ud`.
    pub fn at(&self, ud: f64) -> f64 {
        self.k1 + self.k0 * ud.abs()
    }
}

/// The weight–threshold bound (2.25)/(2.26) for a weight error of at most `dw_max` on
/// each play: `k0 = n Δw Σ|w_inv,i|`, `k1 = n Δw (r_max + Σ|w_inv,i| r_inv,max)`.
///
/// `r_max` and `r_inv,max` are the largest play half-widths actually used (the `r` of
/// eq. 2.20, `|H_r[v] − v| <= r`), so the bound holds in either threshold convention.
pub fn weight_threshold_bound(model: &PiOperator, dw_max: f64) -> InversionBound {
    let inv = PiInverse::new(model);
    let n = model.len() as f64;
    let sum_abs: f64 = inv.weights().iter().map(|w| w.abs()).sum();
    let r_max = model.half_widths().iter().fold(0.0f64, |a, &b| a.max(b));
    let r_inv_max = inv
        .as_operator()
        .half_widths()
        .iter()
        .fold(0.0f64, |a, &b| a.max(b));
    let c = n * dw_max.abs();
    InversionBound {
        k0: c * sum_abs,
        k1: c * (r_max + sum_abs * r_inv_max),
    }
}

/// The slope–intercept bound of `perturbed` against `nominal` over the periodic loop
/// `[v_min, v_max]`, slopes multiplied by `scale` (e.g. to express the input in output
/// units as the dissertation does).
pub fn slope_intercept_bound(
    nominal: &PiOperator,
    perturbed: &PiOperator,
    v_min: f64,
    v_max: f64,
    scale: f64,
) -> (SegmentUncertainty, InversionBound) {
    let scaled = |op: &PiOperator| -> Vec<Segment> {
        ascending_segments(op, v_min, v_max)
            .into_iter()
            .map(|s| Segment {
                v_start: s.v_start / scale,
                v_end: s.v_end / scale,
                slope: s.slope * scale,
                intercept: s.intercept,
            })
            .collect()
    };
    let u = SegmentUncertainty::between(&scaled(nominal), &scaled(perturbed));
    (u, u.bound())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hysteresis::nano_op65::{THRESHOLDS, WEIGHTS, WEIGHT_PERTURBATION};
    use crate::hysteresis::ThresholdConvention;

    fn op(conv: ThresholdConvention) -> PiOperator {
        PiOperator::new(&THRESHOLDS, &WEIGHTS, conv).unwrap()
    }

    #[test]
    fn ascending_slopes_match_the_dissertation_scaled_to_micrometres() {
        let scale = 1.057 / 9.31;
        let segs = ascending_segments(&op(ThresholdConvention::FullWidth), -6.0, 6.0);
        assert_eq!(segs.len(), 5);
        let printed = [0.668, 0.847, 0.900, 1.012, 1.057];
        for (s, p) in segs.iter().zip(printed) {
            assert!(
                (s.slope * scale - p).abs() < 5e-4,
                "{} vs {p}",
                s.slope * scale
            );
        }
    }

    #[test]
    fn segments_lie_on_the_simulated_branch() {
        for conv in [
            ThresholdConvention::FullWidth,
            ThresholdConvention::HalfWidth,
        ] {
            let mut o = op(conv);
            let (lo, hi) = (-7.0, 9.0);
            // Two cycles so the loop is periodic, then walk the ascending branch.
            for _ in 0..2 {
                o.apply(hi);
                o.apply(lo);
            }
            let segs = ascending_segments(&o, lo, hi);
            let mut worst: f64 = 0.0;
            for k in 0..=1600 {
                let v = lo + (hi - lo) * k as f64 / 1600.0;
                let u = o.apply(v);
                let s = segs
                    .iter()
                    .find(|s| v >= s.v_start && v <= s.v_end)
                    .or(segs.first().filter(|_| v < segs[0].v_start));
                let pred = match s {
                    Some(s) if v >= s.v_start => s.slope * v + s.intercept,
                    // Before the first play moves the output is flat at its start value.
                    _ => segs[0].slope * segs[0].v_start + segs[0].intercept,
                };
                worst = worst.max((u - pred).abs());
            }
            assert!(worst < 1e-9, "{conv:?}: {worst}");
        }
    }

    #[test]
    fn weight_threshold_bound_holds_on_the_perturbed_cascade() {
        let nominal = op(ThresholdConvention::FullWidth);
        let plant = nominal.perturbed(WEIGHT_PERTURBATION).unwrap();
        let b = weight_threshold_bound(&nominal, WEIGHT_PERTURBATION);
        let mut inv = PiInverse::new(&nominal);
        let mut p = plant.clone();
        let mut worst_ratio: f64 = 0.0;
        for k in 0..20_000 {
            let ud = 25.0 * (1.0 + (k as f64 * 2e-3).sin());
            let d = (ud - p.apply(inv.apply(ud))).abs();
            worst_ratio = worst_ratio.max(d / b.at(ud));
        }
        assert!(worst_ratio < 1.0, "{worst_ratio}");
        assert!(b.k0 > 0.0 && b.k0 < 1.0, "{b:?}");
    }
}
