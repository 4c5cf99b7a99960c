//! Table I of Hwang et al.: maximum tracking error (µm) for `r = 36 sin(2π f t)` µm,
//! rerun on the identified model (which stands in for the stage here).

use hil_control::error::ParamError;
use hil_control::hwang::dvsc::DvscParams;
use hil_control::hwang::forward::{ForwardParams, HwangForward, N_RHO};
use hil_control::hwang::ivsc::Ivsc;
use hil_control::hwang::model::{ModelParams, TC};
use hil_control::hwang::plant::{p246, P246Options};
use hil_control::metrics::MetricsAccumulator;
use hil_control::pid::{Pid, PidParams};
use hil_control::reference::Reference;
use hil_control::sim::Sample;
use hil_control::{Controller, CycleInput, Plant};

/// The frequencies of Table I, Hz.
pub const FREQUENCIES: [f64; 7] = [5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0];
/// Reference amplitude of Table I, µm.
pub const AMPLITUDE: f64 = 36.0;
/// Row "Open System Response".
pub const OPEN_LOOP: [f64; 7] = [4.89, 4.97, 4.86, 5.29, 5.68, 5.79, 6.08];
/// Row "PID Control".
pub const PID: [f64; 7] = [3.67, 3.17, 2.77, 2.37, 2.09, 2.74, 2.98];
/// Row "Forward Control ¹" (model from the 15 Hz input, i.e. Appendix B).
pub const FORWARD_1: [f64; 7] = [3.78, 2.77, 1.59, 1.66, 2.01, 2.48, 3.09];
/// Row "Proposed Control ¹".
pub const PROPOSED_1: [f64; 7] = [1.87, 1.37, 0.79, 0.97, 1.08, 1.47, 1.69];
/// Row "Forward Control ²" (model from a 25 Hz input, coefficients not printed).
pub const FORWARD_2: [f64; 7] = [3.92, 2.82, 1.82, 1.67, 1.52, 1.74, 2.73];
/// Row "Proposed Control ²".
pub const PROPOSED_2: [f64; 7] = [1.95, 1.46, 1.05, 0.98, 0.73, 1.02, 1.51];

/// A run is called diverged once `|y|` exceeds this, µm (ten times the stage's 120 µm).
pub const DIVERGED: f64 = 1200.0;

/// One cell of Table I: a controller at one frequency.
#[derive(Clone, Debug, PartialEq)]
pub struct TableIRow {
    /// Row of the paper's table, e.g. `"PID Control"`.
    pub case: &'static str,
    /// Reference frequency, Hz.
    pub frequency_hz: f64,
    /// The printed maximum tracking error, µm.
    pub paper_um: f64,
    /// Ours on the printed model, µm; `None` where nothing printed lets us run it;
    /// infinite if the loop diverged.
    pub ours_um: Option<f64>,
    /// What the number means or why it is missing.
    pub note: String,
}

/// Which controller a case runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Case {
    /// `u = r` (the paper's open-loop "tracking error" is `u − y`).
    OpenLoop,
    /// PID (52) with (52e) and the corrected `s0`.
    Pid,
    /// Forward control (13)–(15) with this `n_ρ`.
    Forward(u32),
    /// IVSC with this `n_ρ` and the section V DVSC parameters.
    Ivsc(u32),
}

/// The result of one run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CaseResult {
    /// max |r − y| over the evaluation window, µm (infinite if diverged).
    pub max_abs_error: f64,
    /// max |u| over the window, µm.
    pub peak_abs_u: f64,
    /// Largest |y| over the window, µm.
    pub peak_abs_y: f64,
    /// Whether `|y|` exceeded [`DIVERGED`].
    pub diverged: bool,
    /// Samples at which the forward control clipped `σ` into a branch's range.
    pub clipped: u64,
}

/// `u = r`.
struct OpenLoop;

impl Controller for OpenLoop {
    fn name(&self) -> &'static str {
        "open-loop"
    }
    fn sample_period(&self) -> f64 {
        TC
    }
    fn step(&mut self, input: &CycleInput) -> f64 {
        input.r
    }
    fn reset(&mut self) {}
}

