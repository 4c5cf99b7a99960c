//! Hwang, Jan & Chen's Table I rerun on the printed P-246.70 model ([`table`]), and the
//! linear checks of that model that explain why it does not reproduce ([`analysis`]).
//! The model, forward control and IVSC themselves are `hil_control::hwang`'s.

pub mod analysis;
pub mod table;
