//! The README's result tables, built from the reproduction's rows, with every stated
//! tolerance checked.
//!
//! `hil reproduce --readme` runs [`SECTIONS`], checks every [`Claim`] and the stability
//! boundary, and rewrites the README between the marker comments; a test does the same and
//! fails when README.md differs. A claim the rows no longer meet stops the rewrite, so the
//! README never states a tolerance its numbers miss.
//!
//! Where a result is a property of this implementation rather than the paper (the paper's
//! number is not reached, or a parameter it needs is not printed), the claim says so
//! ([`Claim::holds`] false) and pins our value instead, with the reason beside it.

use std::fmt::Write as _;
use std::path::Path;

use hil_control::hysteresis::ThresholdConvention;
use hil_control::pi_ff::Integrator;

use crate::cases::Row;
use crate::table_3_1::table_3_1_case;
use crate::ReproduceError;

/// The sections the README's tables are built from.
pub const SECTIONS: [&str; 4] = ["table-3-1", "table-5-1", "chen", "hwang-table-1"];

/// The README's two generated blocks: (name, what it holds).
pub const BLOCKS: [(&str, &str); 2] = [
    ("table-3-1", "the Table 3.1 rows and the stability boundary"),
    ("papers", "the summary of every reproduced paper"),
];

/// The band a claim asserts, on the ratio ours/paper or on our value itself.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Band {
    /// `lo <= ours / paper <= hi` on every row.
    Ratio(f64, f64),
    /// `lo <= ours <= hi` (in the row's unit) on every row.
    Value(f64, f64),
}