/// Runs `case` on the Appendix B plant for `r = amplitude · sin(2π f t)`: three periods
/// (at least 0.6 s) to settle, then max |e| over the next two periods.
pub fn run_case(case: Case, amplitude: f64, frequency: f64) -> Result<CaseResult, ParamError> {
    dispatch(case, amplitude, frequency, |_| {})
}

/// The same run as [`run_case`], every sample recorded (for plots and CSV); the trace
/// ends early if the loop diverged.
pub fn trace_case(case: Case, amplitude: f64, frequency: f64) -> Result<Vec<Sample>, ParamError> {
    let mut trace = Vec::new();
    dispatch(case, amplitude, frequency, |s| trace.push(*s))?;
    Ok(trace)
}

fn dispatch(
    case: Case,
    amplitude: f64,
    frequency: f64,
    on_sample: impl FnMut(&Sample),
) -> Result<CaseResult, ParamError> {
    let model = ModelParams::appendix_b();
    let r = Reference::sine(amplitude, frequency, 0.0, 0.0)?;
    match case {
        Case::OpenLoop => run_loop(&mut OpenLoop, &r, |_| 0, on_sample),
        Case::Pid => run_loop(
            &mut Pid::new(PidParams::hwang_52e(), TC, None)?,
            &r,
            |_| 0,
            on_sample,
        ),
        Case::Forward(n) => run_loop(
            &mut HwangForward::new(model, ForwardParams::new(n)?, TC)?,
            &r,
            HwangForward::clipped,
            on_sample,
        ),
        Case::Ivsc(n) => run_loop(
            &mut Ivsc::new(model, ForwardParams::new(n)?, DvscParams::section_v(), TC)?,
            &r,
            Ivsc::clipped,
            on_sample,
        ),
    }
}

fn run_loop<C: Controller>(
    ctrl: &mut C,
    r: &Reference,
    clipped: impl Fn(&C) -> u64,
    mut on_sample: impl FnMut(&Sample),
) -> Result<CaseResult, ParamError> {
    let mut plant = p246(&P246Options::default(), TC)?;
    let frequency = r.frequency();
    let settle = f64::max(0.6, 3.0 / frequency);
    let start = (settle / TC).round() as usize;
    let n = start + (2.0 / frequency / TC).round() as usize;
    let mut acc = MetricsAccumulator::default();
    let mut peak_y: f64 = 0.0;
    for k in 0..n {
        let t = k as f64 * TC;
        let rs = r.eval(t);
        let y = plant.measure();
        if y.is_nan() || y.abs() > DIVERGED {
            return Ok(CaseResult {
                max_abs_error: f64::INFINITY,
                peak_abs_u: f64::INFINITY,
                peak_abs_y: y.abs(),
                diverged: true,
                clipped: clipped(ctrl),
            });
        }
        let u = ctrl.step(&CycleInput {
            t,
            r: rs.r,
            r_dot: rs.r_dot,
            r_ddot: rs.r_ddot,
            y,
        });
        if k >= start {
            acc.push(rs.r - y, u);
            peak_y = peak_y.max(y.abs());
        }
        on_sample(&Sample {
            k,
            t,
            r: rs.r,
            y,
            y_true: plant.true_output(),
            u,
        });
        plant.step(u);
    }
    let m = acc.finish();
    Ok(CaseResult {
        max_abs_error: m.max_abs_error,
        peak_abs_u: m.peak_abs_u,
        peak_abs_y: peak_y,
        diverged: false,
        clipped: clipped(ctrl),
    })
}

fn note(case: Case, r: &CaseResult) -> String {
    if r.diverged {
        return format!("diverged: |y| passed {DIVERGED} µm");
    }
    let why = match case {
        Case::OpenLoop => "falling branch holds y in (-9.5, 9.1) µm (1/|c1n|)".to_owned(),
        Case::Pid => {
            "limit cycle: PID (52e) destabilises the linear part (spectral radius 1.14)".to_owned()
        }
        Case::Forward(_) | Case::Ivsc(_) => format!(
            "sigma outside the falling inverse's domain (-9.5, 9.1) on {} samples",
            r.clipped
        ),
    };
    format!("{why}; peak |y| {:.1} µm", r.peak_abs_y)
}

