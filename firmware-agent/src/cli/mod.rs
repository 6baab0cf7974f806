//! Command implementations behind `main.rs`'s argument parsing.

pub mod replay;
pub mod robot;
pub mod sim;
