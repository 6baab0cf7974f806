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
pub mod objects;
pub mod projector;
pub mod synthetic;

pub use projector::Projector;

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
