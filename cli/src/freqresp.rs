//! `hil freqresp`: runs a stepped-sine or broadband experiment (on the rig, or in lockstep
//! against an in-process simulator) or reads a recorded run, and writes the frequency
//! response as CSV and Bode plots with the resonance and the −3 dB bandwidth marked.
//!
//! Also home of what `hil identify` shares with it: loading a run's recording and turning
//! a record into a frequency response.
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use anyhow::{bail, Context, Result};
use hil_control::excitation::Excitation;
use hil_control::reference::Waveform;
use hil_control::spec::ReferenceSpec;
use hil_daemon::cycle::{run, EndReason, Monotonic, Observer, RunControl};
use hil_daemon::experiment::Experiment;
use hil_daemon::summary::RunSummary;
use hil_exchange::Loopback;
use hil_identify::frf::{
    bandwidth_3db, remove_zero_order_hold, resonance, stepped_sine, unwrapped_phase_deg, welch,
    FrfPoint, SineWindow,
};
use hil_plant_sim::{SimConfig, Simulator};
use hil_plot::{Axis, Chart, Series};
use hil_recorder::{read_npy, NPY_FILE};
use shm_schema::Telemetry;

/// Arguments of `hil freqresp`.
#[derive(clap::Args, Debug)]
pub struct FreqrespArgs {
    /// Experiment to run (a `stepped-sine`, `chirp`, `prbs`, `multisine` or `sine`
    /// reference), on the rig unless `--sim` is given.
    #[arg(required_unless_present = "from")]
    pub experiment: Option<PathBuf>,
    /// Run against this simulator configuration in lockstep inside this process instead
    /// of on the rig.
    #[arg(long, value_name = "SIM_TOML", requires = "experiment")]
    pub sim: Option<PathBuf>,
    /// Analyse this recorded run directory instead of running anything.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = ["experiment", "sim"])]
    pub from: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "freqresp")]
    pub out: PathBuf,
    /// The input column: `u` (the actuator command: the stage's response) or `r` (the
    /// reference: a closed loop's response).
    #[arg(long, default_value = "u", value_parser = ["u", "r"])]
    pub input: String,
    /// Keep the sample-and-hold in the response (by default its half-period delay and
    /// sinc are removed, so the result compares with the continuous-time stage).
    #[arg(long)]
    pub keep_hold: bool,
    /// Welch segment length for broadband records, samples (a power of two).
    #[arg(long)]
    pub segment: Option<usize>,
    /// Leave out points below this coherence (where the input had too little energy to
    /// say anything): they would otherwise make noise peaks look like resonances.
    #[arg(long, default_value_t = 0.9)]
    pub min_coherence: f64,
}

/// A run's columns, one value per cycle, and what produced them.
pub struct Recording {
    /// Experiment name.
    pub name: String,
    /// Sample rate, Hz.
    pub rate: f64,
    /// The reference as written.
    pub reference: ReferenceSpec,
    /// The controller kind.
    pub controller: String,
    /// Reference.
    pub r: Vec<f64>,
    /// Measured output.
    pub y: Vec<f64>,
    /// Actuator command.
    pub u: Vec<f64>,
}

/// Every record, kept in preallocated columns so the cycle never reallocates.
struct Columns {
    r: Vec<f64>,
    y: Vec<f64>,
    u: Vec<f64>,
}

impl Observer for Columns {
    #[inline]
    fn record(&mut self, rec: &Telemetry) {
        if self.r.len() < self.r.capacity() {
            self.r.push(rec.r);
            self.y.push(rec.y);
            self.u.push(rec.u);
        }
    }
}

fn controller_kind(exp: &Experiment) -> String {
    serde_json::to_value(&exp.file.controller)
        .ok()
        .and_then(|v| v["kind"].as_str().map(str::to_owned))
        .unwrap_or_else(|| "?".into())
}

/// Refuses a reference the run's rate cannot carry, naming the field.
pub fn check_reference(exp: &Experiment, origin: &str) -> Result<()> {
    exp.file
        .reference
        .build_for(exp.file.rate_hz, exp.file.duration_s)
        .map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
    Ok(())
}

