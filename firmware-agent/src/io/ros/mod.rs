//! ROS 2 messages and how they become agent inputs: message types with their `ros2msg` schemas
//! (`msgs`), CDR (`cdr`), the topic map (`topics`), detector class ids (`classes`), decoding (`decode`), DDS Security settings and the
//! keystore layout (`security`), the access each participant needs (`permissions`), and frame sync — stamp
//! pairing of depth and semantics, pose lookup, drops counted (`sync`).

pub mod cdr;
pub mod classes;
pub mod config;
pub mod decode;
pub mod msgs;
pub mod permissions;
pub mod security;
pub mod sync;
pub mod topics;
