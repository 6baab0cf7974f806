//! The edges: the simulator adapter (ROS 2 and MCAP come with the ROS 2 / HIL work).

pub mod sim;
pub mod sim_agent;
