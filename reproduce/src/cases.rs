//! The `hil reproduce` case list: every published number we check, as an experiment file
//! and a simulator configuration (run by the daemon's own cycle against the simulator,
//! in lockstep) or as a directly computed row. The list is a plain `Vec<Section>` so more
//! sections can be appended.

use hil_control::hysteresis::ThresholdConvention;

/// One compared number.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// Section and case, e.g. `Table 3.1 @ 50 Hz`.
    pub experiment: String,
    /// What is compared, with its unit.
    pub quantity: String,
    /// As printed.
    pub paper: f64,
    /// What we get (NaN: not reached, e.g. never settled).
    pub ours: f64,
    /// How to read the comparison.
    pub note: String,
    /// Whether the paper gives a value or an upper bound.
    pub stated: Stated,
}

/// How a paper states a number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stated {
    /// A value ours should be near: compared as a ratio.
    Value,
    /// An upper bound ("settles in < 3 ms"): ours is below it or not, and a ratio would
    /// read as a miss when it is met.
    Below,
}

impl Row {
    /// `ours / paper`.
    pub fn ratio(&self) -> f64 {
        self.ours / self.paper
    }
}

/// Which number of a run a [`Quantity`] takes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Metric {
    /// max |e| over the evaluation window.
    MaxAbsError,
    /// max |e| over the window as % of this amplitude.
    MaxAbsErrorPercent(f64),
    /// max |u| over the whole run.
    PeakAbsURun,
    /// Settling time into `[evaluation] settling_band`, s.
    SettlingTime,
}

/// One number taken from a run.
#[derive(Clone, Debug, PartialEq)]
pub struct Quantity {
    /// Label with unit.
    pub label: &'static str,
    /// Which number.
    pub metric: Metric,
    /// As printed.
    pub paper: f64,
    /// How to read it.
    pub note: String,
    /// A value or an upper bound.
    pub stated: Stated,
}

/// One run: an experiment file and the simulator configuration it runs against.
#[derive(Clone, Debug, PartialEq)]
pub struct Case {
    /// E.g. `Table 3.1 @ 50 Hz`.
    pub name: String,
    /// Short file-name stem for plots, e.g. `table-3-1-50hz`.
    pub stem: String,
    /// Experiment file (TOML), lockstep.
    pub experiment: String,
    /// Simulator configuration (TOML).
    pub simulator: String,
    /// Numbers taken from it.
    pub quantities: Vec<Quantity>,
    /// Plot tracking and error for this case.
    pub plot: bool,
    /// Output unit of the plant, for plot labels (`µm` or `m`).
    pub unit: &'static str,
}

/// What a section contributes.
pub enum SectionKind {
    /// Runs through the daemon's cycle; `quick` asks for a reduced set.
    Experiments(fn(quick: bool) -> Vec<Case>),
    /// Computed directly (no closed loop).
    Computed(fn() -> Vec<Row>),
}

/// A named group of rows; `--only` matches `name`.
pub struct Section {
    /// Stable name, e.g. `table-3-1`.
    pub name: &'static str,
    /// What it is.
    pub title: &'static str,
    /// How it is produced.
    pub kind: SectionKind,
}

/// Every section, in report order.
pub fn sections() -> Vec<Section> {
    vec![
        Section {
            name: "table-3-1",
            title: "Edardar Table 3.1 (PI + feedforward + inverse, 25 µm sine)",
            kind: SectionKind::Experiments(table_3_1),
        },
        Section {
            name: "table-5-1",
            title: "Edardar Table 5.1 (PI, SMC, H∞; 50 µm range)",
            kind: SectionKind::Experiments(table_5_1),
        },
        Section {
            name: "chen",
            title: "Chen et al. section IV (ADD controller on the Bouc–Wen bimorph)",
            kind: SectionKind::Experiments(chen),
        },
        Section {
            name: "hwang-table-1",
            title: "Hwang, Jan & Chen Table I (P-246.70 model, 36 µm sine, 1250 Hz)",
            kind: SectionKind::Computed(hwang_table_1),
        },
        Section {
            name: "bounds",
            title: "Edardar section 2.6 (inversion-error bounds, Δw = 0.15)",
            kind: SectionKind::Computed(bounds),
        },
    ]
}

