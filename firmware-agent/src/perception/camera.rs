//! The camera model (`[camera]` in the robot file): pinhole intrinsics, the depth range and the
//! base_link → camera_link extrinsic (metres, roll-pitch-yaw radians).

use crate::params::{count_in_range, in_range, nested, ParamError, Params};

/// Pinhole intrinsics, depth range and the base_link -> camera_link extrinsic.
#[derive(Debug, Clone, serde::Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    pub width: usize,
    pub height: usize,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub depth_min_m: f32,
    pub depth_max_m: f32,
    pub extrinsic: ExtrinsicConfig,
}

impl CameraConfig {
    /// Horizontal field of view in radians, from the intrinsics.
    pub fn hfov(&self) -> f32 {
        2.0 * (self.width as f32 / (2.0 * self.fx)).atan()
    }
}

impl Params for CameraConfig {
    fn validate(&self) -> Result<(), ParamError> {
        count_in_range("width", self.width, 1, 16384)?;
        count_in_range("height", self.height, 1, 16384)?;
        in_range("fx", self.fx, 1.0, 1e5)?;
        in_range("fy", self.fy, 1.0, 1e5)?;
        in_range("cx", self.cx, 0.0, self.width as f32)?;
        in_range("cy", self.cy, 0.0, self.height as f32)?;
        in_range("depth_min_m", self.depth_min_m, 0.0, 100.0)?;
        in_range(
            "depth_max_m",
            self.depth_max_m,
            self.depth_min_m + 0.01,
            100.0,
        )?;
        nested("extrinsic", &self.extrinsic)
    }
}

/// base_link → camera_link: translation (m) and roll, pitch, yaw (rad).
#[derive(Debug, Clone, serde::Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ExtrinsicConfig {
    pub xyz: [f32; 3],
    pub rpy: [f32; 3],
}

impl Params for ExtrinsicConfig {
    fn validate(&self) -> Result<(), ParamError> {
        for (i, v) in self.xyz.iter().enumerate() {
            in_range(&format!("xyz[{i}]"), *v, -10.0, 10.0)?;
        }
        for (i, v) in self.rpy.iter().enumerate() {
            in_range(&format!("rpy[{i}]"), *v, -7.0, 7.0)?;
        }
        Ok(())
    }
}
