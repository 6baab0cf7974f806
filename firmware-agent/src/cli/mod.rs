//! Command implementations behind `main.rs`'s argument parsing.

#[cfg(feature = "sim")]
pub mod bench;
#[cfg(feature = "local-models")]
pub mod llm_bench;
pub mod planner;
pub mod replay;
pub mod robot;
#[cfg(feature = "sim")]
pub mod sim;
