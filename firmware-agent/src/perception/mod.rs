//! Depth → camera points → world points → height bands → grid updates.
//!
//! For pixel `(u, v)` with depth `z` (metres along the optical axis), the optical-frame point is
//! `p_o = z · ((u - cx)/fx, (v - cy)/fy, 1)`; the world point is `p_w = T_wb · T_bc · R_co · p_o` with
//! `T_wb` the base pose, `T_bc` the configured base_link → camera_link extrinsic and `R_co` the fixed
//! camera_link → optical rotation (REP-103: optical x right = -y, y down = -z, z forward = x).
//! World height `p_w.z` sorts the point: below `floor_min` skipped, up to `floor_max` floor, up to
//! `ceiling` obstacle, above skipped. Floor hits clear the cells along the ray from the robot
//! (Bresenham), obstacle hits add evidence. Invalid depth (NaN, inf, 0) and depth outside the
//! camera's range are skipped and counted.

pub mod boxes;
pub mod camera;
pub mod doorways;
pub mod objects;
pub mod projector;
pub mod synthetic;

pub use camera::{CameraConfig, ExtrinsicConfig};
pub use projector::Projector;

use crate::params::{count_in_range, in_range, ParamError, Params};

/// Counters for one frame (and, summed, for a run).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ObserveStats {
    pub points_used: u64,
    pub depth_invalid: u64,
    pub depth_out_of_range: u64,
    pub out_of_map: u64,
    pub below_floor: u64,
    pub above_ceiling: u64,
    pub floor_hits: u64,
    pub obstacle_hits: u64,
    pub points_truncated: u64,
    pub detections: u64,
    pub detections_too_small: u64,
    pub objects_merged: u64,
    pub objects_created: u64,
}

impl ObserveStats {
    pub fn add(&mut self, o: &ObserveStats) {
        self.points_used += o.points_used;
        self.depth_invalid += o.depth_invalid;
        self.depth_out_of_range += o.depth_out_of_range;
        self.out_of_map += o.out_of_map;
        self.below_floor += o.below_floor;
        self.above_ceiling += o.above_ceiling;
        self.floor_hits += o.floor_hits;
        self.obstacle_hits += o.obstacle_hits;
        self.points_truncated += o.points_truncated;
        self.detections += o.detections;
        self.detections_too_small += o.detections_too_small;
        self.objects_merged += o.objects_merged;
        self.objects_created += o.objects_created;
    }
}

/// Every cell on the segment from `a` to `b` (inclusive of both), Bresenham order.
#[inline]
pub fn for_line(a: (usize, usize), b: (usize, usize), mut f: impl FnMut(usize, usize)) {
    let (mut r, mut c) = (a.0 as isize, a.1 as isize);
    let (r1, c1) = (b.0 as isize, b.1 as isize);
    let dr = (r1 - r).abs();
    let dc = (c1 - c).abs();
    let sr = if r < r1 { 1 } else { -1 };
    let sc = if c < c1 { 1 } else { -1 };
    let mut err = dc - dr;
    loop {
        f(r as usize, c as usize);
        if r == r1 && c == c1 {
            break;
        }
        let e2 = 2 * err;
        if e2 > -dr {
            err -= dr;
            c += sc;
        }
        if e2 < dc {
            err += dc;
            r += sr;
        }
    }
}

/// `[perception]`: how depth and semantics become map cells and object instances.
#[derive(Debug, Clone, serde::Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PerceptionConfig {
    pub pixel_stride: usize,
    pub object_min_cells: usize,
    pub association_overlap: f32,
    /// A detection box marks only its points within `[z_q − band[0], z_q + band[1]]` of the
    /// box's depth quantile `z_q` (the object, not the wall behind it). Label images and masks
    /// narrower than their box are unaffected.
    #[serde(default = "default_box_depth_quantile")]
    pub box_depth_quantile: f32,
    #[serde(default = "default_box_depth_band")]
    pub box_depth_band_m: [f32; 2],
    /// With the object's depth `z` measured by the detector (a `Detection3D`'s position: the
    /// depth at the box centre, so inside the object), the points within
    /// `[z − band[0], z + band[1]]` instead.
    #[serde(default = "default_box_position_band")]
    pub box_position_band_m: [f32; 2],
    /// Distinct frames an object instance needs before it counts as observed (1: at once).
    #[serde(default = "default_object_min_frames")]
    pub object_min_frames: u32,
    /// Doorways from the map's geometry (`[perception.doorways]`).
    #[serde(default)]
    pub doorways: doorways::DoorwayConfig,
}

fn default_object_min_frames() -> u32 {
    3
}

fn default_box_depth_quantile() -> f32 {
    0.25
}

fn default_box_depth_band() -> [f32; 2] {
    [0.3, 0.8]
}

fn default_box_position_band() -> [f32; 2] {
    [0.6, 0.6]
}

impl Params for PerceptionConfig {
    fn validate(&self) -> Result<(), ParamError> {
        count_in_range("pixel_stride", self.pixel_stride, 1, 64)?;
        count_in_range("object_min_cells", self.object_min_cells, 1, 1_000_000)?;
        in_range("association_overlap", self.association_overlap, 0.0, 1.0)?;
        in_range("box_depth_quantile", self.box_depth_quantile, 0.0, 1.0)?;
        count_in_range(
            "object_min_frames",
            self.object_min_frames as usize,
            1,
            1000,
        )?;
        in_range("box_depth_band_m[0]", self.box_depth_band_m[0], 0.0, 100.0)?;
        in_range("box_depth_band_m[1]", self.box_depth_band_m[1], 0.0, 100.0)?;
        in_range(
            "box_position_band_m[0]",
            self.box_position_band_m[0],
            0.0,
            100.0,
        )?;
        in_range(
            "box_position_band_m[1]",
            self.box_position_band_m[1],
            0.0,
            100.0,
        )?;
        crate::params::nested("doorways", &self.doorways)
    }
}
