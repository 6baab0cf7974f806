//! Path planning over the decision map.

pub mod astar;

pub use astar::{AStar, Footprint, PlanError, PlanGrid, PlanParams};
