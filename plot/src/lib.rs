//! Charts for piezo-hil's reports: one [`Chart`] is drawn twice, into a PNG for a quick look
//! and an SVG for papers, with linear or log10 axes (latency histograms are read on log
//! counts, as engineers know them from cyclictest plots).
//!
//! Text is rendered from an embedded DejaVu Sans, so a lab PC needs no font packages.
#![deny(missing_docs)]

mod decimate;
mod draw;

pub use decimate::{decimate_min_max, envelope};

use std::path::{Path, PathBuf};

/// How an axis maps values to pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scale {
    /// Evenly spaced values.
    Linear,
    /// Evenly spaced decades; non-positive values are left out of the drawing.
    Log10,
}

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    /// Straight segments between consecutive points.
    Line,
    /// A staircase: each y holds until the next x (histogram bins, held samples).
    Steps,
    /// A small marker per point.
    Points,
    /// The band between `y` (lower) and [`Series::upper`], filled: a whole run's min and
    /// max per column, where a line through both would be a solid block.
    Envelope,
}

/// One axis: its label (with the unit, e.g. `"wake-up latency (µs)"`), scale and range.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// Label printed along the axis.
    pub label: String,
    /// Linear or logarithmic.
    pub scale: Scale,
    /// Fixed range; `None` fits the data.
    pub range: Option<(f64, f64)>,
}

impl Axis {
    /// A linear axis fitted to the data.
    pub fn linear(label: &str) -> Axis {
        Axis {
            label: label.to_owned(),
            scale: Scale::Linear,
            range: None,
        }
    }

    /// A log10 axis fitted to the positive data.
    pub fn log10(label: &str) -> Axis {
        Axis {
            label: label.to_owned(),
            scale: Scale::Log10,
            range: None,
        }
    }

    /// The same axis with a fixed range.
    pub fn range(mut self, lo: f64, hi: f64) -> Axis {
        self.range = Some((lo, hi));
        self
    }
}

/// One named set of points.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend entry; empty for none.
    pub label: String,
    /// Abscissae.
    pub x: Vec<f64>,
    /// Ordinates, as many as `x`.
    pub y: Vec<f64>,
    /// How the points are joined.
    pub style: Style,
    /// Upper edge of an [`Style::Envelope`] (empty otherwise).
    pub upper: Vec<f64>,
}

impl Series {
    fn new(label: &str, x: Vec<f64>, y: Vec<f64>, style: Style) -> Series {
        Series {
            label: label.to_owned(),
            x,
            y,
            style,
            upper: Vec::new(),
        }
    }

    /// The filled band from `lower` to `upper` over `x` (NaN in either: a gap).
    pub fn envelope(label: &str, x: Vec<f64>, lower: Vec<f64>, upper: Vec<f64>) -> Series {
        Series {
            upper,
            ..Self::new(label, x, lower, Style::Envelope)
        }
    }

    /// Points joined by straight segments.
    pub fn line(label: &str, x: Vec<f64>, y: Vec<f64>) -> Series {
        Self::new(label, x, y, Style::Line)
    }

    /// Points drawn as a staircase.
    pub fn steps(label: &str, x: Vec<f64>, y: Vec<f64>) -> Series {
        Self::new(label, x, y, Style::Steps)
    }

    /// Points drawn as markers.
    pub fn points(label: &str, x: Vec<f64>, y: Vec<f64>) -> Series {
        Self::new(label, x, y, Style::Points)
    }
}

/// Why a chart could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// A series' `x` and `y` differ in length.
    #[error("chart \"{chart}\": series \"{series}\" has {x} x values but {y} y values")]
    Mismatch {
        /// Chart title.
        chart: String,
        /// Series label.
        series: String,
        /// Length of `x`.
        x: usize,
        /// Length of `y`.
        y: usize,
    },
    /// No series has a point that the axes can show.
    #[error("chart \"{0}\": no finite point to draw (on a log axis only positive values count)")]
    Empty(String),
    /// A fixed axis range is empty, reversed, not finite, or not positive on a log axis.
    #[error("chart \"{chart}\": bad {axis} range {lo}..{hi}")]
    BadRange {
        /// Chart title.
        chart: String,
        /// `"x"` or `"y"`.
        axis: &'static str,
        /// Lower end.
        lo: f64,
        /// Upper end.
        hi: f64,
    },
    /// The drawing backend failed (file I/O included).
    #[error("cannot write {path}: {reason}")]
    Write {
        /// The file being written.
        path: PathBuf,
        /// The backend's message.
        reason: String,
    },
}

/// A 2-D chart with any number of series.
#[derive(Clone, Debug, PartialEq)]
pub struct Chart {
    /// Title above the plot area.
    pub title: String,
    /// Horizontal axis.
    pub x: Axis,
    /// Vertical axis.
    pub y: Axis,
    /// Series in drawing order (legend order too).
    pub series: Vec<Series>,
    /// Image width in pixels (SVG user units too).
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Shaded spans of x behind the series (the evaluation window), with their legend.
    pub spans: Vec<(f64, f64, String)>,
    /// Ticks along the bottom of the plot at these x (missed samples, overruns), by kind.
    pub marks: Vec<(String, Vec<f64>)>,
}

