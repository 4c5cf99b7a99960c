//! Identification maths for piezo-hil: from recorded excitation runs to models the
//! simulator and the controllers take.
//!
//! - [`pi`]: Prandtl–Ishlinskii play weights from a quasi-static loop by least squares
//!   under the constraints that keep the model invertible (Kuhnen), with [`nnls`].
//! - [`frf`]: frequency responses from stepped sines (per-frequency sine fits with a
//!   confidence band) and from broadband records (Welch, H1, coherence); resonance and
//!   −3 dB bandwidth.
//! - [`bouc_wen`]: Chen et al.'s Bouc–Wen parameters from a quasi-static loop.
//! - [`tf`]: a continuous transfer function of chosen order fitted to a frequency
//!   response (Levy, then Sanathanan–Koerner iterations).
//!
//! Everything takes plain slices; nothing here reads or writes files. Every fit refuses a
//! record that cannot determine it, saying what is missing, rather than fit it silently.
#![deny(missing_docs)]

pub mod bouc_wen;
pub mod error;
pub mod fft;
pub mod frf;
pub mod nnls;
pub mod pi;
pub mod tf;

pub use error::IdentifyError;
