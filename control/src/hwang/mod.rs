//! Hwang, Jan & Chen, "Piezomechanics using intelligent variable-structure control"
//! (IEEE TIE 2001): the identified P-246.70 model, its inverse, the forward control, the
//! discrete variable-structure control and their combination. Table I is rerun by the
//! `hil-reproduce` crate.
//!
//! - [`model`]: coefficients of Appendix B, the two-branch nonlinearity (2)–(5), (10)
//!   and its exact inverse (11)–(12).
//! - [`plant`](mod@plant): the model as a [`Plant`](crate::Plant) (`p246`), T_c = 0.8 ms.
//! - [`forward`]: the forward control (13)–(15), controller `hwang-forward`.
//! - [`dvsc`]: the DVSC (41)–(51) with the boundary layer (51).
//! - [`ivsc`]: forward + DVSC, controller `ivsc`.
//!
//! Every signal (`u`, `v`, `y`, `r`, `e`) is in µm, as the paper writes them. Where the
//! print is ambiguous or inconsistent the reading taken is stated at the item and
//! collected in docs/hwang.md.

pub mod dvsc;
pub mod forward;
pub mod ivsc;
pub mod model;
pub mod plant;
pub mod spec;
