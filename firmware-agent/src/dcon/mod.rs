//! Dynamic Chain-of-Navigation: the action vocabulary, prompts, answer parsing, landmark alignment
//! and the planning backends that need no model.

pub mod action;
pub mod affordances;
pub mod align;
pub mod expert;
pub mod parse;
pub mod planner;
pub mod prompt;
pub mod request;
pub mod route;

pub use action::{NavAction, DOORWAY};