/// Table I's rows open loop, PID, forward ¹ and proposed ¹ rerun on the printed model;
/// the ² rows are listed with `ours_um = None` (their model is not printed).
pub fn table_1() -> Result<Vec<TableIRow>, ParamError> {
    let mut rows = Vec::new();
    let runs: [(&'static str, &[f64; 7], Case); 4] = [
        ("Open System Response", &OPEN_LOOP, Case::OpenLoop),
        ("PID Control", &PID, Case::Pid),
        ("Forward Control 1", &FORWARD_1, Case::Forward(N_RHO)),
        ("Proposed Control 1", &PROPOSED_1, Case::Ivsc(N_RHO)),
    ];
    for (case, paper, run) in runs {
        for (f, p) in FREQUENCIES.iter().zip(paper.iter()) {
            let r = run_case(run, AMPLITUDE, *f)?;
            rows.push(TableIRow {
                case,
                frequency_hz: *f,
                paper_um: *p,
                ours_um: Some(r.max_abs_error),
                note: note(run, &r),
            });
        }
    }
    for (case, paper) in [
        ("Forward Control 2", &FORWARD_2),
        ("Proposed Control 2", &PROPOSED_2),
    ] {
        for (f, p) in FREQUENCIES.iter().zip(paper.iter()) {
            rows.push(TableIRow {
                case,
                frequency_hz: *f,
                paper_um: *p,
                ours_um: None,
                note: "the 25 Hz model's coefficients are not printed".to_owned(),
            });
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hil_control::hwang::model::Branch;

    #[test]
    fn open_loop_falling_half_is_held_near_nine_micrometres() {
        // Why Table I misses at 36 µm: on the falling half-period the printed model's
        // output stays inside (−9.54, 9.06) µm, the range of N̄n times the linear gain,
        // so a 36 µm sine leaves errors near 30 µm (Table I prints 4.9–6.1).
        let mut p = p246(&P246Options::default(), TC).unwrap();
        let r = Reference::sine(AMPLITUDE, 5.0, 0.0, 0.0).unwrap();
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for k in 0..1000 {
            let u = r.eval(k as f64 * TC).r;
            let falling = p.next_branch() == Branch::Falling;
            p.step(u);
            if k > 500 && falling {
                // Skip the samples still ringing from the switch.
                let y = p.true_output();
                if k % 250 > 75 && k % 250 < 185 {
                    lo = lo.min(y);
                    hi = hi.max(y);
                }
            }
        }
        assert!(lo > -9.6 && hi < 9.1, "{lo} {hi}");
        for (f, paper) in FREQUENCIES.iter().zip(OPEN_LOOP) {
            let e = run_case(Case::OpenLoop, AMPLITUDE, *f)
                .unwrap()
                .max_abs_error;
            assert!(e > 25.0 && e > 4.0 * paper, "{f} Hz: {e}");
        }
        // Inside that range the model behaves: 5 µm gives errors of 0.6–1.1 µm.
        for f in FREQUENCIES {
            let e = run_case(Case::OpenLoop, 5.0, f).unwrap().max_abs_error;
            assert!(e > 0.5 && e < 1.2, "{f} Hz: {e}");
        }
    }

    #[test]
    fn pid_52e_drives_the_printed_model_into_a_large_limit_cycle() {
        // The linearised loop is unstable (analysis::pid_spectral_radius ≈ 1.14 per
        // sample); the saturating branches bound it, at |y| well beyond the reference.
        for amplitude in [AMPLITUDE, 5.0] {
            for f in [5.0, 25.0] {
                let r = run_case(Case::Pid, amplitude, f).unwrap();
                assert!(!r.diverged, "{amplitude} µm {f} Hz");
                assert!(
                    r.peak_abs_y > 50.0,
                    "{amplitude} µm {f} Hz: {}",
                    r.peak_abs_y
                );
                assert!(
                    r.max_abs_error > 40.0,
                    "{amplitude} µm {f} Hz: {}",
                    r.max_abs_error
                );
            }
        }
    }

    #[test]
    fn forward_and_ivsc_fail_at_36_and_work_at_4_micrometres() {
        for f in [5.0, 15.0, 40.0] {
            for case in [Case::Forward(N_RHO), Case::Ivsc(N_RHO)] {
                let big = run_case(case, AMPLITUDE, f).unwrap();
                assert!(big.max_abs_error > 30.0, "{case:?} {f} Hz: {big:?}");
                let small = run_case(case, 4.0, f).unwrap();
                assert!(small.max_abs_error < 1.0, "{case:?} {f} Hz: {small:?}");
            }
            // At small amplitude the forward control beats the open loop.
            let open = run_case(Case::OpenLoop, 4.0, f).unwrap().max_abs_error;
            let fwd = run_case(Case::Forward(N_RHO), 4.0, f)
                .unwrap()
                .max_abs_error;
            assert!(fwd < open, "{f} Hz: {fwd} vs {open}");
        }
        // No n_ρ rescues 36 µm.
        for n in [1, 5, 100, 400] {
            let e = run_case(Case::Forward(n), AMPLITUDE, 15.0)
                .unwrap()
                .max_abs_error;
            assert!(e > 30.0, "n_rho {n}: {e}");
        }
    }

    #[test]
    fn forward_control_chatters_between_branches_on_a_constant_reference() {
        // Once Δu changes sign every sample, (14) restarts at k_f = k each time and u
        // alternates between the two branch inverses: a period-2 oscillation.
        let model = ModelParams::appendix_b();
        let mut c = HwangForward::new(model, ForwardParams::new(N_RHO).unwrap(), TC).unwrap();
        let mut p = p246(&P246Options::default(), TC).unwrap();
        let input = |y| CycleInput {
            r: 2.0,
            y,
            ..Default::default()
        };
        let us: Vec<f64> = (0..1000)
            .map(|_| {
                let u = c.step(&input(p.measure()));
                p.step(u);
                u
            })
            .collect();
        let d: Vec<f64> = us[990..].windows(2).map(|w| w[1] - w[0]).collect();
        assert!(d.windows(2).all(|w| w[0] * w[1] < 0.0), "{d:?}");
        let sigma = 2.0; // σ = r on a constant reference (B(1)/A(1) inverted)
        let gap = model.neuron(Branch::Rising).inverse_exact(sigma)
            - model.neuron(Branch::Falling).inverse_exact(sigma);
        assert!(
            d.iter().all(|x| (x.abs() - gap.abs()).abs() < 0.02),
            "{d:?} {gap}"
        );
    }

    #[test]
    fn forward_control_inverts_the_model_away_from_turning_points() {
        // model ∘ forward control is the identity except where the branch changes
        // (k_f) and the one-step prediction of r(k+1) (≈ 3e-4 µm at 4 µm, 15 Hz).
        let trace = trace_case(Case::Forward(1), 4.0, 15.0).unwrap();
        let turns: Vec<usize> = (2..trace.len())
            .filter(|&k| {
                let d1 = trace[k - 1].u - trace[k - 2].u;
                let d0 = trace[k].u - trace[k - 1].u;
                (d0 >= 0.0) != (d1 >= 0.0)
            })
            .collect();
        assert!(turns.len() >= 10, "{}", turns.len());
        let mut checked = 0;
        for s in &trace[100..] {
            if turns.iter().all(|&t| s.k < t || s.k > t + 20) {
                assert!(s.error().abs() < 5e-4, "k {}: {}", s.k, s.error());
                checked += 1;
            }
        }
        assert!(checked > trace.len() / 3, "{checked}");
    }

    #[test]
    fn trace_matches_the_summary() {
        let trace = trace_case(Case::Forward(N_RHO), 4.0, 15.0).unwrap();
        let r = run_case(Case::Forward(N_RHO), 4.0, 15.0).unwrap();
        let start = (0.6 / TC).round() as usize;
        let max = trace[start..]
            .iter()
            .map(|s| s.error().abs())
            .fold(0.0, f64::max);
        assert_eq!(trace.len(), start + (2.0 / 15.0 / TC).round() as usize);
        assert!((max - r.max_abs_error).abs() < 1e-12, "{max} {r:?}");
    }

    #[test]
    fn table_has_every_printed_cell() {
        let rows = table_1().unwrap();
        assert_eq!(rows.len(), 6 * 7);
        assert_eq!(rows.iter().filter(|r| r.ours_um.is_some()).count(), 28);
        let pid25 = rows
            .iter()
            .find(|r| r.case == "PID Control" && r.frequency_hz == 25.0)
            .unwrap();
        assert_eq!(pid25.paper_um, 2.09);
        assert!(pid25.ours_um.unwrap() > 40.0);
    }
}