/// One line of the README's summary table: a set of rows and what is asserted of them.
#[derive(Clone, Debug)]
pub struct Claim {
    /// The experiment column; the frequencies of the rows are appended.
    pub label: &'static str,
    /// Which rows (by experiment and quantity).
    pub select: fn(&Row) -> bool,
    /// The paper column when the paper states a bound or an approximation rather than a
    /// number per row; otherwise the range of the printed values is shown.
    pub paper: Option<&'static str>,
    /// Unit shown for values, and the factor from the row's unit to it.
    pub unit: (&'static str, f64),
    /// Show ours as a ratio to the paper (else as a value).
    pub show_ratio: bool,
    /// Decimals for ours, where three significant figures would hide what is claimed.
    pub decimals: Option<usize>,
    /// What is asserted, in the row's own unit.
    pub band: Band,
    /// Whether the paper's own claim holds here.
    pub holds: bool,
    /// Why, in a few words (required where the claim does not hold).
    pub why: &'static str,
}

fn experiment_is(r: &Row, prefix: &str) -> bool {
    r.experiment
        .strip_prefix(prefix)
        .is_some_and(|rest| rest.starts_with(" @ "))
}

/// The reference frequency of a row, from its experiment name (`... @ 50 Hz` or
/// `Chen 30 Hz ...`).
pub fn frequency(r: &Row) -> Option<f64> {
    let tail = match r.experiment.split_once(" @ ") {
        Some((_, t)) => t,
        None => r.experiment.strip_prefix("Chen ")?,
    };
    tail.split_once(" Hz")?.0.parse().ok()
}

fn freq_in(r: &Row, lo: f64, hi: f64) -> bool {
    frequency(r).is_some_and(|f| (lo..=hi).contains(&f))
}

/// The Table 3.1 rows, at every frequency of the table.
pub const TABLE_3_1: Claim = Claim {
    label: "Edardar Table 3.1 max \\|e\\|",
    select: |r| experiment_is(r, "Table 3.1"),
    paper: None,
    unit: ("µm", 1.0),
    show_ratio: true,
    decimals: None,
    band: Band::Ratio(0.99, 1.06),
    holds: true,
    why: "full-width thresholds, 200 kHz",
};

/// Every line of the summary table, in order.
pub fn claims() -> Vec<Claim> {
    vec![
        TABLE_3_1,
        Claim {
            label: "Edardar Table 5.1 PI",
            select: |r| experiment_is(r, "Table 5.1 PI"),
            paper: None,
            unit: ("µm", 1.0),
            show_ratio: true,
            decimals: None,
            band: Band::Ratio(0.85, 1.15),
            holds: true,
            why: "half-width thresholds",
        },
        Claim {
            label: "Table 5.1 PI, full-width thresholds",
            select: |r| experiment_is(r, "Table 5.1 PI (full-width reading)"),
            paper: None,
            unit: ("µm", 1.0),
            show_ratio: true,
            decimals: None,
            band: Band::Ratio(1.15, 1.40),
            holds: false,
            why: "Table 3.1's reading of the thresholds; the column needs half widths",
        },
        Claim {
            label: "Table 5.1 H∞",
            select: |r| experiment_is(r, "Table 5.1 H-infinity") && freq_in(r, 200.0, 1e9),
            paper: None,
            unit: ("µm", 1.0),
            show_ratio: true,
            decimals: None,
            band: Band::Ratio(0.75, 1.15),
            holds: true,
            why: "(5.10), K_ff = 1",
        },
        Claim {
            label: "Table 5.1 H∞",
            select: |r| experiment_is(r, "Table 5.1 H-infinity") && freq_in(r, 30.0, 199.0),
            paper: None,
            unit: ("µm", 1.0),
            show_ratio: true,
            decimals: None,
            band: Band::Ratio(1.1, 1.6),
            holds: false,
            why: "K_fb(0) ≈ 40, no integrator: the error is high below the band it shapes",
        },
        Claim {
            label: "Table 5.1 H∞",
            select: |r| experiment_is(r, "Table 5.1 H-infinity") && freq_in(r, 0.0, 29.0),
            paper: None,
            unit: ("µm", 1.0),
            show_ratio: true,
            decimals: None,
            band: Band::Ratio(4.0, 8.0),
            holds: false,
            why: "K_fb(0) ≈ 40, no integrator",
        },
        Claim {
            label: "Table 5.1 SMC",
            select: |r| experiment_is(r, "Table 5.1 SMC"),
            paper: None,
            unit: ("µm", 1.0),
            show_ratio: false,
            decimals: None,
            band: Band::Value(0.025, 0.08),
            holds: false,
            why: "surface and μ not printed for this table (section 4.5's taken)",
        },
        Claim {
            label: "Chen et al. 30 Hz cosine: steady-state error",
            select: |r| r.experiment == "Chen 30 Hz cosine" && r.quantity.starts_with("steady"),
            paper: Some("≈ 0.8 %"),
            unit: ("%", 1.0),
            show_ratio: false,
            decimals: None,
            band: Band::Value(0.75, 0.85),
            holds: true,
            why: "1 MHz",
        },
        Claim {
            label: "Chen et al. 30 Hz cosine: peak \\|u\\|",
            select: |r| r.experiment == "Chen 30 Hz cosine" && r.quantity.starts_with("peak"),
            paper: Some("< 90 V"),
            unit: ("V", 1.0),
            show_ratio: false,
            decimals: None,
            band: Band::Value(0.0, 90.0),
            holds: true,
            why: "1 MHz (90.7 V at 200 kHz)",
        },
        Claim {
            label: "Chen et al. 30 Hz cosine: settling into 1 %",
            select: |r| r.experiment == "Chen 30 Hz cosine" && r.quantity.starts_with("settling"),
            paper: Some("< 3 ms"),
            unit: ("ms", 1e3),
            show_ratio: false,
            decimals: None,
            band: Band::Value(0.0, 0.003),
            holds: true,
            why: "",
        },
        Claim {
            label: "Chen et al. 34 Hz sine: steady-state error",
            select: |r| r.experiment == "Chen 34 Hz sine" && r.quantity.starts_with("steady"),
            paper: Some("within 1 %"),
            unit: ("%", 1.0),
            show_ratio: false,
            decimals: Some(3),
            band: Band::Value(1.0, 1.03),
            holds: false,
            why: "Fig. 7 puts the 1 % limit of 1/ε = 3000 near 33.6 Hz",
        },
        Claim {
            label: "Chen et al. 34 Hz sine: settling into 1 %",
            select: |r| r.experiment == "Chen 34 Hz sine" && r.quantity.starts_with("settling"),
            paper: Some("< 3 ms"),
            unit: ("ms", 1e3),
            show_ratio: false,
            decimals: None,
            band: Band::Value(0.05, 0.1),
            holds: false,
            why: "at 1.014 % the error leaves the 1 % band every period",
        },
        Claim {
            label: "Hwang et al. Table I, 36 µm: open loop",
            select: |r| experiment_is(r, "Hwang Table I Open System Response"),
            paper: None,
            unit: ("µm", 1.0),
            show_ratio: false,
            decimals: None,
            band: Band::Value(25.0, 40.0),
            holds: false,
            why: "the printed c̄1n holds y within ±9 µm",
        },
        Claim {
            label: "Hwang et al. Table I, 36 µm: PID",
            select: |r| experiment_is(r, "Hwang Table I PID Control"),
            paper: None,
            unit: ("µm", 1.0),
            show_ratio: false,
            decimals: None,
            band: Band::Value(40.0, 100.0),
            holds: false,
            why: "(52e) destabilises the model's linear part (spectral radius 1.14)",
        },
        Claim {
            label: "Hwang et al. Table I, 36 µm: forward",
            select: |r| experiment_is(r, "Hwang Table I Forward Control 1"),
            paper: None,
            unit: ("µm", 1.0),
            show_ratio: false,
            decimals: None,
            band: Band::Value(30.0, 50.0),
            holds: false,
            why: "σ leaves the falling inverse's domain (±9 µm)",
        },
        Claim {
            label: "Hwang et al. Table I, 36 µm: IVSC",
            select: |r| experiment_is(r, "Hwang Table I Proposed Control 1"),
            paper: None,
            unit: ("µm", 1.0),
            show_ratio: false,
            decimals: None,
            band: Band::Value(30.0, 80.0),
            holds: false,
            why: "as forward",
        },
    ]
}

impl Claim {
    /// The rows this claim covers.
    pub fn rows<'a>(&self, rows: &'a [Row]) -> Vec<&'a Row> {
        rows.iter().filter(|r| (self.select)(r)).collect()
    }

    fn measured(&self, r: &Row) -> f64 {
        match self.band {
            Band::Ratio(..) => r.ratio(),
            Band::Value(..) => r.ours,
        }
    }

    /// Every way the rows miss this claim (empty: it holds). No rows is a miss.
    pub fn misses(&self, rows: &[Row]) -> Vec<String> {
        let mine = self.rows(rows);
        if mine.is_empty() {
            return vec![format!("{}: no rows", self.label)];
        }
        let (lo, hi) = match self.band {
            Band::Ratio(lo, hi) | Band::Value(lo, hi) => (lo, hi),
        };
        mine.iter()
            .filter(|r| !(lo..=hi).contains(&self.measured(r)))
            .map(|r| {
                format!(
                    "{} {}: {} outside [{lo}, {hi}] ({:?})",
                    r.experiment,
                    r.quantity,
                    self.measured(r),
                    self.band
                )
            })
            .collect()
    }
}

