//! The ROS 2 node (`instructnav run`, feature `ros2`): the node and its threads (`node`), the
//! QoS of each kind of topic (`qos`), and the CPU detector node (`detector`, `instructnav detect
//! --live`, also feature `local-models`), and the keystore for DDS Security (`keystore`, feature
//! `security`).

#[cfg(feature = "local-models")]
pub mod detector;
#[cfg(feature = "security")]
pub mod keystore;
mod node;
mod qos;

pub use node::*;
pub use qos::*;
