//! The simulator side (feature `sim`): the adapter from rendered frames to agent inputs
//! (`adapter`), the agent as a simulator policy (`policy`), and the MCAP export of simulated
//! episodes (`export`), and the score of the map's doorways against the house's (`doorway_score`).

pub mod adapter;
pub mod doorway_score;
pub mod export;
pub mod policy;
#[cfg(feature = "ros2")]
pub mod serve;

pub use adapter::*;