/// `x` to three significant figures (two decimals at least for ratios near 1).
pub fn sig3(x: f64) -> String {
    if !x.is_finite() {
        return "—".into();
    }
    if x == 0.0 {
        return "0".into();
    }
    let decimals = (2 - x.abs().log10().floor() as i32).max(0) as usize;
    format!("{x:.decimals$}")
}

fn range(values: impl Iterator<Item = f64>, fmt: impl Fn(f64) -> String) -> String {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    let (a, b) = (fmt(lo), fmt(hi));
    if a == b {
        a
    } else {
        format!("{a}–{b}")
    }
}

fn frequencies(rows: &[&Row]) -> String {
    let mut fs: Vec<f64> = rows.iter().filter_map(|r| frequency(r)).collect();
    fs.dedup();
    if fs.is_empty() {
        return String::new();
    }
    let list: Vec<String> = fs.iter().map(|f| format!("{f}")).collect();
    format!(", {} Hz", list.join(", "))
}

fn summary_line(c: &Claim, rows: &[Row]) -> String {
    let mine = c.rows(rows);
    let (unit, scale) = c.unit;
    let label = if c.label.starts_with("Chen") {
        c.label.to_owned()
    } else {
        format!("{}{}", c.label, frequencies(&mine))
    };
    let paper = match c.paper {
        Some(p) => p.to_owned(),
        None => format!(
            "{} {unit}",
            range(mine.iter().map(|r| r.paper * scale), |x| format!("{x}"))
        ),
    };
    let ours = if c.show_ratio {
        format!("ratio {}", range(mine.iter().map(|r| r.ratio()), sig3))
    } else {
        format!(
            "{} {unit}",
            range(mine.iter().map(|r| r.ours * scale), |x| match c.decimals {
                Some(d) => format!("{x:.d$}"),
                None => sig3(x),
            })
        )
    };
    let asserted = match c.band {
        Band::Ratio(lo, hi) => format!("ratio {lo}–{hi}"),
        Band::Value(0.0, hi) => format!("< {} {unit}", hi * scale),
        Band::Value(lo, hi) => format!("{}–{} {unit}", lo * scale, hi * scale),
    };
    let verdict = if c.holds {
        c.why.to_owned()
    } else {
        format!("the paper's claim does not hold here: {}", c.why)
    };
    format!("| {label} | {paper} | {ours} | {asserted} | {verdict} |")
}

