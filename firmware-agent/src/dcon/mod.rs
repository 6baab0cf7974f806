//! Dynamic Chain-of-Navigation: the actions an answer may name, and (with the DCoN work) prompt
//! building, answer parsing and landmark alignment.

pub mod action;

pub use action::{NavAction, DOORWAY};
