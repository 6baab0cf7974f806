//! The ROS 2 node (`instructnav run`, feature `ros2`): the node and its threads (`node`), and the
//! QoS of each kind of topic (`qos`).

mod node;
mod qos;

pub use node::*;
pub use qos::*;