/// Runs `experiment` through the daemon's own cycle in lockstep against the simulator
/// configured by `sim`, inside this process.
pub fn run_in_process(experiment: &Path, sim: &Path) -> Result<Recording> {
    let origin = experiment.display().to_string();
    let text = hil_daemon::experiment::read_experiment_file(experiment)?;
    let exp = Experiment::parse(&text, &origin)?;
    check_reference(&exp, &origin)?;
    let sim_text =
        std::fs::read_to_string(sim).with_context(|| format!("reading {}", sim.display()))?;
    let cfg = SimConfig::parse(&sim_text, &sim.display().to_string())?;
    let mut port = Loopback::new(Simulator::new(cfg), hil_rt::monotonic_ns);
    let mut prep = exp.prepare()?;
    let n = exp.cycles as usize;
    let mut cols = Columns {
        r: Vec::with_capacity(n),
        y: Vec::with_capacity(n),
        u: Vec::with_capacity(n),
    };
    let out = run(
        &mut port,
        &mut prep,
        &mut cols,
        &RunControl::default(),
        &AtomicBool::new(false),
        &Monotonic,
    );
    if out.end != EndReason::Completed {
        bail!("{origin}: the run ended {:?}", out.end);
    }
    Ok(Recording {
        name: exp.file.name.clone(),
        rate: exp.file.rate_hz,
        controller: controller_kind(&exp),
        reference: exp.file.reference.clone(),
        r: cols.r,
        y: cols.y,
        u: cols.u,
    })
}

/// Loads a run directory: its experiment from `summary.json`, every cycle from
/// `telemetry.npy`. A recording with gaps is refused: identification needs every sample.
pub fn load_run(dir: &Path) -> Result<Recording> {
    let sp = dir.join("summary.json");
    let text = std::fs::read_to_string(&sp)
        .with_context(|| format!("{}: not a run directory (no summary.json)", dir.display()))?;
    let summary: RunSummary =
        serde_json::from_str(&text).with_context(|| format!("reading {}", sp.display()))?;
    let exp = Experiment::parse(&summary.experiment_text, &sp.display().to_string())?;
    let npy = dir.join(NPY_FILE);
    if !npy.exists() {
        bail!(
            "{}: no {NPY_FILE}: the run was not recorded, so there is nothing to identify",
            dir.display()
        );
    }
    let records = read_npy(&npy)?;
    if records.is_empty() {
        bail!("{}: the recording is empty", dir.display());
    }
    let gaps = records
        .windows(2)
        .filter(|w| w[1].seq != w[0].seq + 1)
        .count();
    if gaps > 0 || records[0].seq != 0 {
        bail!(
            "{}: the recording has {gaps} gaps in its cycle numbers (lost records or skipped cycles); identification needs every sample: rerun it (lockstep never skips)",
            dir.display()
        );
    }
    Ok(Recording {
        name: exp.file.name.clone(),
        rate: exp.file.rate_hz,
        controller: controller_kind(&exp),
        reference: exp.file.reference.clone(),
        r: records.iter().map(|r| r.r).collect(),
        y: records.iter().map(|r| r.y).collect(),
        u: records.iter().map(|r| r.u).collect(),
    })
}

/// The frequency response `input → y` of a recording: one point per stepped-sine
/// frequency (or the sine's), else Welch's estimate for broadband references.
pub fn response(rec: &Recording, input: &[f64], segment: Option<usize>) -> Result<Vec<FrfPoint>> {
    let reference = rec
        .reference
        .build()
        .map_err(|e| anyhow::anyhow!("{}: {e}", rec.name))?;
    let n = input.len();
    let pts = match reference.waveform() {
        Waveform::Excitation(Excitation::SteppedSine { segments, .. }) => {
            let windows: Vec<SineWindow> = segments
                .iter()
                .map(|s| SineWindow {
                    frequency: s.frequency,
                    from: (s.measure_from * rec.rate).ceil() as usize,
                    to: ((s.end * rec.rate).floor() as usize).min(n),
                })
                .filter(|w| w.to > w.from)
                .collect();
            if windows.len() < segments.len() {
                bail!(
                    "{}: the record ends at {:.3} s, before the stepped sine's last frequency ({} Hz, until {:.3} s): lengthen duration_s",
                    rec.name,
                    n as f64 / rec.rate,
                    segments.last().map_or(0.0, |s| s.frequency),
                    segments.last().map_or(0.0, |s| s.end)
                );
            }
            stepped_sine(input, &rec.y, rec.rate, &windows)?
        }
        Waveform::Sine => {
            // One frequency: the record after its first tenth, whole periods.
            let f = reference.frequency();
            let per = rec.rate / f;
            let from = n / 10;
            let periods = ((n - from) as f64 / per).floor();
            let to = from + (periods * per).floor() as usize;
            stepped_sine(
                input,
                &rec.y,
                rec.rate,
                &[SineWindow {
                    frequency: f,
                    from,
                    to,
                }],
            )?
        }
        Waveform::Excitation(
            Excitation::Chirp { .. }
            | Excitation::Prbs { .. }
            | Excitation::Sines(_)
            | Excitation::Step { .. }
            | Excitation::Samples { .. },
        )
        | Waveform::SumOfSines(_) => {
            let seg = match segment {
                Some(s) => s,
                None => {
                    let mut s = 256usize;
                    while s * 2 <= n / 8 && s < 65536 {
                        s *= 2;
                    }
                    s
                }
            };
            welch(input, &rec.y, rec.rate, seg)?
        }
        _ => bail!(
            "{}: a {} reference is no frequency-response excitation; use stepped-sine, sine, chirp, prbs or multisine",
            rec.name,
            reference_kind(&rec.reference)
        ),
    };
    Ok(pts)
}

