//! Command implementations behind `main.rs`'s argument parsing.

pub mod sim;
