//! Table I of Hwang et al.: maximum tracking error (µm) for `r = 36 sin(2π f t)` µm,
//! rerun on the identified model (which stands in for the stage here).

use super::dvsc::DvscParams;
use super::forward::{ForwardParams, HwangForward};
use super::ivsc::Ivsc;
use super::model::{ModelParams, TC};
use super::plant::{p246, P246Options};
use crate::error::ParamError;
use crate::metrics::MetricsAccumulator;
use crate::pid::{Pid, PidParams};
use crate::reference::Reference;
use crate::{Controller, CycleInput, Plant};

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

/// Default `n_ρ` of the forward control: not printed ("a large integer"); ours.
pub const N_RHO: u32 = 20;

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
    let model = ModelParams::appendix_b();
    let mut plant = p246(&P246Options::default(), TC)?;
    let mut ctrl: Box<dyn Controller> = match case {
        Case::OpenLoop => Box::new(OpenLoop),
        Case::Pid => Box::new(Pid::new(PidParams::hwang_52e(), TC, None)?),
        Case::Forward(n) => Box::new(HwangForward::new(model, ForwardParams::new(n)?, TC)?),
        Case::Ivsc(n) => Box::new(Ivsc::new(
            model,
            ForwardParams::new(n)?,
            DvscParams::section_v(),
            TC,
        )?),
    };
    let r = Reference::sine(amplitude, frequency, 0.0, 0.0)?;
    let settle = f64::max(0.6, 3.0 / frequency);
    let start = (settle / TC).round() as usize;
    let n = start + (2.0 / frequency / TC).round() as usize;
    let mut acc = MetricsAccumulator::default();
    let mut peak_y: f64 = 0.0;
    for k in 0..n {
        let t = k as f64 * TC;
        let rs = r.eval(t);
        let y = plant.measure();
        if !(y.abs() <= DIVERGED) {
            return Ok(CaseResult {
                max_abs_error: f64::INFINITY,
                peak_abs_u: f64::INFINITY,
                peak_abs_y: y.abs(),
                diverged: true,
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
        plant.step(u);
    }
    let m = acc.finish();
    Ok(CaseResult {
        max_abs_error: m.max_abs_error,
        peak_abs_u: m.peak_abs_u,
        peak_abs_y: peak_y,
        diverged: false,
    })
}

fn note(r: &CaseResult) -> String {
    if r.diverged {
        format!("diverged: |y| passed {DIVERGED} µm")
    } else {
        format!(
            "peak |y| {:.2} µm of 36, peak |u| {:.1} µm",
            r.peak_abs_y, r.peak_abs_u
        )
    }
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
                note: note(&r),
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
