//! Command implementations behind `main.rs`'s argument parsing.

pub mod llm_bench;
pub mod planner;
pub mod replay;
pub mod robot;
#[cfg(feature = "sim")]
pub mod sim;
