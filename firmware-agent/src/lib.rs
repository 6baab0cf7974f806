//! The InstructNav onboard agent: a deterministic, allocation-free core (perception, fixed-arena
//! maps, the four value maps of the paper, A*) and the edges around it.
//!
//! ```no_run
//! use instructnav_agent::{config::AgentConfig, Agent, Decision, dcon::NavAction};
//! let cfg = AgentConfig::embedded();
//! let mut agent = Agent::new(&cfg).unwrap(); // every arena allocated here
//! # let frame: instructnav_agent::frame::Frame = todo!();
//! agent.observe(&frame).unwrap();            // mapping, no allocation
//! let out = agent.apply(&Decision { action: NavAction::Explore, landmark: None, intuition_yaw: None });
//! let cmd = agent.control(frame.stamp + 0.05);  // 20 Hz: tracker + QP + safety
//! ```

pub mod agent;
pub mod config;
pub mod control;
pub mod dcon;
pub mod frame;
pub mod geom;
pub mod map;
pub mod params;
pub mod perception;
pub mod plan;
pub mod runtime;
pub mod values;

pub use agent::{Agent, AgentError, Decision, MemoryReport, PlanOutcome};
pub mod inspect;
pub mod intuition;
pub mod io;
pub mod viz;

/// A xorshift64 generator for tests: deterministic, no dependency, good enough for random grids.
#[cfg(test)]
pub(crate) fn xorshift(mut x: u64) -> impl FnMut() -> u64 {
    move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    }
}
