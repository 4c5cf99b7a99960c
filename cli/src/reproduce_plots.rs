//! Plots of `hil reproduce` (tracking and error of one case). Without the plotting crate
//! this writes nothing.
use std::path::{Path, PathBuf};

use anyhow::Result;
use hil_control::reproduce::cases::Case;

use crate::reproduce::Trace;

/// Writes the plots of `case` into `dir`; returns the files.
pub fn plot(_dir: &Path, _case: &Case, _trace: &Trace) -> Result<Vec<PathBuf>> {
    Ok(Vec::new())
}
