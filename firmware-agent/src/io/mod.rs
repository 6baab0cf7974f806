//! The edges: the simulator adapter, ROS 2 messages (CDR), MCAP recording and replay, and the
//! ROS 2 node.

pub mod bag;
pub mod cdr;
pub mod ingest;
pub mod msgs;
#[cfg(feature = "sim")]
pub mod record;
pub mod replay;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod session;
#[cfg(feature = "sim")]
pub mod sim;
#[cfg(feature = "sim")]
pub mod sim_agent;