const NANO_INVERSE_HALF: &str = "{ thresholds = [0.0, 0.63, 1.27, 2.54, 4.45], weights = [5.88, 1.58, 0.47, 0.98, 0.4], convention = \"half-width\" }";

fn experiment(
    name: &str,
    rate: f64,
    duration: f64,
    evaluation: &str,
    limits: (f64, f64),
    reference: &str,
    controller: &str,
) -> String {
    format!(
        "name = \"{name}\"\nmode = \"lockstep\"\nrate_hz = {rate:.1}\nduration_s = {duration}\n\
         [evaluation]\n{evaluation}\n[limits]\noutput_min = {:.1}\noutput_max = {:.1}\n\
         [reference]\n{reference}\n[controller]\n{controller}\n",
        limits.0, limits.1
    )
}

fn nano_sim(convention: ThresholdConvention) -> String {
    let c = match convention {
        ThresholdConvention::FullWidth => "full-width",
        ThresholdConvention::HalfWidth => "half-width",
    };
    format!("[plant]\nkind = \"nano-op65\"\nweight_perturbation = 0.15\nconvention = \"{c}\"\n")
}

fn table_3_1(quick: bool) -> Vec<Case> {
    crate::table_3_1::TABLE_3_1
        .iter()
        .filter(|(f, _)| !quick || [10.0, 50.0, 200.0].contains(f))
        .map(|&(f, paper)| {
            let duration = f64::max(1.0, 3.0 / f) + 2.0 / f;
            Case {
                name: format!("Table 3.1 @ {f} Hz"),
                stem: format!("table-3-1-{f}hz"),
                experiment: experiment(
                    &format!("table-3-1-{f}hz"),
                    200e3,
                    duration,
                    "last_periods = 2.0",
                    (-20.0, 20.0),
                    &format!("kind = \"sine\"\namplitude = 25.0\nfrequency = {f:.1}"),
                    "kind = \"pi-ff\"\nkp = 3.0\nki = 50.0\ng = 1.0\ninverse = \"nano-op65\"",
                ),
                simulator: nano_sim(ThresholdConvention::FullWidth),
                quantities: vec![Quantity {
                    label: "max |e| (µm)",
                    metric: Metric::MaxAbsError,
                    paper,
                    note: "full-width thresholds, 200 kHz".into(),
                    stated: Stated::Value,
                }],
                plot: f == 50.0,
                unit: "µm",
            }
        })
        .collect()
}

