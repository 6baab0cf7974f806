//! The edges, by concern: ROS 2 messages and ingest (`ros`), MCAP recording and replay (`mcap`),
//! the ROS 2 node (`ros2`, feature `ros2`), the simulator adapter, policy and export (`sim`,
//! feature `sim`), one robot run over ROS inputs shared by replay and the node (`session`), and
//! the CPU detector as a source of detections (`detect`, feature `local-models`), and this
//! process's memory (`process`).

#[cfg(feature = "local-models")]
pub mod detect;
pub mod mcap;
pub mod process;
pub mod ros;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod samples;
pub mod session;
#[cfg(feature = "sim")]
pub mod sim;