/// The reference's `kind` as written.
pub fn reference_kind(spec: &ReferenceSpec) -> String {
    serde_json::to_value(spec)
        .ok()
        .and_then(|v| v["kind"].as_str().map(str::to_owned))
        .unwrap_or_else(|| "?".into())
}

/// The response as CSV: frequency, magnitude, unwrapped phase, their 95 % bands,
/// coherence.
pub fn csv(points: &[FrfPoint]) -> String {
    let phase = unwrapped_phase_deg(points);
    let mut s = String::from(
        "frequency_hz,magnitude_db,phase_deg,magnitude_ci_db,phase_ci_deg,coherence\n",
    );
    for (p, ph) in points.iter().zip(phase) {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{}",
            p.frequency,
            p.magnitude_db(),
            ph,
            p.magnitude_ci_db,
            p.phase_ci_deg,
            p.coherence
        );
    }
    s
}

/// Reads a `hil freqresp` CSV back.
pub fn read_csv(path: &Path) -> Result<Vec<FrfPoint>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let v: Vec<f64> = line
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .with_context(|| format!("{}: line {}: not numbers", path.display(), i + 1))?;
        if v.len() != 6 {
            bail!(
                "{}: line {}: {} columns, a hil freqresp CSV has 6",
                path.display(),
                i + 1,
                v.len()
            );
        }
        out.push(FrfPoint {
            frequency: v[0],
            h: nalgebra::Complex::from_polar(10f64.powf(v[1] / 20.0), v[2].to_radians()),
            magnitude_ci_db: v[3],
            phase_ci_deg: v[4],
            coherence: v[5],
        });
    }
    Ok(out)
}

/// Bode plots (`<stem>-magnitude` and `<stem>-phase`, PNG and SVG) of `measured`, with
/// `model` overlaid when given, the resonance and the −3 dB bandwidth marked.
pub fn bode(
    stem: &Path,
    title: &str,
    measured: &[FrfPoint],
    model: Option<(&str, &[FrfPoint])>,
) -> Result<Vec<PathBuf>> {
    let f: Vec<f64> = measured.iter().map(|p| p.frequency).collect();
    let mag: Vec<f64> = measured.iter().map(FrfPoint::magnitude_db).collect();
    let mut mchart = Chart::new(
        &format!("{title}: magnitude"),
        Axis::log10("frequency (Hz)"),
        Axis::linear("magnitude (dB)"),
    );
    let mut pchart = Chart::new(
        &format!("{title}: phase"),
        Axis::log10("frequency (Hz)"),
        Axis::linear("phase (deg)"),
    );
    let ci_hi: Vec<f64> = measured
        .iter()
        .map(|p| p.magnitude_db() + p.magnitude_ci_db.max(0.0))
        .collect();
    let ci_lo: Vec<f64> = measured
        .iter()
        .map(|p| p.magnitude_db() - p.magnitude_ci_db.max(0.0))
        .collect();
    // The band first, so the measured line is drawn over it.
    if measured.iter().any(|p| p.magnitude_ci_db > 0.0) {
        mchart = mchart
            .with(Series::line("95 % band", f.clone(), ci_hi))
            .with(Series::line("95 % band (low)", f.clone(), ci_lo));
    }
    mchart = mchart.with(Series::line("measured", f.clone(), mag.clone()));
    pchart = pchart.with(Series::line(
        "measured",
        f.clone(),
        unwrapped_phase_deg(measured),
    ));
    if let Some((label, m)) = model {
        let mf: Vec<f64> = m.iter().map(|p| p.frequency).collect();
        mchart = mchart.with(Series::line(
            label,
            mf.clone(),
            m.iter().map(FrfPoint::magnitude_db).collect(),
        ));
        pchart = pchart.with(Series::line(label, mf, unwrapped_phase_deg(m)));
    }
    // Marks as vertical lines across the plotted range, so they read at a glance.
    let lo = ci_lo_min(measured, model.map(|m| m.1)) - 1.0;
    let hi = mag.iter().copied().fold(f64::NEG_INFINITY, f64::max) + 1.0;
    if let Some((fr, _)) = resonance(measured) {
        mchart = mchart.with(Series::line(
            &format!("resonance {fr:.1} Hz"),
            vec![fr, fr],
            vec![lo, hi],
        ));
    }
    if let Some(bw) = bandwidth_3db(measured) {
        mchart = mchart.with(Series::line(
            &format!("-3 dB bandwidth {bw:.1} Hz"),
            vec![bw, bw],
            vec![lo, hi],
        ));
    }
    let name = stem
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut files = Vec::new();
    files.extend(mchart.write(&stem.with_file_name(format!("{name}-magnitude")))?);
    files.extend(pchart.write(&stem.with_file_name(format!("{name}-phase")))?);
    Ok(files)
}

