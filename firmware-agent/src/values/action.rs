//! Action value map `m_a`.
//!
//! For `Move Forward` / `Turn Around` / `Turn Right` / `Turn Left`: 1 on the navigable cells whose
//! bearing from the robot lies within ±45° (inclusive) of the heading / heading + π / heading - π/2 /
//! heading + π/2. For `Explore`: 1 on the frontier, the navigable cells with an unknown 4-neighbour.
//! `Approach`: 0 everywhere (the semantic map leads). The robot's own cell has no bearing and gets 0.

use super::{for_window, Cone, Pose2};
use crate::dcon::NavAction;
use crate::map::{CellClass, GridSpec, Window, WorldMap};
use std::f32::consts::FRAC_PI_4;

pub fn compute(
    map: &WorldMap,
    spec: &GridSpec,
    win: Window,
    robot: Pose2,
    action: NavAction,
    nav: &[bool],
    out: &mut [f32],
) {
    if action == NavAction::Explore {
        for r in win.r0..win.r1 {
            for c in win.c0..win.c1 {
                let i = spec.index(r, c);
                out[i] = if nav[i] && is_frontier(map, spec, r, c) {
                    1.0
                } else {
                    0.0
                };
            }
        }
        return;
    }
    let Some(offset) = action.sector_offset() else {
        for_window(win, spec, |i| out[i] = 0.0);
        return;
    };
    let cone = Cone::new(robot.yaw + offset, FRAC_PI_4);
    for r in win.r0..win.r1 {
        for c in win.c0..win.c1 {
            let i = spec.index(r, c);
            out[i] = 0.0;
            if !nav[i] {
                continue;
            }
            let [x, y] = spec.center(r, c);
            let (dx, dy) = (x - robot.x, y - robot.y);
            if dx * dx + dy * dy < 1e-12 {
                continue;
            }
            if cone.contains(dx, dy) {
                out[i] = 1.0;
            }
        }
    }
}

/// A navigable cell with an unknown 4-neighbour (cells beyond the grid edge do not count).
pub fn is_frontier(map: &WorldMap, spec: &GridSpec, r: usize, c: usize) -> bool {
    let unknown = |rr: usize, cc: usize| map.class(spec.index(rr, cc)) == CellClass::Unknown;
    (r > 0 && unknown(r - 1, c))
        || (r + 1 < spec.rows && unknown(r + 1, c))
        || (c > 0 && unknown(r, c - 1))
        || (c + 1 < spec.cols && unknown(r, c + 1))
}
