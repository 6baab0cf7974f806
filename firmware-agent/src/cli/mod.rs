//! Command implementations behind `main.rs`'s argument parsing.

pub mod llm_bench;
pub mod replay;
pub mod robot;
pub mod sim;