fn ci_lo_min(measured: &[FrfPoint], model: Option<&[FrfPoint]>) -> f64 {
    measured
        .iter()
        .chain(model.unwrap_or(&[]))
        .map(|p| p.magnitude_db() - p.magnitude_ci_db.max(0.0))
        .fold(f64::INFINITY, f64::min)
}

/// One line on the resonance and bandwidth.
pub fn describe(points: &[FrfPoint]) -> String {
    let res = match resonance(points) {
        Some((f, db)) => format!("resonance {f:.1} Hz ({db:.2} dB)"),
        None => "no resonance inside the measured band".into(),
    };
    let bw = match bandwidth_3db(points) {
        Some(f) => format!("-3 dB bandwidth {f:.1} Hz"),
        None => "no -3 dB point inside the measured band".into(),
    };
    format!(
        "{} points, {:.4}–{:.4} Hz: {res}, {bw}",
        points.len(),
        points.first().map_or(0.0, |p| p.frequency),
        points.last().map_or(0.0, |p| p.frequency)
    )
}

/// Runs `hil freqresp`. `on_rig` submits an experiment to the daemon and returns its run
/// directory.
pub fn freqresp(args: FreqrespArgs, on_rig: impl FnOnce(&Path) -> Result<PathBuf>) -> Result<i32> {
    let rec = match (&args.from, &args.experiment, &args.sim) {
        (Some(dir), _, _) => load_run(dir)?,
        (None, Some(exp), Some(sim)) => run_in_process(exp, sim)?,
        (None, Some(exp), None) => {
            let text = hil_daemon::experiment::read_experiment_file(exp)?;
            let origin = exp.display().to_string();
            check_reference(&Experiment::parse(&text, &origin)?, &origin)?;
            load_run(&on_rig(exp)?)?
        }
        (None, None, _) => bail!("give an experiment to run, or --from RUN_DIR"),
    };
    let input = if args.input == "r" { &rec.r } else { &rec.u };
    let mut pts = response(&rec, input, args.segment)?;
    if !args.keep_hold {
        pts = remove_zero_order_hold(&pts, rec.rate);
    }
    let before = pts.len();
    pts.retain(|p| p.coherence >= args.min_coherence);
    if pts.len() < before {
        eprintln!(
            "hil freqresp: {} of {before} points below coherence {} left out",
            before - pts.len(),
            args.min_coherence
        );
    }
    if pts.len() < 2 {
        bail!(
            "{}: {} of {before} points have coherence >= {}: the input did not excite the output (check the amplitude, the band and that the stage is connected)",
            rec.name,
            pts.len(),
            args.min_coherence
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let csv_path = args.out.join("freqresp.csv");
    std::fs::write(&csv_path, csv(&pts))
        .with_context(|| format!("writing {}", csv_path.display()))?;
    let title = format!("{} ({} → y)", rec.name, args.input);
    let files = bode(&args.out.join("bode"), &title, &pts, None)?;
    println!("{}: {}", rec.name, describe(&pts));
    println!(
        "sample-and-hold {}",
        if args.keep_hold {
            "kept in the response"
        } else {
            "removed (half a period's delay and its sinc)"
        }
    );
    eprintln!("wrote {}", csv_path.display());
    for f in files {
        eprintln!("wrote {}", f.display());
    }
    Ok(0)
}
