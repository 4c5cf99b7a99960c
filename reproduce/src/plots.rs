//! Plots of `hil reproduce`: for each plotted case, tracking (reference and output) and
//! tracking error over the run, each as PNG and SVG.
use std::path::{Path, PathBuf};

use hil_plot::{Axis, Chart, PlotError, Series};

use crate::cases::Case;
use crate::trace::Trace;

/// Writes `<stem>-tracking.{png,svg}` and `<stem>-error.{png,svg}` into `dir`.
pub fn plot(dir: &Path, case: &Case, trace: &Trace) -> Result<Vec<PathBuf>, PlotError> {
    // Chen's plant is in metres; micrometres read better on an axis.
    let (scale, unit) = if case.unit == "m" {
        (1e6, "µm")
    } else {
        (1.0, case.unit)
    };
    let s = |v: &[f64]| v.iter().map(|x| x * scale).collect::<Vec<_>>();
    let mut files = Vec::new();
    let tracking = Chart::new(
        &format!("{}: tracking", case.name),
        Axis::linear("time (s)"),
        Axis::linear(&format!("position ({unit})")),
    )
    .with(Series::line("reference", trace.t.clone(), s(&trace.r)))
    .with(Series::line("output", trace.t.clone(), s(&trace.y)));
    files.extend(tracking.write(&dir.join(format!("{}-tracking", case.stem)))?);
    let error = Chart::new(
        &format!("{}: tracking error", case.name),
        Axis::linear("time (s)"),
        Axis::linear(&format!("error r − y ({unit})")),
    )
    .with(Series::line("error", trace.t.clone(), s(&trace.e)));
    files.extend(error.write(&dir.join(format!("{}-error", case.stem)))?);
    Ok(files)
}
