//! Intuition value map `m_i`: 1 on the navigable cells inside the field of view of the direction the
//! multimodal model picked, i.e. bearing within ±HFOV/2 (inclusive) of the view's yaw and distance from
//! the robot at most the depth range. No choice (or `Stop`) gives 0 everywhere.

use super::{fill_window, mark_bearing, Cone, IntuitionCone, Pose2};
use crate::map::{GridSpec, Window};

pub fn compute(
    spec: &GridSpec,
    win: Window,
    robot: Pose2,
    cone: Option<IntuitionCone>,
    nav: &[bool],
    out: &mut [f32],
) {
    let Some(cone) = cone else {
        fill_window(out, spec, win, 0.0);
        return;
    };
    let r2 = cone.range * cone.range;
    let view = Cone::new(cone.yaw, cone.hfov * 0.5);
    mark_bearing(spec, win, robot, nav, out, |dx, dy, d2| {
        (d2 <= r2) & view.contains(dx, dy)
    });
}
