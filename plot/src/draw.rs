//! The drawing itself, shared by the PNG and the SVG backend.

use crate::{Axis, Chart, PlotArea, PlotError, Scale, Series, Style};
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

const FONT: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

// Colour-blind-safe qualitative palette (Okabe–Ito), black first for the reference.
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 0, 0),
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(240, 228, 66),
];

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is compiled in; failing to parse it is a build defect, not a user error.
        plotters::style::register_font(FAMILY, FontStyle::Normal, FONT)
            .map_err(|_| ())
            .expect("embedded DejaVu Sans parses");
    });
}

pub(crate) fn png(chart: &Chart, path: &Path) -> Result<PlotArea, PlotError> {
    register_font();
    let plan = Plan::new(chart)?;
    let root = BitMapBackend::new(path, (chart.width, chart.height)).into_drawing_area();
    plan.draw(root, path)
}

pub(crate) fn svg(chart: &Chart, path: &Path) -> Result<PlotArea, PlotError> {
    register_font();
    let plan = Plan::new(chart)?;
    let root = SVGBackend::new(path, (chart.width, chart.height)).into_drawing_area();
    plan.draw(root, path)
}

/// A chart checked and reduced to drawable runs of points.
struct Plan<'a> {
    chart: &'a Chart,
    x: (f64, f64),
    y: (f64, f64),
    /// Per series: runs of consecutive drawable points, clipped to the axes.
    runs: Vec<Vec<Vec<(f64, f64)>>>,
    /// Per series: runs of an envelope's columns `(x, lower, upper)`, within the axes.
    bands: Vec<Vec<Vec<(f64, f64, f64)>>>,
}

/// Span colour behind the series, and the marks' colours (missed, overrun, then more).
const SPAN: RGBColor = RGBColor(255, 236, 179);
const MARKS: [RGBColor; 3] = [
    RGBColor(204, 0, 0),
    RGBColor(148, 0, 211),
    RGBColor(110, 110, 110),
];

fn drawable(v: f64, scale: Scale) -> bool {
    v.is_finite() && (scale == Scale::Linear || v > 0.0)
}

impl<'a> Plan<'a> {
    fn new(chart: &'a Chart) -> Result<Self, PlotError> {
        let mut runs = Vec::with_capacity(chart.series.len());
        for s in &chart.series {
            if s.x.len() != s.y.len() {
                return Err(PlotError::Mismatch {
                    chart: chart.title.clone(),
                    series: s.label.clone(),
                    x: s.x.len(),
                    y: s.y.len(),
                });
            }
            if s.style == Style::Envelope && s.upper.len() != s.x.len() {
                return Err(PlotError::Mismatch {
                    chart: chart.title.clone(),
                    series: format!("{} (upper edge)", s.label),
                    x: s.x.len(),
                    y: s.upper.len(),
                });
            }
            runs.push(split_runs(s, chart.x.scale, chart.y.scale));
        }
        let points = || runs.iter().flatten().flatten();
        let x = fit(&chart.title, "x", &chart.x, points().map(|p| p.0))?;
        let y = fit(&chart.title, "y", &chart.y, points().map(|p| p.1))?;
        let bands = chart
            .series
            .iter()
            .map(|s| band_runs(s, x, y, chart.y.scale))
            .collect();
        let runs = runs
            .into_iter()
            .zip(&chart.series)
            .map(|(r, s)| match s.style {
                Style::Envelope => Vec::new(),
                Style::Points => r
                    .into_iter()
                    .map(|run| run.into_iter().filter(|p| inside(*p, x, y)).collect())
                    .collect(),
                Style::Line | Style::Steps => {
                    r.iter().flat_map(|run| clip_run(run, x, y)).collect()
                }
            })
            .collect();
        Ok(Plan {
            chart,
            x,
            y,
            runs,
            bands,
        })
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, plotters::coord::Shift>,
        path: &Path,
    ) -> Result<PlotArea, PlotError> {
        let (x, y) = (self.x.0..self.x.1, self.y.0..self.y.1);
        let result = match (self.chart.x.scale, self.chart.y.scale) {
            (Scale::Linear, Scale::Linear) => self.draw_on(&root, x, y),
            (Scale::Linear, Scale::Log10) => self.draw_on(&root, x, y.log_scale()),
            (Scale::Log10, Scale::Linear) => self.draw_on(&root, x.log_scale(), y),
            (Scale::Log10, Scale::Log10) => self.draw_on(&root, x.log_scale(), y.log_scale()),
        }
        .and_then(|area| root.present().map_err(|e| e.to_string()).map(|()| area));
        result.map_err(|reason| PlotError::Write {
            path: path.to_owned(),
            reason,
        })
    }

