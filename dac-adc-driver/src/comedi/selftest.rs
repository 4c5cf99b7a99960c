//! The comedi self-test: drives AO patterns and reads them back on AI through the
//! production [`ComediBackend::cycle`], cross-checks the calibrated conversions against
//! comedilib's own, and forces out-of-range readings to check they become faults.
//!
//! It needs AO channel k wired to AI channel k (the k-th entries of `ao_channels` and
//! `ai_channels`); the kernel's `comedi_test` driver is such a loopback in raw codes, so
//! there the AO and AI ranges must be the same.

use std::fmt;
use std::time::Instant;

use crate::backend::{Backend, BackendError};

use super::card::ComediBackend;
use super::convert::CalibrationSource;
use super::error::ComediError;
use super::settings::ComediSettings;

/// How strict the self-test is.
#[derive(Clone, Copy, Debug)]
pub struct SelftestOptions {
    /// Largest accepted |read − written| in volts; 2 LSB of the output plus 2 LSB of the
    /// input when `None` (right for a digital loopback; a wired card may need more).
    pub tolerance_volts: Option<f64>,
    /// Cycles timed at the end.
    pub timed_cycles: usize,
}

impl Default for SelftestOptions {
    fn default() -> Self {
        SelftestOptions {
            tolerance_volts: None,
            timed_cycles: 500,
        }
    }
}

/// The outcome of one check.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// Passed.
    Pass,
    /// Passed with a caveat the operator should read.
    Warn,
    /// Not applicable to this wiring (says why).
    Skip,
    /// Failed.
    Fail,
}

/// One named check and what it saw.
#[derive(Clone, Debug)]
pub struct Check {
    /// Short name.
    pub name: String,
    /// Outcome.
    pub status: Status,
    /// What was seen, with numbers.
    pub detail: String,
}

/// Everything the self-test did.
#[derive(Clone, Debug, Default)]
pub struct SelftestReport {
    /// The checks in the order run.
    pub checks: Vec<Check>,
    /// Cycle durations (µs): min, median, p99, max over the timed cycles.
    pub cycle_us: Option<[f64; 4]>,
}

impl SelftestReport {
    /// True when no check failed.
    pub fn passed(&self) -> bool {
        !self.checks.iter().any(|c| c.status == Status::Fail)
    }

    fn push(&mut self, name: impl Into<String>, ok: bool, detail: String) {
        self.checks.push(Check {
            name: name.into(),
            status: if ok { Status::Pass } else { Status::Fail },
            detail,
        });
    }
}

impl fmt::Display for SelftestReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for c in &self.checks {
            let tag = match c.status {
                Status::Pass => "ok  ",
                Status::Warn => "WARN",
                Status::Skip => "skip",
                Status::Fail => "FAIL",
            };
            writeln!(f, "[{tag}] {}: {}", c.name, c.detail)?;
        }
        if let Some([min, med, p99, max]) = self.cycle_us {
            writeln!(
                f,
                "cycle (one comedi_do_insnlist): min {min:.1} µs, median {med:.1} µs, p99 {p99:.1} µs, max {max:.1} µs"
            )?;
        }
        write!(
            f,
            "selftest {}",
            if self.passed() { "PASSED" } else { "FAILED" }
        )
    }
}

