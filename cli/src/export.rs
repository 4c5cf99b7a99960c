//! `hil export RUN_DIR --format mat|parquet|csv`: a recorded run in the formats labs load
//! it with. MATLAB's `load` and `scipy.io.loadmat` read the `.mat` (one double column per
//! recorded signal, named as in telemetry.npy, plus the units and the manifest as text);
//! pyarrow, pandas, polars and DuckDB read the `.parquet` (the `.npy`'s column types, the
//! units and the manifest as key-value metadata); the CSV is the recorder's own, for runs
//! whose CSV was not written during the run.
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use hil_recorder::csv::CsvWriter;
use hil_recorder::mat::{write_mat, MatValue};
use hil_recorder::parquet::write_parquet;
use hil_recorder::record::COLUMNS;
use hil_recorder::{
    read_npy, read_signals, Record, Signals, MANIFEST_FILE, NPY_FILE, SIGNALS_FILE,
};

/// Arguments of `hil export`.
#[derive(clap::Args, Debug)]
pub struct ExportArgs {
    /// The run directory (it holds telemetry.npy and manifest.json).
    pub run: PathBuf,
    /// `mat` (MATLAB Level 5), `parquet` or `csv`.
    #[arg(long, default_value = "mat")]
    pub format: String,
    /// Output file (default: `telemetry.<format>` in the run directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

fn column(recs: &[Record], name: &str) -> Vec<f64> {
    recs.iter()
        .map(|r| match name {
            "seq" => r.seq as f64,
            "t" => r.t,
            "r" => r.r,
            "y" => r.y,
            "u" => r.u,
            "e" => r.e,
            "wake_latency" => r.wake_latency as f64,
            "exchange" => r.exchange as f64,
            "compute" => r.compute as f64,
            "sample_to_actuation" => r.sample_to_actuation as f64,
            _ => r.flags as f64,
        })
        .collect()
}

/// Units of the columns as this run declared them: position and drive from its channels,
/// and the extra signals' (the velocity's from its channel, none for a controller's).
fn units(manifest: &serde_json::Value, signals: &Signals) -> serde_json::Value {
    let channels = manifest["summary"]["io_channels"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let of = |role: &str, fallback: &str| {
        channels
            .iter()
            .find(|c| c["role"] == role)
            .and_then(|c| c["unit"].as_str())
            .filter(|u| !u.is_empty())
            .unwrap_or(fallback)
            .to_owned()
    };
    let (pos, drive) = (of("position", "um"), of("drive", "V"));
    let mut m = serde_json::Map::new();
    for c in COLUMNS {
        let unit = match c.name {
            "r" | "y" | "e" => pos.clone(),
            "u" => drive.clone(),
            _ => c.unit.to_owned(),
        };
        m.insert(c.name.to_owned(), unit.into());
    }
    for name in &signals.names {
        let unit = if name == "velocity" {
            of("velocity", "")
        } else {
            String::new()
        };
        m.insert(name.clone(), unit.into());
    }
    serde_json::Value::Object(m)
}

/// `hil export`.
pub fn export(args: ExportArgs) -> Result<i32> {
    let npy = args.run.join(NPY_FILE);
    let recs = read_npy(&npy).with_context(|| format!("reading {}", npy.display()))?;
    let manifest_path = args.run.join(MANIFEST_FILE);
    let manifest_text = std::fs::read_to_string(&manifest_path)
        .with_context(|| format!("reading {}", manifest_path.display()))?;
    let manifest: serde_json::Value = serde_json::from_str(&manifest_text)
        .with_context(|| format!("{} is not JSON", manifest_path.display()))?;
    let sig_path = args.run.join(SIGNALS_FILE);
    let signals = if sig_path.exists() {
        let s =
            read_signals(&sig_path).with_context(|| format!("reading {}", sig_path.display()))?;
        if !s.seq.iter().eq(recs.iter().map(|r| &r.seq)) {
            bail!(
                "{}: its rows are not those of {NPY_FILE}",
                sig_path.display()
            );
        }
        s
    } else {
        Signals::default()
    };
    let extra: Vec<(&str, &[f64])> = signals
        .names
        .iter()
        .zip(&signals.columns)
        .map(|(n, c)| (n.as_str(), c.as_slice()))
        .collect();
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.run.join(format!("telemetry.{}", args.format)));
    match args.format.as_str() {
        "mat" => {
            let cols: Vec<(&str, Vec<f64>)> = COLUMNS
                .iter()
                .map(|c| (c.name, column(&recs, c.name)))
                .collect();
            let units = units(&manifest, &signals).to_string();
            let mut vars: Vec<(&str, MatValue<'_>)> = cols
                .iter()
                .map(|(n, v)| (*n, MatValue::Column(v)))
                .chain(extra.iter().map(|(n, v)| (*n, MatValue::Column(v))))
                .collect();
            vars.push(("units_json", MatValue::Text(&units)));
            vars.push(("manifest_json", MatValue::Text(&manifest_text)));
            let file = std::fs::File::create(&out)
                .with_context(|| format!("creating {}", out.display()))?;
            let mut w = std::io::BufWriter::new(file);
            let what = format!(
                "piezo-hil {} run {}",
                env!("CARGO_PKG_VERSION"),
                manifest["summary"]["experiment"].as_str().unwrap_or("?")
            );
            write_mat(&mut w, &what, &vars)
                .and_then(|()| std::io::Write::flush(&mut w))
                .with_context(|| format!("writing {}", out.display()))?;
        }
        "parquet" => {
            let units = units(&manifest, &signals).to_string();
            write_parquet(&out, &recs, &extra, &units, &manifest_text)?;
        }
        "csv" => {
            let mut w = CsvWriter::create(&out)?;
            for r in &recs {
                w.push(r)?;
            }
            w.finish()?;
        }
        other => bail!("--format {other:?}: give mat, parquet or csv"),
    }
    println!(
        "{}: {} records -> {}",
        args.run.display(),
        recs.len(),
        out.display()
    );
    Ok(0)
}
