//! The edges: the simulator adapter, ROS 2 messages (CDR), MCAP recording and replay, and the
//! ROS 2 node.

pub mod bag;
pub mod cdr;
pub mod msgs;
pub mod sim;
pub mod sim_agent;