/// Where the plot itself sits in the picture, pixels: nothing a series draws falls
/// outside it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlotArea {
    /// Left edge, inclusive.
    pub x0: i32,
    /// Right edge, exclusive.
    pub x1: i32,
    /// Top edge, inclusive.
    pub y0: i32,
    /// Bottom edge, exclusive.
    pub y1: i32,
}

impl Chart {
    /// An empty 1000×600 chart.
    pub fn new(title: &str, x: Axis, y: Axis) -> Chart {
        Chart {
            title: title.to_owned(),
            x,
            y,
            series: Vec::new(),
            width: 1000,
            height: 600,
            spans: Vec::new(),
            marks: Vec::new(),
        }
    }

    /// Shades `x0..x1` behind the series, named `label` in the legend.
    pub fn shade(mut self, x0: f64, x1: f64, label: &str) -> Chart {
        self.spans.push((x0, x1, label.to_owned()));
        self
    }

    /// Ticks at each of `xs` along the bottom of the plot, named `label` in the legend
    /// (nothing is drawn for an empty list).
    pub fn mark(mut self, label: &str, xs: Vec<f64>) -> Chart {
        if !xs.is_empty() {
            self.marks.push((label.to_owned(), xs));
        }
        self
    }

    /// The chart with one more series.
    pub fn with(mut self, s: Series) -> Chart {
        self.series.push(s);
        self
    }

    /// The chart at another size.
    pub fn size(mut self, width: u32, height: u32) -> Chart {
        self.width = width;
        self.height = height;
        self
    }

    /// Writes `<stem>.png` and `<stem>.svg`; returns both paths (PNG first).
    pub fn write(&self, stem: &Path) -> Result<[PathBuf; 2], PlotError> {
        let png = with_extension(stem, "png");
        let svg = with_extension(stem, "svg");
        self.write_png(&png)?;
        self.write_svg(&svg)?;
        Ok([png, svg])
    }

    /// Writes a PNG at `path`; returns where the plot sits in it.
    pub fn write_png(&self, path: &Path) -> Result<PlotArea, PlotError> {
        draw::png(self, path)
    }

    /// Writes an SVG at `path`.
    pub fn write_svg(&self, path: &Path) -> Result<PlotArea, PlotError> {
        draw::svg(self, path)
    }
}

// `Path::with_extension` would eat a dot inside the stem ("p99.9-latency").
fn with_extension(stem: &Path, ext: &str) -> PathBuf {
    let mut s = stem.as_os_str().to_owned();
    s.push(".");
    s.push(ext);
    PathBuf::from(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hil-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    #[test]
    fn writes_png_and_svg_with_log_axis_and_labels() {
        let x: Vec<f64> = (0..200).map(|i| i as f64).collect();
        let y: Vec<f64> = x
            .iter()
            .map(|v| (1e6 * (-v / 20.0).exp()).floor())
            .collect();
        let chart = Chart::new(
            "wake-up latency",
            Axis::linear("latency (µs)"),
            Axis::log10("samples"),
        )
        .with(Series::steps("timer", x.clone(), y.clone()))
        .with(Series::line("cyclictest", x, y));
        let [png, svg] = chart.write(&tmp("hist.v1")).unwrap();
        assert!(png.ends_with("hist.v1.png") && svg.ends_with("hist.v1.svg"));
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.contains("latency (µs)"), "x label in the SVG");
        assert!(text.contains("cyclictest"), "legend in the SVG");
    }

    #[test]
    fn zero_counts_on_a_log_axis_do_not_fail() {
        let chart = Chart::new("h", Axis::linear("x"), Axis::log10("n")).with(Series::steps(
            "a",
            vec![0.0, 1.0, 2.0],
            vec![0.0, 5.0, 0.0],
        ));
        chart.write_svg(&tmp("zeros.svg")).unwrap();
    }

    #[test]
    fn refuses_what_it_cannot_draw() {
        let only_zeros = Chart::new("z", Axis::linear("x"), Axis::log10("n")).with(Series::line(
            "a",
            vec![0.0, 1.0],
            vec![0.0, 0.0],
        ));
        assert!(matches!(
            only_zeros.write_svg(&tmp("z.svg")),
            Err(PlotError::Empty(_))
        ));
        let mismatch = Chart::new("m", Axis::linear("x"), Axis::linear("y")).with(Series::line(
            "a",
            vec![0.0, 1.0],
            vec![0.0],
        ));
        assert!(matches!(
            mismatch.write_svg(&tmp("m.svg")),
            Err(PlotError::Mismatch { .. })
        ));
        let reversed = Chart::new("r", Axis::linear("x").range(2.0, 1.0), Axis::linear("y"))
            .with(Series::line("a", vec![0.0, 1.0], vec![0.0, 1.0]));
        assert!(matches!(
            reversed.write_svg(&tmp("r.svg")),
            Err(PlotError::BadRange { axis: "x", .. })
        ));
    }
}