/// The sample rates at which the Table 3.1 loop must diverge, and the one from which it
/// must track, Hz.
pub const UNSTABLE_AT: [f64; 3] = [40e3, 44e3, 45e3];
/// See [`UNSTABLE_AT`].
pub const TRACKS_FROM: f64 = 46.5e3;
/// "Tracks cleanly": max |e| at 10 Hz within this of the paper's 0.375 µm, relative.
pub const TRACKS_WITHIN: f64 = 0.05;

/// Checks the stability claim of the Table 3.1 block on the nonlinear sampled loop at
/// 10 Hz: divergence (NaN or beyond 1 mm) at [`UNSTABLE_AT`], tracking at [`TRACKS_FROM`].
pub fn stability_misses() -> Result<Vec<String>, ReproduceError> {
    let at = |fs| {
        table_3_1_case(
            fs,
            10.0,
            ThresholdConvention::FullWidth,
            Integrator::Trapezoidal,
        )
        .map(|m| m.max_abs_error)
        .map_err(|source| ReproduceError::Params {
            section: "table-3-1 stability",
            source,
        })
    };
    let mut misses = Vec::new();
    for fs in UNSTABLE_AT {
        let e = at(fs)?;
        if !(e.is_nan() || e > 1e3) {
            misses.push(format!("{fs} Hz: max|e| {e} µm, expected divergence"));
        }
    }
    let e = at(TRACKS_FROM)?;
    if (e / 0.375 - 1.0).abs() > TRACKS_WITHIN {
        misses.push(format!("{TRACKS_FROM} Hz: max|e| {e} µm, expected ≈ 0.375"));
    }
    Ok(misses)
}

/// The Table 3.1 block: one row per frequency, the asserted band, the stability claim.
pub fn table_3_1_block(rows: &[Row]) -> String {
    let c = TABLE_3_1;
    let mut s = String::from("| f (Hz) | paper | piezo-hil | ratio |\n|---:|---:|---:|---:|\n");
    for r in c.rows(rows) {
        let f = frequency(r).unwrap_or(f64::NAN);
        let _ = writeln!(
            s,
            "| {f} | {} | {:.4} | {:.3} |",
            r.paper,
            r.ours,
            r.ratio()
        );
    }
    let Band::Ratio(lo, hi) = c.band else {
        unreachable!("Table 3.1 is compared by ratio")
    };
    let unstable: Vec<String> = UNSTABLE_AT.iter().map(|f| format!("{}", f / 1e3)).collect();
    let _ = write!(
        s,
        "\nEvery ratio is asserted within {lo}–{hi}. The sampled loop with kp = 3 diverges at\n\
         {} kHz, and from {} kHz tracks the 10 Hz row within {} %\n\
         (`cargo run -p hil-reproduce --release --example table_3_1 -- stability`).\n",
        unstable.join(", "),
        TRACKS_FROM / 1e3,
        TRACKS_WITHIN * 100.0
    );
    s
}

/// The summary block: one line per [`Claim`].
pub fn papers_block(rows: &[Row]) -> String {
    let mut s =
        String::from("| experiment | paper | ours | asserted | note |\n|---|---|---|---|---|\n");
    for c in claims() {
        s.push_str(&summary_line(&c, rows));
        s.push('\n');
    }
    s
}

/// Every claim the rows and the stability runs miss, one per line (empty: all hold).
pub fn misses(rows: &[Row]) -> Result<Vec<String>, ReproduceError> {
    let mut out: Vec<String> = claims().iter().flat_map(|c| c.misses(rows)).collect();
    out.extend(stability_misses()?);
    Ok(out)
}

fn markers(name: &str) -> (String, String) {
    (
        format!("<!-- reproduce:{name}:begin (written by `hil reproduce --readme`) -->\n"),
        format!("<!-- reproduce:{name}:end -->"),
    )
}