    fn draw_on<DB, X, Y>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
        x: X,
        y: Y,
    ) -> Result<PlotArea, String>
    where
        DB: DrawingBackend,
        X: AsRangedCoord<Value = f64>,
        Y: AsRangedCoord<Value = f64>,
        X::CoordDescType: ValueFormatter<f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        let err = |e: &dyn std::fmt::Display| e.to_string();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let mut chart = ChartBuilder::on(root)
            .caption(&self.chart.title, (FAMILY, 24))
            .margin(14)
            .x_label_area_size(56)
            .y_label_area_size(86)
            .build_cartesian_2d(x, y)
            .map_err(|e| err(&e))?;
        let xs = self.chart.x.scale;
        let ys = self.chart.y.scale;
        chart
            .configure_mesh()
            .x_desc(&self.chart.x.label)
            .y_desc(&self.chart.y.label)
            .axis_desc_style((FAMILY, 18))
            .label_style((FAMILY, 15))
            .x_label_formatter(&|v| tick(*v, xs))
            .y_label_formatter(&|v| tick(*v, ys))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(200, 200, 200))
            .draw()
            .map_err(|e| err(&e))?;
        let mut legend = false;
        let (x0, x1) = self.x;
        let (y0, y1) = self.y;
        for (a, b, label) in &self.chart.spans {
            let (a, b) = (a.max(x0), b.min(x1));
            if a >= b {
                continue;
            }
            let anno = chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(a, y0), (b, y1)],
                    SPAN.mix(0.55).filled(),
                )))
                .map_err(|e| err(&e))?;
            if !label.is_empty() {
                legend = true;
                anno.label(label.as_str())
                    .legend(|(x, y)| Rectangle::new([(x, y - 6), (x + 24, y + 6)], SPAN.filled()));
            }
        }
        for (i, (series, bands)) in self.chart.series.iter().zip(&self.bands).enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            for (r, band) in bands.iter().enumerate() {
                // Upper edge forward, lower edge back: one closed outline per run.
                let outline: Vec<(f64, f64)> = band
                    .iter()
                    .map(|&(x, _, hi)| (x, hi))
                    .chain(band.iter().rev().map(|&(x, lo, _)| (x, lo)))
                    .collect();
                // Its edges stroked, so a band only a sample wide still shows.
                for edge in [
                    band.iter().map(|&(x, _, hi)| (x, hi)).collect::<Vec<_>>(),
                    band.iter().map(|&(x, lo, _)| (x, lo)).collect(),
                ] {
                    chart
                        .draw_series(LineSeries::new(edge, color.mix(0.8).stroke_width(1)))
                        .map_err(|e| err(&e))?;
                }
                let anno = chart
                    .draw_series(std::iter::once(Polygon::new(
                        outline,
                        color.mix(0.35).filled(),
                    )))
                    .map_err(|e| err(&e))?;
                if r == 0 && !series.label.is_empty() {
                    legend = true;
                    anno.label(series.label.as_str()).legend(move |(x, y)| {
                        Rectangle::new([(x, y - 6), (x + 24, y + 6)], color.mix(0.35).filled())
                    });
                }
            }
        }
        for (i, (series, runs)) in self.chart.series.iter().zip(&self.runs).enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let style = color.stroke_width(2);
            for (r, run) in runs.iter().enumerate() {
                let labelled = r == 0 && !series.label.is_empty();
                let anno = match series.style {
                    Style::Points => chart
                        .draw_series(run.iter().map(|&p| Circle::new(p, 2, color.filled())))
                        .map_err(|e| err(&e))?,
                    Style::Line | Style::Steps | Style::Envelope => chart
                        .draw_series(LineSeries::new(run.iter().copied(), style))
                        .map_err(|e| err(&e))?,
                };
                if labelled {
                    legend = true;
                    anno.label(series.label.as_str()).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
                    });
                }
            }
        }
        // Ticks up from the bottom axis, a twentieth of the plot high: where the loop
        // missed a sample or a deadline, readable however long the run.
        let tick = match self.chart.y.scale {
            Scale::Linear => (y1 - y0) / 20.0,
            Scale::Log10 => y0 * (10f64.powf((y1 / y0).log10() / 20.0) - 1.0),
        };
        for (i, (label, xs)) in self.chart.marks.iter().enumerate() {
            let color = MARKS[i % MARKS.len()];
            let ticks = xs
                .iter()
                .filter(|x| (x0..=x1).contains(*x))
                .map(|&x| PathElement::new(vec![(x, y0), (x, y0 + tick)], color.stroke_width(2)));
            let anno = chart.draw_series(ticks).map_err(|e| err(&e))?;
            legend = true;
            anno.label(format!("{label} ({})", xs.len()))
                .legend(move |(x, y)| {
                    PathElement::new(
                        vec![(x + 12, y - 7), (x + 12, y + 7)],
                        color.stroke_width(3),
                    )
                });
        }
        let (px, py) = chart.plotting_area().get_pixel_range();
        let area = PlotArea {
            x0: px.start,
            x1: px.end,
            y0: py.start,
            y1: py.end,
        };
        if legend {
            chart
                .configure_series_labels()
                .label_font((FAMILY, 16))
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(160, 160, 160))
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(|e| err(&e))?;
        }
        Ok(area)
    }
}

