//! A closed-form depth camera for tests and benchmarks: a rectangular room (floor, four walls,
//! ceiling) with axis-aligned boxes inside, each with a label. Depth is z-depth along the optical axis.
//! The simulator crate renders real houses; this exists so the core can be tested on its own.

use super::Projector;
use crate::config::CameraConfig;
use crate::geom::Pose2;

/// An axis-aligned box `[min, max]` with a label index (1-based into the frame's label list).
#[derive(Debug, Clone, Copy)]
pub struct LabelledBox {
    pub min: [f32; 3],
    pub max: [f32; 3],
    pub label: u16,
}

#[derive(Debug, Clone)]
pub struct BoxRoom {
    /// Room interior `[x0, y0]..[x1, y1]`, floor at z = 0, ceiling at `height`.
    pub min: [f32; 2],
    pub max: [f32; 2],
    pub height: f32,
    pub boxes: Vec<LabelledBox>,
}

/// Slab test: entry and exit ray parameters of `o + t·d` through the box.
fn slab(o: [f32; 3], d: [f32; 3], lo: [f32; 3], hi: [f32; 3]) -> (f32, f32) {
    let mut t0 = f32::NEG_INFINITY;
    let mut t1 = f32::INFINITY;
    for k in 0..3 {
        let inv = 1.0 / d[k];
        let (a, b) = ((lo[k] - o[k]) * inv, (hi[k] - o[k]) * inv);
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    (t0, t1)
}

impl BoxRoom {
    /// Renders depth (metres) and per-pixel label ids for the camera at `pose`.
    pub fn render(&self, cam: &CameraConfig, pose: Pose2, depth: &mut [f32], ids: &mut [u16]) {
        let (fx, fy, cx, cy) = (cam.fx, cam.fy, cam.cx, cam.cy);
        let proj = Projector::new(cam, 1);
        let t = proj.world_from_optical(pose);
        let o = t.translation.vector;
        let o = [o.x, o.y, o.z];
        let lo = [self.min[0], self.min[1], 0.0];
        let hi = [self.max[0], self.max[1], self.height];
        for v in 0..proj.height {
            for u in 0..proj.width {
                let ray = nalgebra::Vector3::new((u as f32 - cx) / fx, (v as f32 - cy) / fy, 1.0);
                let d = t.rotation * ray;
                let d = [d.x, d.y, d.z];
                // Leaving the room box gives the wall / floor / ceiling hit.
                let (_, mut best) = slab(o, d, lo, hi);
                let mut label = 0u16;
                for b in &self.boxes {
                    let (t0, t1) = slab(o, d, b.min, b.max);
                    if t0 <= t1 && t0 > 0.0 && t0 < best {
                        best = t0;
                        label = b.label;
                    }
                }
                // `ray` has unit optical z, so the ray parameter is the z-depth.
                depth[v * proj.width + u] = best;
                ids[v * proj.width + u] = label;
            }
        }
    }
}