fn table_5_1(quick: bool) -> Vec<Case> {
    use crate::table_5_1::{Column, AMPLITUDE, SETTLE, TABLE_5_1};
    let mut out = Vec::new();
    for (i, row) in TABLE_5_1.iter().enumerate() {
        let f = row.0;
        if quick && ![10.0, 100.0, 1000.0].contains(&f) {
            continue;
        }
        let duration = SETTLE + 2.0 / f;
        let reference = format!("kind = \"sine\"\namplitude = {AMPLITUDE:.1}\nfrequency = {f:.1}");
        for col in Column::ALL {
            let (controller, note) = match col {
                Column::Pi => (
                    format!("kind = \"pi-ff\"\nkp = 3.0\nki = 2500.0\ng = 1.0\ninverse = {NANO_INVERSE_HALF}"),
                    "half-width thresholds (the reading that matches this column)",
                ),
                Column::Smc => (
                    format!("kind = \"smc\"\nk0 = 0.05\nk1 = 7.0\nvelocity = \"plant\"\ninverse = {NANO_INVERSE_HALF}"),
                    "σ1, σ0, μ of section 4.5 (not printed for this table); true velocity",
                ),
                Column::HInfinity => (
                    format!("kind = \"h-infinity\"\ninverse = {NANO_INVERSE_HALF}"),
                    if f < 200.0 {
                        "K_fb(0) ≈ 39.5: no integral action, low-frequency rows do not reproduce"
                    } else {
                        "(5.10), K_ff = 1"
                    },
                ),
            };
            let tag = match col {
                Column::Pi => "pi",
                Column::Smc => "smc",
                Column::HInfinity => "hinf",
            };
            out.push(Case {
                name: format!("Table 5.1 {} @ {f} Hz", col.name()),
                stem: format!("table-5-1-{tag}-{f}hz"),
                experiment: experiment(
                    &format!("table-5-1-{tag}-{f}hz"),
                    200e3,
                    duration,
                    "last_periods = 2.0",
                    (-20.0, 20.0),
                    &reference,
                    &controller,
                ),
                simulator: nano_sim(ThresholdConvention::HalfWidth),
                quantities: vec![Quantity {
                    label: "max |e| (µm)",
                    metric: Metric::MaxAbsError,
                    paper: col.printed(i),
                    note: note.into(),
                    stated: Stated::Value,
                }],
                plot: f == 100.0,
                unit: "µm",
            });
        }
        if [10.0, 100.0].contains(&f) {
            out.push(Case {
                name: format!("Table 5.1 PI (full-width reading) @ {f} Hz"),
                stem: format!("table-5-1-pi-full-width-{f}hz"),
                experiment: experiment(
                    &format!("table-5-1-pi-fw-{f}hz"),
                    200e3,
                    duration,
                    "last_periods = 2.0",
                    (-20.0, 20.0),
                    &reference,
                    "kind = \"pi-ff\"\nkp = 3.0\nki = 2500.0\ng = 1.0\ninverse = \"nano-op65\"",
                ),
                simulator: nano_sim(ThresholdConvention::FullWidth),
                quantities: vec![Quantity {
                    label: "max |e| (µm)",
                    metric: Metric::MaxAbsError,
                    paper: Column::Pi.printed(i),
                    note: "full-width thresholds (Table 3.1's reading): 19–33 % high".into(),
                    stated: Stated::Value,
                }],
                plot: false,
                unit: "µm",
            });
        }
    }
    out
}

fn chen(_quick: bool) -> Vec<Case> {
    use crate::chen::{AMPLITUDE, DURATION, FS};
    let case = |f: f64, cosine: bool| {
        let (shape, phase) = if cosine {
            ("cosine", std::f64::consts::FRAC_PI_2)
        } else {
            ("sine", 0.0)
        };
        let mut quantities = vec![
            Quantity {
                label: "peak |u| (V)",
                metric: Metric::PeakAbsURun,
                paper: 90.0,
                note: "claimed < 90 V; 1 MHz (89.5 V; 90.7 V at 200 kHz)".into(),
                stated: Stated::Below,
            },
            Quantity {
                label: "settling into 1 % (s)",
                metric: Metric::SettlingTime,
                paper: 0.003,
                note: if cosine {
                    "claimed < 3 ms".into()
                } else {
                    "claimed < 3 ms; ours is the last exit from the band: at 1.014 % it leaves it every period".into()
                },
                stated: Stated::Below,
            },
        ];
        quantities.insert(
            0,
            Quantity {
                label: "steady-state max |e| (% of 1 µm)",
                metric: Metric::MaxAbsErrorPercent(AMPLITUDE),
                paper: if cosine { 0.8 } else { 1.0 },
                note: if cosine {
                    "claimed about 0.8 %".into()
                } else {
                    "claimed within 1 %; Fig. 7 puts 1/ε = 3000 at ~33.6 Hz".into()
                },
                stated: if cosine { Stated::Value } else { Stated::Below },
            },
        );
        Case {
            name: format!("Chen {f} Hz {shape}"),
            stem: format!("chen-{f}hz-{shape}"),
            experiment: experiment(
                &format!("chen-{f}hz"),
                FS,
                DURATION,
                &format!("last_periods = 2.0\nsettling_band = {:e}", 0.01 * AMPLITUDE),
                (-112.5, 112.5),
                &format!(
                    "kind = \"sine\"\namplitude = {AMPLITUDE:e}\nfrequency = {f:.1}\nphase = {phase}"
                ),
                "kind = \"chen-add\"",
            ),
            simulator: "[plant]\nkind = \"bimorph\"\n".into(),
            quantities,
            plot: true,
            unit: "m",
        }
    };
    vec![case(30.0, true), case(34.0, false)]
}

