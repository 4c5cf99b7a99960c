//! `hil identify RUN…`: a stage's model from recorded excitation runs.
//!
//! A run whose reference is a quasi-static loop (`triangles`, `triangle`, `sine`,
//! `sawtooth`, `file`) gives the Prandtl–Ishlinskii hysteresis; a `stepped-sine`, `chirp`,
//! `prbs` or `multisine` run, or a `hil freqresp` CSV, gives the linear dynamics. When both
//! are given, the dynamics are fitted from the identified hysteresis' output to `y`, so
//! they carry the stage's linear part alone (unit DC gain for a stage like the
//! Nano-OP65). Writes the model as TOML fragments (`inverse.toml` for a controller,
//! `plant.toml` for the simulator), the overlay plots and a report.
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use hil_control::hysteresis::ThresholdConvention;
use hil_identify::bouc_wen::{fit_bouc_wen, simulate, BoucWenFit};
use hil_identify::frf::{remove_zero_order_hold, FrfPoint};
use hil_identify::pi::{fit_pi, PiFit, PiFitOptions, Thresholds};
use hil_identify::tf::{fit_tf, TfFit};
use hil_plot::{Axis, Chart, Series};

use crate::freqresp::{bode, csv, describe, load_run, read_csv, reference_kind, response};

/// Arguments of `hil identify`.
#[derive(clap::Args, Debug)]
pub struct IdentifyArgs {
    /// Run directories (and `hil freqresp` CSV files) to identify from.
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
    /// Number of plays, thresholds spread evenly over the input's largest swing.
    #[arg(long, default_value_t = 5, conflicts_with = "thresholds")]
    pub plays: usize,
    /// The plays' thresholds instead, comma-separated, from 0, increasing.
    #[arg(long, value_delimiter = ',')]
    pub thresholds: Option<Vec<f64>>,
    /// How a threshold maps to a play: `full-width` (the dissertation's chapter 3 reading,
    /// the simulator's default) or `half-width`.
    #[arg(long, default_value = "full-width", value_parser = ["full-width", "half-width"])]
    pub convention: String,
    /// The hysteresis model: `pi` (Prandtl–Ishlinskii, for the inverse) or `bouc-wen`
    /// (Chen et al.'s (1)–(2), for a bimorph plant).
    #[arg(long, default_value = "pi", value_parser = ["pi", "bouc-wen"])]
    pub hysteresis: String,
    /// With `bouc-wen`: the stiffness k written to the plant, N/m. A displacement record
    /// fixes only k/m and b/m, so m and b follow from it.
    #[arg(long, default_value_t = hil_control::bouc_wen::BimorphParams::CHEN.k)]
    pub stiffness: f64,
    /// Poles of the linear model.
    #[arg(long, default_value_t = 2)]
    pub poles: usize,
    /// Zeros of the linear model (fewer than poles).
    #[arg(long, default_value_t = 0)]
    pub zeros: usize,
    /// Fit the dynamics only up to this frequency, Hz.
    #[arg(long)]
    pub max_frequency: Option<f64>,
    /// Leave out response points below this coherence.
    #[arg(long, default_value_t = 0.9)]
    pub min_coherence: f64,
    /// Samples by which y lags u (1: the daemon measures before it actuates).
    #[arg(long, default_value_t = 1)]
    pub delay: usize,
    /// Output directory.
    #[arg(long, default_value = "identified")]
    pub out: PathBuf,
}

/// What `hil identify` found.
pub struct Identified {
    /// The PI hysteresis, if a loop run was given.
    pub hysteresis: Option<PiFit>,
    /// The Bouc–Wen hysteresis, if asked for and a loop run was given.
    pub bouc_wen: Option<BoucWenFit>,
    /// The dynamics, if response data were given.
    pub dynamics: Option<TfFit>,
    /// The measured points the dynamics were fitted to.
    pub points: Vec<FrfPoint>,
}

fn is_loop(kind: &str) -> bool {
    matches!(
        kind,
        "triangles" | "triangle" | "sine" | "sawtooth" | "file"
    )
}

/// Numbers for the printed summary: four decimals at most (trailing zeros dropped), or
/// five significant digits in e-notation below 1e-3. The files written beside it keep
/// every digit.
fn list(xs: &[f64]) -> String {
    let items: Vec<String> = xs.iter().map(|&x| short(x)).collect();
    format!("[{}]", items.join(", "))
}

fn short(x: f64) -> String {
    if x != 0.0 && x.abs() < 1e-3 {
        return format!("{x:.4e}");
    }
    let s = format!("{x:.4}");
    let s = s.trim_end_matches('0');
    if s.ends_with('.') {
        format!("{s}0")
    } else {
        s.to_owned()
    }
}

