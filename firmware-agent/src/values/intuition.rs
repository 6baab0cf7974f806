//! Intuition value map `m_i`: 1 on the navigable cells inside the field of view of the direction the
//! multimodal model picked, i.e. bearing within ±HFOV/2 (inclusive) of the view's yaw and distance from
//! the robot at most the depth range. No choice (or `Stop`) gives 0 everywhere.

use super::{for_window, Cone, IntuitionCone, Pose2};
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
        for_window(win, spec, |i| out[i] = 0.0);
        return;
    };
    let r2 = cone.range * cone.range;
    let view = Cone::new(cone.yaw, cone.hfov * 0.5);
    for r in win.r0..win.r1 {
        for c in win.c0..win.c1 {
            let i = spec.index(r, c);
            out[i] = 0.0;
            if !nav[i] {
                continue;
            }
            let [x, y] = spec.center(r, c);
            let (dx, dy) = (x - robot.x, y - robot.y);
            let d2 = dx * dx + dy * dy;
            if d2 < 1e-12 || d2 > r2 {
                continue;
            }
            if view.contains(dx, dy) {
                out[i] = 1.0;
            }
        }
    }
}
