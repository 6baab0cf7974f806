//! Pixel rays and the camera pose, precomputed so that a frame costs one multiply-add per point.

use crate::config::CameraConfig;
use crate::geom::Pose2;
use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Strided pixel rays in the optical frame, plus the fixed base → optical transform.
#[derive(Debug, Clone)]
pub struct Projector {
    pub width: usize,
    pub height: usize,
    pub stride: usize,
    /// `(pixel index, ray)` with `ray = ((u - cx)/fx, (v - cy)/fy, 1)`.
    rays: Vec<(u32, [f32; 3])>,
    base_to_optical: Isometry3<f32>,
    pub depth_min: f32,
    pub depth_max: f32,
}

/// camera_link (x fwd, y left, z up) → optical (x right, y down, z fwd): columns are the optical axes
/// expressed in camera_link.
fn link_to_optical() -> UnitQuaternion<f32> {
    let m = nalgebra::Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

impl Projector {
    pub fn new(cam: &CameraConfig, stride: usize) -> Self {
        let mut p = Self {
            width: cam.width,
            height: cam.height,
            stride,
            rays: Vec::with_capacity(cam.width.div_ceil(stride) * cam.height.div_ceil(stride)),
            base_to_optical: Isometry3::identity(),
            depth_min: cam.depth_min_m,
            depth_max: cam.depth_max_m,
        };
        p.set_camera(cam);
        p
    }

    /// New intrinsics / extrinsics of the same image size (e.g. from `CameraInfo`); no allocation.
    pub fn set_camera(&mut self, cam: &CameraConfig) {
        debug_assert_eq!((cam.width, cam.height), (self.width, self.height));
        self.rays.clear();
        for v in (0..cam.height).step_by(self.stride) {
            for u in (0..cam.width).step_by(self.stride) {
                let ray = [
                    (u as f32 - cam.cx) / cam.fx,
                    (v as f32 - cam.cy) / cam.fy,
                    1.0,
                ];
                self.rays.push(((v * cam.width + u) as u32, ray));
            }
        }
        let [x, y, z] = cam.extrinsic.xyz;
        let [r, p, yw] = cam.extrinsic.rpy;
        let base_to_link = Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(r, p, yw),
        );
        self.base_to_optical =
            base_to_link * Isometry3::from_parts(Translation3::identity(), link_to_optical());
        self.depth_min = cam.depth_min_m;
        self.depth_max = cam.depth_max_m;
    }

    pub fn rays(&self) -> &[(u32, [f32; 3])] {
        &self.rays
    }

    pub fn bytes(&self) -> usize {
        self.rays.capacity() * std::mem::size_of::<(u32, [f32; 3])>()
    }

    /// `map -> optical` for a base pose on the floor.
    pub fn world_from_optical(&self, pose: Pose2) -> Isometry3<f32> {
        let base = Isometry3::from_parts(
            Translation3::new(pose.x, pose.y, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pose.yaw),
        );
        base * self.base_to_optical
    }

    /// World point of a ray at depth `z`.
    #[inline]
    pub fn to_world(t: &Isometry3<f32>, ray: [f32; 3], z: f32) -> Point3<f32> {
        t * Point3::new(ray[0] * z, ray[1] * z, z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::AgentConfig;

    #[test]
    fn optical_axis_points_forward_and_image_down_is_world_down() {
        let cfg = AgentConfig::embedded();
        let p = Projector::new(&cfg.camera, 1);
        let t = p.world_from_optical(Pose2 {
            x: 1.0,
            y: 2.0,
            yaw: std::f32::consts::FRAC_PI_2,
        });
        let fwd = Projector::to_world(&t, [0.0, 0.0, 1.0], 2.0);
        // yaw 90°: forward is +y in the world
        let [ex, _, ez] = cfg.camera.extrinsic.xyz;
        assert!((fwd.x - 1.0).abs() < 1e-5, "{fwd}");
        assert!((fwd.y - (2.0 + ex + 2.0)).abs() < 1e-5, "{fwd}");
        assert!((fwd.z - ez).abs() < 1e-5, "{fwd}");
        let down = Projector::to_world(&t, [0.0, 1.0, 1.0], 1.0);
        assert!(down.z < ez - 0.9, "{down}");
        let right = Projector::to_world(&t, [1.0, 0.0, 1.0], 1.0);
        assert!(
            right.x > 1.9,
            "image right is robot right (-y in base, +x in world at yaw 90°): {right}"
        );
    }
}
