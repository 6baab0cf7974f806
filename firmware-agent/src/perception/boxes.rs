//! 2D detector boxes to the per-pixel masks the mapper takes.
//!
//! A box (centre `(cx, cy)` and size `(sx, sy)` in pixels, as `vision_msgs/BoundingBox2D` gives it)
//! covers the pixels `[round(cx − sx/2), round(cx + sx/2)) × [round(cy − sy/2), round(cy + sy/2))`,
//! clipped to the image; it has no mask (the whole box; the mapper keeps only the box's depth
//! pixels near the object's depth, see [`crate::perception::PerceptionConfig`]). `depth_m`, where
//! the detector measured it (a `Detection3D`'s position), is that depth. The robot's ingest of
//! `Detection2DArray` / `Detection3DArray` and the simulator's detector model go through this one
//! function, so both paint objects the same way.

use crate::frame::Detection;

/// A detection with its own mask buffer; [`OwnedDetection::view`] lends it to a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct OwnedDetection {
    pub label: String,
    pub score: f32,
    /// Empty: the whole box.
    pub mask: Vec<u8>,
    pub bbox: [u32; 4],
    /// The object's depth along the optical axis (metres), when the detector measured it.
    pub depth_m: Option<f32>,
}

impl OwnedDetection {
    /// The detection of a box on a `width x height` image, or `None` when the box is empty after
    /// clipping, a coordinate or the score is not finite, or the label is empty.
    pub fn from_box(
        label: &str,
        score: f32,
        center: [f64; 2],
        size: [f64; 2],
        width: usize,
        height: usize,
    ) -> Option<Self> {
        if !(center.iter().chain(&size).all(|v| v.is_finite()))
            || !score.is_finite()
            || label.is_empty()
        {
            return None;
        }
        let (w, h) = (width as u32, height as u32);
        let clip = |v: f64, hi: u32| (v.round().max(0.0) as u32).min(hi);
        let u0 = clip(center[0] - size[0] / 2.0, w);
        let u1 = clip(center[0] + size[0] / 2.0, w);
        let v0 = clip(center[1] - size[1] / 2.0, h);
        let v1 = clip(center[1] + size[1] / 2.0, h);
        if u1 <= u0 || v1 <= v0 {
            return None;
        }
        Some(Self {
            label: label.to_string(),
            score,
            mask: Vec::new(),
            bbox: [u0, v0, u1, v1],
            depth_m: None,
        })
    }

    /// The same detection with the object's measured depth; a depth that is not finite and
    /// positive is left out.
    pub fn with_depth(mut self, z: f64) -> Self {
        self.depth_m = (z.is_finite() && z > 0.0).then_some(z as f32);
        self
    }

    pub fn view(&self) -> Detection<'_> {
        Detection {
            label: &self.label,
            score: self.score,
            mask: &self.mask,
            bbox: self.bbox,
            depth_m: self.depth_m,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_clip_to_the_image_and_bad_ones_are_dropped() {
        let d = OwnedDetection::from_box("chair", 0.8, [2.0, 2.0], [4.0, 2.0], 8, 6).unwrap();
        assert_eq!(d.bbox, [0, 1, 4, 3]);
        assert!(d.mask.is_empty(), "a box is its whole box");
        let d = OwnedDetection::from_box("chair", 0.8, [7.0, 5.0], [10.0, 10.0], 8, 6).unwrap();
        assert_eq!(d.bbox, [2, 0, 8, 6]);
        assert!(OwnedDetection::from_box("chair", 0.8, [20.0, 2.0], [4.0, 2.0], 8, 6).is_none());
        assert!(
            OwnedDetection::from_box("chair", 0.8, [f64::NAN, 2.0], [4.0, 2.0], 8, 6).is_none()
        );
        assert!(OwnedDetection::from_box("", 0.8, [2.0, 2.0], [4.0, 2.0], 8, 6).is_none());
        assert!(
            OwnedDetection::from_box("chair", f32::NAN, [2.0, 2.0], [4.0, 2.0], 8, 6).is_none()
        );
        let d = OwnedDetection::from_box("chair", 0.8, [2.0, 2.0], [4.0, 2.0], 8, 6).unwrap();
        assert_eq!(d.clone().with_depth(1.5).depth_m, Some(1.5));
        assert_eq!(d.clone().with_depth(f64::NAN).depth_m, None);
        assert_eq!(d.with_depth(0.0).depth_m, None);
    }
}
