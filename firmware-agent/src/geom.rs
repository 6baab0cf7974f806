//! Planar geometry, the leaf every part of the agent imports: [`Pose2`], [`Cone`], [`wrap_angle`],
//! one definition shared with the simulator (crate `instructnav-geom`).

pub use instructnav_geom::{wrap_angle, Cone, Pose2};
