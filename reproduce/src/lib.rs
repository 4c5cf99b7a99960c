//! The published results piezo-hil reproduces, and the command that reruns them.
//!
//! - [`table_3_1`]: Edardar Table 3.1 (PI + feedforward + inverse) and the sampled loop's
//!   stability boundary;
//! - [`table_5_1`]: Edardar Table 5.1 (PI, SMC, H∞ at 50 µm);
//! - [`chen`]: Chen et al.'s 30 Hz cosine and 34 Hz sine on the Bouc–Wen bimorph;
//! - [`bounds`]: the chapter 2 inversion-error bounds against the printed ones;
//! - [`hwang`]: Hwang, Jan & Chen's Table I rerun on the printed model, and the linear
//!   checks that explain it;
//! - [`cases`]: every case as an experiment file and simulator configuration (or a
//!   directly computed row), for `hil reproduce`;
//! - [`run`]: runs the cases through the daemon's own cycle and writes the comparison,
//!   with [`trace`] and [`plots`] for the plotted cases;
//! - [`readme`]: the README's result tables, built from those rows, each claim checked.
//!
//! The maths (plants, controllers, hysteresis) is `hil-control`'s; this crate holds the
//! papers' numbers and the experiment files that rerun them.
#![deny(missing_docs)]

pub mod bounds;
pub mod cases;
pub mod chen;
pub mod hwang;
pub mod plots;
pub mod readme;
pub mod run;
pub mod table_3_1;
pub mod table_5_1;
pub mod trace;

use std::path::PathBuf;

/// Why a reproduction could not run or write its results.
#[derive(Debug, thiserror::Error)]
pub enum ReproduceError {
    /// `--only` named no section.
    #[error("--only {name}: no such section (have: {have})")]
    NoSuchSection {
        /// The name given.
        name: String,
        /// The section names there are.
        have: String,
    },
    /// A case's experiment file does not parse or prepare.
    #[error("{case}: experiment: {source}")]
    Experiment {
        /// The case.
        case: String,
        /// What is wrong with it.
        source: hil_daemon::ConfigError,
    },
    /// A case's simulator configuration does not parse.
    #[error("{case}: simulator: {source}")]
    Simulator {
        /// The case.
        case: String,
        /// What is wrong with it.
        source: hil_plant_sim::ConfigError,
    },
    /// A case's run did not complete.
    #[error("{case}: run ended with {end:?}")]
    RunEnded {
        /// The case.
        case: String,
        /// How it ended instead.
        end: hil_daemon::cycle::EndReason,
    },
    /// A computed section's parameters were refused.
    #[error("{section}: {source}")]
    Params {
        /// The section.
        section: &'static str,
        /// What was refused.
        source: hil_control::ParamError,
    },
    /// A result file could not be written or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A plot could not be drawn.
    #[error("plot: {0}")]
    Plot(#[from] hil_plot::PlotError),
    /// A result the README states no longer holds.
    #[error("README claims that no longer hold:\n{0}")]
    Claims(String),
    /// The README has no section for the tables, or a broken one.
    #[error("{}: {why}", path.display())]
    Markers {
        /// The README.
        path: PathBuf,
        /// What is wrong with its markers.
        why: String,
    },
}
