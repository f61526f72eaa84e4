//! The tools around detection, none of which runs in the daemon's frame path: ground truth
//! ([`truth`]), accuracy against it ([`eval`]), synthetic frames with exact truth
//! ([`synth`]) and the choice of a recipe's parameters from unlabelled frames ([`tune`]).

pub mod eval;
pub mod synth;
pub mod truth;
pub mod tune;
