//! Sensor frame views, borrowed from whoever owns the buffers (ROS message, simulator, replay): no
//! copies. Depth and semantics are registered to the same `width x height` pixel grid.

use crate::geom::Pose2;

/// Depth image, row-major.
#[derive(Debug, Clone, Copy)]
pub enum DepthView<'a> {
    /// `32FC1`: metres; NaN, ±inf and 0 are invalid.
    Metres(&'a [f32]),
    /// `16UC1`: millimetres; 0 is invalid.
    Millimetres(&'a [u16]),
}

impl DepthView<'_> {
    pub fn len(&self) -> usize {
        match self {
            DepthView::Metres(d) => d.len(),
            DepthView::Millimetres(d) => d.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Depth at pixel `i` in metres (NaN when the pixel has no reading).
    #[inline]
    pub fn metres(&self, i: usize) -> f32 {
        match self {
            DepthView::Metres(d) => d[i],
            DepthView::Millimetres(d) => match d[i] {
                0 => f32::NAN,
                mm => mm as f32 * 1e-3,
            },
        }
    }
}

/// One detection: a label and a mask over the depth pixel grid, limited to a box.
#[derive(Debug, Clone, Copy)]
pub struct Detection<'a> {
    pub label: &'a str,
    pub score: f32,
    /// `width x height`, non-zero inside the object; empty: the whole box.
    pub mask: &'a [u8],
    /// `[u0, v0, u1, v1)`, pixels; clipped to the image.
    pub bbox: [u32; 4],
    /// The object's depth along the optical axis (metres), when the detector measured it (a
    /// `Detection3D`'s position); the box's points are banded around it instead of a quantile.
    pub depth_m: Option<f32>,
}

/// Per-pixel semantics of a frame.
#[derive(Debug, Clone, Copy, Default)]
pub enum Semantics<'a> {
    #[default]
    None,
    /// Detector output (`vision_msgs/Detection2DArray` / `Detection3DArray`, boxes or masks).
    Masks(&'a [Detection<'a>]),
    /// A label image: pixel value `k > 0` means `labels[k - 1]`, 0 means nothing (simulator, a
    /// segmentation model's output).
    LabelImage {
        ids: &'a [u16],
        labels: &'a [&'a str],
    },
}

/// One synchronised observation.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    /// Seconds on the recording / robot clock.
    pub stamp: f64,
    /// `map -> base_link` on the floor plane.
    pub pose: Pose2,
    pub width: usize,
    pub height: usize,
    pub depth: DepthView<'a>,
    /// `rgb8`, `width x height x 3`, optional (the map does not need it).
    pub rgb: Option<&'a [u8]>,
    pub semantics: Semantics<'a>,
}

/// Why a frame was rejected outright (nothing in it was used).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error, serde::Serialize)]
pub enum FrameError {
    #[error("frame is {got_w}x{got_h} but the camera is configured as {want_w}x{want_h}")]
    SizeMismatch {
        got_w: usize,
        got_h: usize,
        want_w: usize,
        want_h: usize,
    },
    #[error("depth buffer holds {got} pixels, expected {want}")]
    DepthLength { got: usize, want: usize },
    #[error("semantic buffer holds {got} pixels, expected {want}")]
    SemanticsLength { got: usize, want: usize },
    #[error("pose is not finite")]
    BadPose,
    #[error("robot pose is outside the map arena (the map refuses rather than grows)")]
    RobotOutsideMap,
}
