//! Path planning over the decision map.

pub mod astar;

pub use astar::{AStar, Footprint, PlanCosts, PlanError, PlanGrid, PlanParams};