fn convention_name(c: ThresholdConvention) -> &'static str {
    match c {
        ThresholdConvention::FullWidth => "full-width",
        ThresholdConvention::HalfWidth => "half-width",
    }
}

/// The `inverse = { … }` line a controller takes.
pub fn inverse_fragment(fit: &PiFit) -> String {
    format!(
        "inverse = {{ thresholds = {}, weights = {}, convention = \"{}\" }}",
        list(&fit.thresholds),
        list(&fit.weights),
        convention_name(fit.convention)
    )
}

/// Identifies, writes nothing.
pub fn identify_runs(args: &IdentifyArgs) -> Result<Identified> {
    let convention = if args.convention == "half-width" {
        ThresholdConvention::HalfWidth
    } else {
        ThresholdConvention::FullWidth
    };
    let mut loops = Vec::new();
    let mut others = Vec::new();
    for path in &args.runs {
        if path.is_file() {
            others.push((path.clone(), None));
            continue;
        }
        let rec = load_run(path)?;
        let kind = reference_kind(&rec.reference);
        if rec.controller != "open-loop" {
            eprintln!(
                "hil identify: {} ran a {} controller, not open-loop: u is what the controller commanded, identified as the stage's input",
                path.display(),
                rec.controller
            );
        }
        if is_loop(&kind) {
            loops.push((path.clone(), rec));
        } else {
            others.push((path.clone(), Some(rec)));
        }
    }
    if loops.len() > 1 {
        bail!(
            "identify: {} quasi-static loop runs given ({}); give one",
            loops.len(),
            loops
                .iter()
                .map(|(p, _)| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let bouc_wen = match (loops.first(), args.hysteresis.as_str()) {
        (Some((path, rec)), "bouc-wen") => Some(
            fit_bouc_wen(&rec.u, &rec.y, args.delay).with_context(|| path.display().to_string())?,
        ),
        _ => None,
    };
    let hysteresis = match loops.first() {
        Some(_) if bouc_wen.is_some() => None,
        Some((path, rec)) => {
            let opts = PiFitOptions {
                thresholds: match &args.thresholds {
                    Some(r) => Thresholds::Given(r.clone()),
                    None => Thresholds::Spread(args.plays),
                },
                convention,
                delay: args.delay,
                fit_offset: true,
            };
            Some(fit_pi(&rec.u, &rec.y, &opts).with_context(|| path.display().to_string())?)
        }
        None => None,
    };
    let mut points = Vec::new();
    for (path, rec) in &others {
        let mut pts = match rec {
            None => {
                if hysteresis.is_some() || bouc_wen.is_some() {
                    eprintln!(
                        "hil identify: {}: a response file is used as measured (u → y, the hysteresis' small-signal gain included); give the run directory to fit the linear part alone",
                        path.display()
                    );
                }
                read_csv(path)?
            }
            Some(rec) => {
                let input: Vec<f64> = match (&hysteresis, &bouc_wen) {
                    (Some(h), _) => {
                        let mut op = h.operator()?;
                        rec.u.iter().map(|&v| op.apply(v)).collect()
                    }
                    (None, Some(b)) => simulate(&rec.u, b.d, b.alpha, b.beta, b.gamma),
                    (None, None) => rec.u.clone(),
                };
                let pts =
                    response(rec, &input, None).with_context(|| path.display().to_string())?;
                remove_zero_order_hold(&pts, rec.rate)
            }
        };
        let before = pts.len();
        pts.retain(|p| {
            p.coherence >= args.min_coherence && args.max_frequency.is_none_or(|f| p.frequency <= f)
        });
        if pts.len() < before {
            eprintln!(
                "hil identify: {}: {} of {before} points kept (coherence >= {}{})",
                path.display(),
                pts.len(),
                args.min_coherence,
                args.max_frequency
                    .map_or(String::new(), |f| format!(", up to {f} Hz"))
            );
        }
        points.extend(pts);
    }
    points.sort_by(|a, b| a.frequency.total_cmp(&b.frequency));
    let dynamics = if others.is_empty() {
        None
    } else {
        Some(fit_tf(&points, args.poles, args.zeros)?)
    };
    if hysteresis.is_none() && bouc_wen.is_none() && dynamics.is_none() {
        bail!("identify: nothing to identify");
    }
    // Refuses a model the controllers could not use, rather than writing it.
    if let Some(h) = &hysteresis {
        h.operator()?;
    }
    Ok(Identified {
        hysteresis,
        bouc_wen,
        dynamics,
        points,
    })
}

fn loop_plots(out: &Path, fit: &PiFit) -> Result<Vec<PathBuf>> {
    let every = (fit.input.len() / 4000).max(1);
    let pick = |xs: &[f64]| xs.iter().step_by(every).copied().collect::<Vec<f64>>();
    let u = pick(&fit.input);
    let chart = Chart::new(
        "Hysteresis loop: measured and identified",
        Axis::linear("input u"),
        Axis::linear("output y"),
    )
    .with(Series::line("measured", u.clone(), pick(&fit.measured)))
    .with(Series::line("model", u, pick(&fit.model)));
    let mut files = chart.write(&out.join("loop"))?.to_vec();
    let resid: Vec<f64> = fit
        .measured
        .iter()
        .zip(&fit.model)
        .map(|(y, m)| y - m)
        .collect();
    let k: Vec<f64> = (0..resid.len()).step_by(every).map(|k| k as f64).collect();
    let top = resid.iter().fold(0.0f64, |m, r| m.max(r.abs())).max(1e-12);
    let chart = Chart::new(
        "Hysteresis fit residual",
        Axis::linear("sample"),
        Axis::linear("y − model").range(-1.05 * top, 1.05 * top),
    )
    .with(Series::points("residual", k, pick(&resid)));
    files.extend(chart.write(&out.join("loop-residual"))?);
    Ok(files)
}

/// Runs `hil identify`.
pub fn identify(args: IdentifyArgs) -> Result<i32> {
    let found = identify_runs(&args)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut files = Vec::new();
    let sources: Vec<String> = args.runs.iter().map(|p| p.display().to_string()).collect();
    let mut report = format!("# Identified model\n\nFrom: {}\n\n", sources.join(", "));
    let mut plant = format!(
        "# The stage's dynamics identified by hil identify from {}: a [plant] table for the\n# simulator's configuration.\n",
        sources.join(", ")
    );
    if let Some(h) = &found.hysteresis {
        let line = inverse_fragment(h);
        let path = args.out.join("inverse.toml");
        std::fs::write(
            &path,
            format!(
                "# The hysteresis identified by hil identify: put this line in an experiment's\n# [controller] table (pi-ff, pid, linear, h-infinity, smc, open-loop).\n{line}\n"
            ),
        )?;
        files.push(path);
        println!(
            "hysteresis: {} plays, rms residual {:.4}, max {:.4} (output units), offset {:.4}",
            h.weights.len(),
            h.rms_residual,
            h.max_abs_residual,
            h.offset
        );
        println!("  thresholds {}", list(&h.thresholds));
        println!("  weights    {}", list(&h.weights));
        if !h.clamped.is_empty() {
            println!(
                "  weights {:?} held at 0 by the invertibility constraint",
                h.clamped
            );
        }
        let _ = write!(
            report,
            "## Hysteresis (Prandtl–Ishlinskii, {})\n\n| play | threshold | weight |\n|---:|---:|---:|\n",
            convention_name(h.convention)
        );
        for (i, (r, w)) in h.thresholds.iter().zip(&h.weights).enumerate() {
            let _ = writeln!(report, "| {i} | {r:.4} | {w:.4} |");
        }
        let _ = write!(
            report,
            "\nOffset {:.4}; residual RMS {:.4}, max {:.4}; {} input reversals, largest swing {:.3}.\n\n`{line}`\n\n![loop](loop.png)\n![residual](loop-residual.png)\n\n",
            h.offset, h.rms_residual, h.max_abs_residual, h.reversals, h.swing
        );
        files.extend(loop_plots(&args.out, h)?);
        let _ = writeln!(
            plant,
            "# The play operator identified from the loop run (offset {:.4} left out): with a\n# dynamics run too, it comes ahead of the dynamics as `hysteresis`.",
            h.offset
        );
    }
    if let Some(b) = &found.bouc_wen {
        println!(
            "Bouc-Wen: d = {:.5e}, alpha = {:.5}, beta = {:.5e}, gamma = {:.5e}, offset {:.3e}, rms residual {:.3e}",
            b.d, b.alpha, b.beta, b.gamma, b.offset, b.rms_residual
        );
        let _ = write!(
            report,
            "## Hysteresis (Bouc–Wen, Chen et al. (1)–(2))\n\nd = {:.5e}, α = {:.5}, β = {:.5e}, γ = {:.5e}; offset {:.3e}; residual RMS {:.3e}.\n\n![loop](loop.png)\n![residual](loop-residual.png)\n\n",
            b.d, b.alpha, b.beta, b.gamma, b.offset, b.rms_residual
        );
        let as_pi = PiFit {
            thresholds: vec![],
            weights: vec![],
            convention: ThresholdConvention::FullWidth,
            offset: b.offset,
            rms_residual: b.rms_residual,
            max_abs_residual: 0.0,
            swing: 0.0,
            reversals: 0,
            clamped: vec![],
            input: b.input.clone(),
            measured: b.measured.clone(),
            model: b.model.clone(),
        };
        files.extend(loop_plots(&args.out, &as_pi)?);
        let mut table = format!(
            "[plant]\nkind = \"bimorph\"\nd = {:?}\nalpha = {:?}\nbeta = {:?}\ngamma = {:?}\n",
            b.d, b.alpha, b.beta, b.gamma
        );
        if let Some(dy) = found.dynamics.as_ref().filter(|d| d.den.len() == 3) {
            // y/u_static = (k/m) / (s² + (b/m) s + k/m): the stiffness fixes the rest.
            let m = args.stiffness / dy.den[2];
            let _ = write!(
                table,
                "m = {:?}\nb = {:?}\nk = {:?}\n",
                m,
                dy.den[1] * m,
                args.stiffness
            );
        }
        plant = format!(
            "# The stage identified by hil identify from {}: a [plant] table for the\n# simulator's configuration.\n{table}",
            sources.join(", ")
        );
        if found.dynamics.is_none() {
            let path = args.out.join("plant.toml");
            std::fs::write(&path, &plant)?;
            files.push(path);
        }
    }
    if let Some(d) = &found.dynamics {
        if found.bouc_wen.is_none() {
            let _ = writeln!(
                plant,
                "[plant]\nkind = \"linear-tf\"\nnum = {}\nden = {}",
                list(&d.num),
                list(&d.den)
            );
            // With a loop run too, the dynamics were fitted from the identified operator's
            // output: the whole stage is that operator, then these dynamics.
            if let Some(h) = &found.hysteresis {
                let _ = writeln!(
                    plant,
                    "{}",
                    inverse_fragment(h).replacen("inverse = ", "hysteresis = ", 1)
                );
            }
        }
        let path = args.out.join("plant.toml");
        std::fs::write(&path, &plant)?;
        files.push(path);
        println!(
            "dynamics: num {} / den {}, DC gain {:.4}",
            list(&d.num),
            list(&d.den),
            d.dc_gain()
        );
        if d.den.len() == 3 {
            println!("  a1 = {:.4e}, a0 = {:.4e}", d.den[1], d.den[2]);
        }
        println!(
            "  fit over {} points: magnitude RMS {:.3} dB, max {:.3} dB, phase max {:.2}°",
            d.points, d.rms_error_db, d.max_error_db, d.max_error_deg
        );
        println!("  measured: {}", describe(&found.points));
        // The model on a dense grid, so its curve is smooth between measured points.
        let (f0, f1) = (
            found.points.first().map_or(1.0, |p| p.frequency),
            found.points.last().map_or(1.0, |p| p.frequency),
        );
        let model: Vec<FrfPoint> = (0..400)
            .map(|i| {
                let f = f0 * (f1 / f0).powf(i as f64 / 399.0);
                FrfPoint {
                    frequency: f,
                    h: d.response(f),
                    magnitude_ci_db: f64::NAN,
                    phase_ci_deg: f64::NAN,
                    coherence: 1.0,
                }
            })
            .collect();
        let csv_path = args.out.join("response.csv");
        std::fs::write(&csv_path, csv(&found.points))?;
        files.push(csv_path);
        files.extend(bode(
            &args.out.join("bode-fit"),
            "Dynamics: measured and fitted",
            &found.points,
            Some(("fitted model", &model)),
        )?);
        let _ = write!(
            report,
            "## Dynamics ({} poles, {} zeros)\n\nnum = {}, den = {} (descending powers of s), DC gain {:.4}.\n\nFit over {} points: magnitude RMS {:.3} dB, max {:.3} dB; phase max {:.2}°.\n\n{}\n\n![magnitude](bode-fit-magnitude.png)\n![phase](bode-fit-phase.png)\n",
            args.poles,
            args.zeros,
            list(&d.num),
            list(&d.den),
            d.dc_gain(),
            d.points,
            d.rms_error_db,
            d.max_error_db,
            d.max_error_deg,
            describe(&found.points)
        );
    }
    let rp = args.out.join("identify.md");
    std::fs::write(&rp, report)?;
    files.push(rp);
    for f in files {
        eprintln!("wrote {}", f.display());
    }
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_summary_prints_four_decimals_at_most() {
        assert_eq!(
            list(&[
                5.884680320747407,
                0.0,
                0.63,
                171518478.73019442,
                8.2e-7,
                -2.5
            ]),
            "[5.8847, 0.0, 0.63, 171518478.7302, 8.2000e-7, -2.5]"
        );
    }
}