/// Opens the card with `settings` and runs every check; an error only when the card cannot
/// be opened at all (a failing check is in the report). Outputs are left at the safe values.
pub fn selftest(
    settings: &ComediSettings,
    opts: &SelftestOptions,
) -> Result<SelftestReport, ComediError> {
    let mut card = ComediBackend::open(settings)?;
    let mut r = SelftestReport::default();
    let info = card.info().clone();
    r.push(
        "open",
        true,
        format!(
            "{} driver {} board {}, AO subdevice {} ({} ch), AI subdevice {} ({} ch)",
            info.device,
            info.driver,
            info.board,
            info.ao_subdevice,
            info.outputs.len(),
            info.ai_subdevice,
            info.inputs.len()
        ),
    );
    let n_out = info.outputs.len();
    let n_in = info.inputs.len();
    let pairs = n_out.min(n_in);
    let mut out = vec![0.0; n_out];
    let mut inp = vec![0.0; n_in];
    let safe: Vec<f64> = (0..n_out).map(|i| settings.safe_volts_of(i)).collect();

    // The common span of each AO/AI pair, and its tolerance.
    let span = |k: usize| {
        let (o, i) = (&info.outputs[k].0, &info.inputs[k].0);
        (o.range.min.max(i.range.min), o.range.max.min(i.range.max))
    };
    let tol = |k: usize| {
        opts.tolerance_volts.unwrap_or_else(|| {
            let (o, i) = (&info.outputs[k].0, &info.inputs[k].0);
            2.0 * (o.range.max - o.range.min) / f64::from(o.maxdata)
                + 2.0 * (i.range.max - i.range.min) / f64::from(i.maxdata)
        })
    };

    // Calibration source of every channel.
    for (ch, conv) in &info.outputs {
        conversion_check(&mut r, "AO", ch.channel, &conv.source, ch);
    }
    for (ch, conv) in &info.inputs {
        conversion_check(&mut r, "AI", ch.channel, &conv.source, ch);
    }
    library_cross_check(&mut r, &card);

    // Safe values read back.
    let res = card.cycle(&safe, &mut inp);
    let worst = (0..pairs)
        .map(|k| (inp[k] - safe[k]).abs())
        .fold(0.0, f64::max);
    r.push(
        "safe values read back",
        res.is_ok() && (0..pairs).all(|k| (inp[k] - safe[k]).abs() <= tol(k)),
        format!(
            "wrote {safe:?} V, read {:?} V ({res:?}), worst error {:.3} mV",
            &inp[..pairs],
            worst * 1e3
        ),
    );

    // Patterns: the same fraction on every pair, then a different value on each pair so a
    // swapped channel map cannot pass.
    let mut patterns: Vec<Vec<f64>> = [0.02, 0.25, 0.5, 0.75, 0.98]
        .iter()
        .map(|f| {
            (0..n_out)
                .map(|k| {
                    if k < pairs {
                        lerp(span(k), *f)
                    } else {
                        safe[k]
                    }
                })
                .collect()
        })
        .collect();
    patterns.push(
        (0..n_out)
            .map(|k| {
                if k < pairs {
                    lerp(span(k), (k as f64 + 1.0) / (pairs as f64 + 1.0))
                } else {
                    safe[k]
                }
            })
            .collect(),
    );
    for (pi, pat) in patterns.iter().enumerate() {
        out.copy_from_slice(pat);
        let res = card.cycle(&out, &mut inp);
        let mut ok = res.is_ok();
        let mut worst = 0.0f64;
        for k in 0..pairs {
            let e = (inp[k] - out[k]).abs();
            worst = worst.max(e);
            ok &= e <= tol(k);
            ok &= Some(card.last_raw_output(k)) == info.outputs[k].1.to_raw(out[k]);
        }
        r.push(
            format!("pattern {pi}"),
            ok,
            format!(
                "wrote {:?} V, read {:?} V, raw out {:?} in {:?}, worst error {:.3} mV (tolerance {:.3} mV){}",
                round3(&out[..pairs]),
                round3(&inp[..pairs]),
                (0..pairs).map(|k| card.last_raw_output(k)).collect::<Vec<_>>(),
                (0..pairs).map(|k| card.last_raw_input(k)).collect::<Vec<_>>(),
                worst * 1e3,
                tol(0) * 1e3,
                res.err().map(|e| format!(", error: {e}")).unwrap_or_default()
            ),
        );
    }

    // Out of range: drive one pair past its output range at a time; the DAC code must clamp
    // and the saturated reading must come back as a fault on exactly that input.
    for k in 0..pairs {
        let (o, i) = (&info.outputs[k].0, &info.inputs[k].0);
        for (side, beyond, code) in [
            (
                "high",
                o.range.max + 0.1 * (o.range.max - o.range.min),
                o.maxdata,
            ),
            ("low", o.range.min - 0.1 * (o.range.max - o.range.min), 0),
        ] {
            let name = format!("out of range {side}, pair {k}");
            let reaches = if side == "high" {
                o.range.max >= i.range.max
            } else {
                o.range.min <= i.range.min
            };
            for (j, v) in out.iter_mut().enumerate() {
                *v = if j < pairs {
                    lerp(span(j), 0.5)
                } else {
                    safe[j]
                };
            }
            out[k] = beyond;
            let res = card.cycle(&out, &mut inp);
            let clamped = card.last_raw_output(k) == code;
            if !reaches {
                r.checks.push(Check {
                    name,
                    status: if clamped { Status::Skip } else { Status::Fail },
                    detail: format!(
                        "AO range [{}, {}] cannot drive AI range [{}, {}] out of range; DAC code {} (expected {code})",
                        o.range.min, o.range.max, i.range.min, i.range.max, card.last_raw_output(k)
                    ),
                });
                continue;
            }
            let fault_here =
                matches!(res, Err(BackendError::OutOfRange { channel }) if channel == k);
            r.push(
                name,
                clamped && fault_here && inp[k].is_nan(),
                format!(
                    "asked {beyond:.3} V: DAC code {} (expected {code}), ADC code {}, cycle gave {res:?}, input {}",
                    card.last_raw_output(k),
                    card.last_raw_input(k),
                    inp[k]
                ),
            );
        }
    }

    // Recovery: safe values, then a clean cycle.
    let ws = card.write_safe();
    let res = card.cycle(&safe, &mut inp);
    r.push(
        "write_safe and recovery",
        ws.is_ok() && res.is_ok() && (0..pairs).all(|k| (inp[k] - safe[k]).abs() <= tol(k)),
        format!(
            "write_safe {ws:?}, next cycle {res:?}, read {:?} V",
            round3(&inp[..pairs])
        ),
    );

    // Wrong channel count is refused, not run.
    let res = card.cycle(&out[..n_out - 1], &mut inp);
    r.push(
        "wrong output count refused",
        matches!(res, Err(BackendError::Device(_))),
        format!("{} outputs given for {n_out}: {res:?}", n_out - 1),
    );

    // Timestamps and timing through the same path.
    let mut durations = Vec::with_capacity(opts.timed_cycles);
    let mut stamp_ok = true;
    let mut stamp_detail = String::new();
    let clamped_before = card.stamps_clamped();
    for n in 0..opts.timed_cycles {
        for (j, v) in out.iter_mut().enumerate() {
            let phase = (n as f64 * 0.05 + j as f64).sin() * 0.5 + 0.5;
            *v = if j < pairs {
                lerp(span(j), 0.1 + 0.8 * phase)
            } else {
                safe[j]
            };
        }
        let before = mono_ns();
        let t0 = Instant::now();
        let res = card.cycle(&out, &mut inp);
        let dt = t0.elapsed();
        let after = mono_ns();
        durations.push(dt.as_secs_f64() * 1e6);
        match res {
            Ok(stamp) => {
                let s = stamp.sampled_ns as i128;
                if s < before || s > after {
                    stamp_ok = false;
                    stamp_detail = format!(
                        "cycle {n}: sampled at {s} ns, call ran {before}..{after} ns (CLOCK_MONOTONIC)"
                    );
                }
            }
            Err(e) => {
                stamp_ok = false;
                stamp_detail = format!("cycle {n}: {e}");
            }
        }
    }
    if !durations.is_empty() {
        // A GTOD decoded wrongly (fields swapped, wrong unit) lands outside nearly every
        // call; a clock step now and then (NTP, or a VM's clocksource settling) only once.
        let clamped = card.stamps_clamped() - clamped_before;
        let status = if !stamp_ok || clamped * 10 > opts.timed_cycles as u64 {
            Status::Fail
        } else if clamped > 0 {
            Status::Warn
        } else {
            Status::Pass
        };
        r.checks.push(Check {
            name: format!("{} timed cycles with GTOD stamps", opts.timed_cycles),
            status,
            detail: if stamp_ok {
                format!("every stamp within its call; {clamped} GTOD readings disagreed with CLOCK_MONOTONIC by more than the call and were clamped")
            } else {
                stamp_detail
            },
        });
        durations.sort_by(f64::total_cmp);
        let q = |p: f64| durations[((durations.len() - 1) as f64 * p).round() as usize];
        r.cycle_us = Some([q(0.0), q(0.5), q(0.99), q(1.0)]);
    }
    let _ = card.write_safe();
    Ok(r)
}