fn bounds() -> Vec<Row> {
    use crate::bounds::{example, UD_MAX};
    let fw = example(ThresholdConvention::FullWidth);
    let hw = example(ThresholdConvention::HalfWidth);
    let row = |q: &str, paper: f64, ours: f64, note: &str| Row {
        experiment: "Section 2.6 bounds".into(),
        quantity: q.into(),
        paper,
        ours,
        note: note.into(),
        stated: Stated::Value,
    };
    vec![
        row(
            "max inversion error (µm)",
            3.7,
            fw.max_inversion_error,
            "u_d = 25(1 + sin), full width (half width: see docs)",
        ),
        row(
            "slope–intercept k0",
            0.12,
            fw.slope_intercept.k0,
            "ch. 2 prints 0.12, ch. 4 uses 0.09; printed inputs give 0.08/0.7 = 0.114",
        ),
        row(
            "slope–intercept k1 (µm)",
            8.9,
            fw.slope_intercept.k1,
            "ch. 4 uses 3.6; (2.11) on the printed inputs gives 3.45",
        ),
        row(
            "slope–intercept |d| bound at |u_d| = 50 (µm)",
            8.1,
            fw.slope_intercept.at(UD_MAX),
            "8.1 = 3.6 + 0.09·50, i.e. ch. 4's k0, k1",
        ),
        row(
            "weight–threshold k0",
            0.1282,
            hw.weight_threshold.k0,
            "n Δw Σ|w_inv| = 0.75 · 0.2327; either reading",
        ),
        row(
            "weight–threshold k1 (µm)",
            10.53,
            hw.weight_threshold.k1,
            "half-width r (eq. 2.14 as printed)",
        ),
        row(
            "weight–threshold |d| bound at |u_d| = 50 (µm)",
            17.0,
            hw.weight_threshold.at(UD_MAX),
            "",
        ),
    ]
}

// Computed directly rather than through the daemon: the paper's open-loop "error" is
// u − y and its rows use model internals (branch switching), which an experiment file
// does not expose. `hil run` with plant-sim/presets/p246.toml runs the same controllers.
fn hwang_table_1() -> Vec<Row> {
    let row = |experiment: String, paper: f64, ours: f64, note: String| Row {
        experiment,
        quantity: "max |e| (µm)".into(),
        paper,
        ours,
        note,
        stated: Stated::Value,
    };
    match crate::hwang::table::table_1() {
        Ok(rows) => rows
            .into_iter()
            .map(|r| {
                row(
                    format!("Hwang Table I {} @ {} Hz", r.case, r.frequency_hz),
                    r.paper_um,
                    r.ours_um.unwrap_or(f64::NAN),
                    r.note,
                )
            })
            .collect(),
        Err(e) => vec![row(
            "Hwang Table I".into(),
            f64::NAN,
            f64::NAN,
            format!("not run: {e}"),
        )],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_case_parses_as_toml() {
        for s in sections() {
            if let SectionKind::Experiments(f) = s.kind {
                for c in f(false) {
                    let e: toml::Value = toml::from_str(&c.experiment).expect(&c.experiment);
                    let ctrl: hil_control::spec::ControllerSpec =
                        e["controller"].clone().try_into().expect(&c.experiment);
                    ctrl.build(1e-5).expect(&c.experiment);
                    let sim: toml::Value = toml::from_str(&c.simulator).unwrap();
                    let p: hil_control::spec::PlantSpec = sim["plant"].clone().try_into().unwrap();
                    p.build(1e-5).unwrap();
                }
            }
        }
    }
}