fn inside(p: (f64, f64), x: (f64, f64), y: (f64, f64)) -> bool {
    (x.0..=x.1).contains(&p.0) && (y.0..=y.1).contains(&p.1)
}

/// The parts of a polyline inside the axes' box, each cut where it crosses an edge
/// (Liang–Barsky per segment), so a stroke never leaves the plot, whatever the range.
fn clip_run(run: &[(f64, f64)], x: (f64, f64), y: (f64, f64)) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    if run.len() == 1 && inside(run[0], x, y) {
        return vec![run.to_vec()];
    }
    for w in run.windows(2) {
        let (a, b) = (w[0], w[1]);
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        let mut visible = true;
        for (p, q) in [
            (-dx, a.0 - x.0),
            (dx, x.1 - a.0),
            (-dy, a.1 - y.0),
            (dy, y.1 - a.1),
        ] {
            if p == 0.0 {
                if q < 0.0 {
                    visible = false;
                    break;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
        if !visible || t0 > t1 {
            if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
            continue;
        }
        let start = (a.0 + t0 * dx, a.1 + t0 * dy);
        let end = (a.0 + t1 * dx, a.1 + t1 * dy);
        if cur.last() != Some(&start) {
            if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
            cur.push(start);
        }
        cur.push(end);
        if t1 < 1.0 {
            out.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// An envelope's runs of columns with both edges drawable, the edges held to the y axis.
fn band_runs(s: &Series, x: (f64, f64), y: (f64, f64), ys: Scale) -> Vec<Vec<(f64, f64, f64)>> {
    if s.style != Style::Envelope {
        return Vec::new();
    }
    let mut runs = Vec::new();
    let mut run = Vec::new();
    for i in 0..s.x.len() {
        let (px, lo, hi) = (s.x[i], s.y[i], s.upper[i]);
        let ok =
            px.is_finite() && (x.0..=x.1).contains(&px) && drawable(lo, ys) && drawable(hi, ys);
        if ok {
            run.push((px, lo.clamp(y.0, y.1), hi.clamp(y.0, y.1)));
        } else if !run.is_empty() {
            runs.push(std::mem::take(&mut run));
        }
    }
    if !run.is_empty() {
        runs.push(run);
    }
    runs
}

/// Runs of consecutive drawable points; a staircase is expanded before splitting so each
/// step keeps its horizontal tread.
fn split_runs(s: &Series, xs: Scale, ys: Scale) -> Vec<Vec<(f64, f64)>> {
    let mut pts: Vec<(f64, f64)> = Vec::with_capacity(s.x.len() * 2);
    if s.style == Style::Envelope {
        // Only to fit the axes around both edges; the band is drawn from its columns.
        let edges = s.x.iter().zip(&s.y).chain(s.x.iter().zip(&s.upper));
        return vec![edges
            .map(|(&x, &y)| (x, y))
            .filter(|p| drawable(p.0, xs) && drawable(p.1, ys))
            .collect()];
    }
    for i in 0..s.x.len() {
        pts.push((s.x[i], s.y[i]));
        if s.style == Style::Steps && i + 1 < s.x.len() {
            pts.push((s.x[i + 1], s.y[i]));
        }
    }
    let mut runs = Vec::new();
    let mut run = Vec::new();
    for p in pts {
        if drawable(p.0, xs) && drawable(p.1, ys) {
            run.push(p);
        } else if !run.is_empty() {
            runs.push(std::mem::take(&mut run));
        }
    }
    if !run.is_empty() {
        runs.push(run);
    }
    runs
}

fn fit(
    chart: &str,
    name: &'static str,
    axis: &Axis,
    values: impl Iterator<Item = f64>,
) -> Result<(f64, f64), PlotError> {
    if let Some((lo, hi)) = axis.range {
        let ok = lo.is_finite() && hi.is_finite() && lo < hi;
        if !ok || (axis.scale == Scale::Log10 && lo <= 0.0) {
            return Err(PlotError::BadRange {
                chart: chart.to_owned(),
                axis: name,
                lo,
                hi,
            });
        }
        return Ok((lo, hi));
    }
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if lo > hi {
        return Err(PlotError::Empty(chart.to_owned()));
    }
    Ok(match axis.scale {
        Scale::Linear => {
            let pad = if hi > lo {
                0.04 * (hi - lo)
            } else {
                lo.abs().max(1.0) * 0.5
            };
            (lo - pad, hi + pad)
        }
        // Whole decades around the data, the way log plots are read.
        Scale::Log10 => {
            let a = 10f64.powf(lo.log10().floor());
            let b = 10f64.powf(hi.log10().ceil());
            (a, if b > a { b } else { a * 10.0 })
        }
    })
}

fn tick(v: f64, scale: Scale) -> String {
    if scale == Scale::Log10 {
        let e = v.log10();
        if (e - e.round()).abs() < 1e-9 {
            let e = e.round() as i32;
            return if (-2..=4).contains(&e) {
                trim(v)
            } else {
                format!("1e{e}")
            };
        }
    }
    trim(v)
}

fn trim(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e6).contains(&a) {
        return format!("{v:.1e}");
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_ticks_read_as_decades() {
        assert_eq!(tick(1000.0, Scale::Log10), "1000");
        assert_eq!(tick(1e7, Scale::Log10), "1e7");
        assert_eq!(tick(0.25, Scale::Linear), "0.25");
        assert_eq!(tick(-3.0, Scale::Linear), "-3");
    }

    #[test]
    fn steps_split_where_a_log_axis_cannot_go() {
        let s = Series::steps("h", vec![0.0, 1.0, 2.0, 3.0], vec![4.0, 0.0, 2.0, 1.0]);
        let runs = split_runs(&s, Scale::Linear, Scale::Log10);
        assert_eq!(runs[0], vec![(0.0, 4.0), (1.0, 4.0)]);
        assert_eq!(runs[1], vec![(2.0, 2.0), (3.0, 2.0), (3.0, 1.0)]);
    }
}
