//! Action value map `m_a`.
//!
//! For `Move Forward` / `Turn Around` / `Turn Right` / `Turn Left`: 1 on the navigable cells whose
//! bearing from the robot lies within ±45° (inclusive) of the heading / heading + π / heading - π/2 /
//! heading + π/2. For `Explore`: 1 on the frontier, the navigable cells with an unknown 4-neighbour.
//! `Approach`: 0 everywhere (the semantic map leads). The robot's own cell has no bearing and gets 0.

use super::cells::{NAVIGABLE, OBSTACLE};
use super::{mark_bearing, Written};
use crate::dcon::NavAction;
use crate::geom::{Cone, Pose2};
use crate::map::{GridSpec, Window};
use std::f32::consts::FRAC_PI_4;

#[allow(clippy::too_many_arguments)]
pub fn compute(
    spec: &GridSpec,
    win: Window,
    robot: Pose2,
    action: NavAction,
    flags: &[u8],
    nav: &[bool],
    out: &mut [f32],
    written: &mut Written,
) {
    let Some(offset) = action.sector_offset() else {
        if action == NavAction::Explore {
            frontier(spec, win, flags, out);
            written.0 = win;
        } else {
            written.zero(out, spec);
        }
        return;
    };
    // The sector pass writes every cell of the window, which holds what was written before.
    written.0 = win;
    let cone = Cone::new(robot.yaw + offset, FRAC_PI_4);
    mark_bearing(spec, win, robot, nav, out, |dx, dy, _| {
        cone.contains(dx, dy)
    });
}

/// 1 on navigable cells with an unknown 4-neighbour, else 0. Every cell ever seen lies inside the
/// window, so a neighbour outside it is unknown; cells beyond the grid edge do not count.
fn frontier(spec: &GridSpec, win: Window, flags: &[u8], out: &mut [f32]) {
    const KNOWN: u8 = NAVIGABLE | OBSTACLE;
    let cols = spec.cols;
    let n = win.cols();
    // Stand-ins for a missing neighbour row or cell: unknown inside the grid, known beyond it.
    let outside = |at_grid_edge: bool| if at_grid_edge { KNOWN } else { 0 };
    let (left_edge, right_edge) = (outside(win.c0 == 0), outside(win.c1 == spec.cols));
    let (pad_up, pad_down) = (outside(win.r0 == 0), outside(win.r1 == spec.rows));
    for r in win.r0..win.r1 {
        let row = |rr: usize| &flags[rr * cols + win.c0..rr * cols + win.c1];
        let here = row(r);
        let up = (r > win.r0).then(|| row(r - 1));
        let down = (r + 1 < win.r1).then(|| row(r + 1));
        let dst = &mut out[r * cols + win.c0..r * cols + win.c1];
        for j in 0..n {
            let u = up.map_or(pad_up, |u| u[j]);
            let d = down.map_or(pad_down, |d| d[j]);
            let l = if j == 0 { left_edge } else { here[j - 1] };
            let rt = if j + 1 == n { right_edge } else { here[j + 1] };
            let unknown_near =
                (u & KNOWN == 0) | (d & KNOWN == 0) | (l & KNOWN == 0) | (rt & KNOWN == 0);
            dst[j] = ((here[j] & NAVIGABLE != 0) & unknown_near) as u8 as f32;
        }
    }
}