/// `readme` with each block between its markers replaced by `blocks` (name, text).
pub fn splice(
    readme: &str,
    blocks: &[(&str, String)],
    path: &Path,
) -> Result<String, ReproduceError> {
    let mut out = readme.to_owned();
    for (name, text) in blocks {
        let (begin, end) = markers(name);
        let bad = |why: String| ReproduceError::Markers {
            path: path.to_owned(),
            why,
        };
        let b = out
            .find(&begin)
            .ok_or_else(|| bad(format!("no line {}", begin.trim_end())))?
            + begin.len();
        let e = out[b..]
            .find(&end)
            .ok_or_else(|| bad(format!("no {end} after the begin marker")))?
            + b;
        if out[e + end.len()..].contains(&begin) || out[b..e].contains(&begin) {
            return Err(bad(format!("{} appears twice", begin.trim_end())));
        }
        out.replace_range(b..e, text);
    }
    Ok(out)
}

/// Both blocks from `rows`.
pub fn blocks(rows: &[Row]) -> Vec<(&'static str, String)> {
    vec![
        (BLOCKS[0].0, table_3_1_block(rows)),
        (BLOCKS[1].0, papers_block(rows)),
    ]
}

/// Runs [`SECTIONS`], checks every claim, and returns the README text with both blocks
/// rewritten. Fails, writing nothing, when a claim no longer holds.
pub fn regenerate(readme: &str, path: &Path) -> Result<String, ReproduceError> {
    let rows = crate::run::run_sections(&SECTIONS, false, |_, _| Ok(()))?;
    let missed = misses(&rows)?;
    if !missed.is_empty() {
        return Err(ReproduceError::Claims(missed.join("\n")));
    }
    splice(readme, &blocks(&rows), path)
}

/// `hil reproduce --readme PATH`: rewrites the README at `path` in place.
pub fn rewrite(path: &Path) -> Result<(), ReproduceError> {
    let io = |source| ReproduceError::Io {
        path: path.to_owned(),
        source,
    };
    let text = std::fs::read_to_string(path).map_err(io)?;
    let new = regenerate(&text, path)?;
    if new != text {
        std::fs::write(path, new).map_err(io)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(experiment: &str, paper: f64, ours: f64) -> Row {
        Row {
            experiment: experiment.into(),
            quantity: "max |e| (µm)".into(),
            paper,
            ours,
            note: String::new(),
            stated: crate::cases::Stated::Value,
        }
    }

    #[test]
    fn frequency_is_read_from_both_name_shapes() {
        assert_eq!(frequency(&row("Table 3.1 @ 50 Hz", 1.0, 1.0)), Some(50.0));
        assert_eq!(frequency(&row("Chen 34 Hz sine", 1.0, 1.0)), Some(34.0));
        assert_eq!(frequency(&row("Section 2.6 bounds", 1.0, 1.0)), None);
    }

    #[test]
    fn a_row_outside_its_band_is_a_miss_and_no_rows_is_one_too() {
        let rows = vec![
            row("Table 3.1 @ 1 Hz", 1.0, 1.0),
            row("Table 3.1 @ 10 Hz", 1.0, 1.2),
        ];
        let m = TABLE_3_1.misses(&rows);
        assert_eq!(m.len(), 1, "{m:?}");
        assert!(m[0].starts_with("Table 3.1 @ 10 Hz"), "{m:?}");
        assert_eq!(TABLE_3_1.misses(&[]).len(), 1);
        // A name that merely starts the same is not selected.
        assert!(TABLE_3_1
            .rows(&[row("Table 3.1x @ 1 Hz", 1.0, 9.0)])
            .is_empty());
    }

    #[test]
    fn splice_replaces_only_between_markers_and_refuses_missing_ones() {
        let (b, e) = markers("papers");
        let text = format!("head\n{b}old\n{e}\ntail\n");
        let out = splice(&text, &[("papers", "new\n".into())], Path::new("R")).unwrap();
        assert_eq!(out, format!("head\n{b}new\n{e}\ntail\n"));
        assert!(splice("no markers", &[("papers", String::new())], Path::new("R")).is_err());
        let twice = format!("{text}{b}x\n{e}\n");
        assert!(splice(&twice, &[("papers", String::new())], Path::new("R")).is_err());
    }

    #[test]
    fn three_significant_figures() {
        assert_eq!(sig3(1.0496), "1.05");
        assert_eq!(sig3(0.0473), "0.0473");
        assert_eq!(sig3(88.42), "88.4");
        assert_eq!(sig3(2.75), "2.75");
    }
}