fn lerp((lo, hi): (f64, f64), f: f64) -> f64 {
    lo + (hi - lo) * f
}

fn round3(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| (x * 1e4).round() / 1e4).collect()
}

fn mono_ns() -> i128 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid output pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    i128::from(ts.tv_sec) * 1_000_000_000 + i128::from(ts.tv_nsec)
}

fn conversion_check(
    r: &mut SelftestReport,
    dir: &str,
    channel: u32,
    source: &CalibrationSource,
    ch: &super::card::ChannelInfo,
) {
    r.checks.push(Check {
        name: format!("{dir} channel {channel} conversion"),
        status: match source {
            CalibrationSource::Uncalibrated(_) => Status::Warn,
            _ => Status::Pass,
        },
        detail: format!(
            "range {} [{}, {}] V, maxdata {}, {source}",
            ch.range_index, ch.range.min, ch.range.max, ch.maxdata
        ),
    });
}

/// The polynomials evaluated here must agree with comedilib's `comedi_to_physical` /
/// `comedi_from_physical`, and hardcal ones with the linear `comedi_to_phys` /
/// `comedi_from_phys`: that checks the bindings on the device's real conversions.
fn library_cross_check(r: &mut SelftestReport, card: &ComediBackend) {
    let lib = card.device().lib();
    let info = card.info();
    let mut worst_in = 0.0f64;
    let mut worst_lin = 0.0f64;
    let mut code_mismatch = Vec::new();
    for (ch, conv) in &info.inputs {
        let p = conv.poly.to_ffi();
        for raw in [1, conv.maxdata / 3, conv.maxdata / 2, conv.maxdata - 1] {
            // SAFETY: valid polynomial and range pointers.
            let (c, lin) = unsafe {
                (
                    (lib.comedi_to_physical)(raw, &p),
                    (lib.comedi_to_phys)(raw, &ch.range, ch.maxdata),
                )
            };
            let ours = conv.to_volts(raw).unwrap_or(f64::NAN);
            worst_in = worst_in.max((ours - c).abs());
            if conv.source == CalibrationSource::Hardcal {
                worst_lin = worst_lin.max((ours - lin).abs());
            }
        }
    }
    for (ch, conv) in &info.outputs {
        let p = conv.poly.to_ffi();
        for f in [0.01, 0.3, 0.5, 0.77, 0.99] {
            let v = ch.range.min + f * (ch.range.max - ch.range.min);
            // SAFETY: valid polynomial and range pointers.
            let (c, lin) = unsafe {
                (
                    (lib.comedi_from_physical)(v, &p),
                    (lib.comedi_from_phys)(v, &ch.range, ch.maxdata),
                )
            };
            let ours = conv.to_raw(v);
            // comedi_from_phys rounds halves up, comedi_from_physical (which we follow) to
            // even: one code apart at exact halves.
            let lin_ok = ours.is_some_and(|o| o.abs_diff(lin) <= 1);
            if ours != Some(c) || (conv.source == CalibrationSource::Hardcal && !lin_ok) {
                code_mismatch.push((ch.channel, v, ours, c, lin));
            }
        }
    }
    let ok = worst_in < 1e-9 && worst_lin < 1e-9 && code_mismatch.is_empty();
    r.push(
        "conversions agree with comedilib",
        ok,
        format!(
            "inputs: worst |ours − comedi_to_physical| {worst_in:.2e} V, hardcal vs comedi_to_phys {worst_lin:.2e} V; outputs: {} code mismatches {code_mismatch:?}",
            code_mismatch.len()
        ),
    );
}
