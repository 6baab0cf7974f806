//! Fusion and waypoint selection.
//!
//! Paper profile: `m = w_i m_i + w_a m_a + w_t m_t + w_s m_s` on navigable cells, 0 elsewhere.
//! Reference-code profile (the authors' released code): `m = 0.25 (m_s + m_a + m_i + m_t)`, clipped to
//! [0.1, 1] on navigable cells, then 0 within 0.25 m of an obstacle.
//! The waypoint is the argmax over the navigable cells the robot can reach; ties go to the cell
//! nearest the robot, then row-major order.

use super::{
    for_window, Pose2, ValueMaps, Waypoint, Weights, REFERENCE_CLIP, REFERENCE_OBSTACLE_CLEARANCE_M,
};
use crate::map::{GridSpec, Window};

pub fn fuse(v: &mut ValueMaps, win: Window, w: Weights, reference: bool) {
    let spec = v.spec;
    for_window(win, &spec, |i| {
        if !v.navigable[i] {
            v.fused[i] = 0.0;
            return;
        }
        let m = w.semantic * v.semantic[i]
            + w.action * v.action[i]
            + w.trajectory * v.trajectory[i]
            + w.intuition * v.intuition[i];
        v.fused[i] = if reference {
            if v.obstacle_dist[i] < REFERENCE_OBSTACLE_CLEARANCE_M {
                0.0
            } else {
                m.clamp(REFERENCE_CLIP.0, REFERENCE_CLIP.1)
            }
        } else {
            m
        };
    });
}

/// Navigable argmax of `fused` over `win`, with the deterministic tie-break.
pub fn argmax(
    fused: &[f32],
    nav: &[bool],
    spec: &GridSpec,
    win: Window,
    robot: Pose2,
) -> Option<Waypoint> {
    let mut best: Option<(f32, f32, usize)> = None;
    for r in win.r0..win.r1 {
        for c in win.c0..win.c1 {
            let i = spec.index(r, c);
            if !nav[i] {
                continue;
            }
            let v = fused[i];
            // Distances matter only for candidates at least as good as the best so far.
            if best.is_some_and(|(bv, _, _)| v < bv) {
                continue;
            }
            let [x, y] = spec.center(r, c);
            let d2 = (x - robot.x).powi(2) + (y - robot.y).powi(2);
            let better = match best {
                None => true,
                Some((bv, bd, _)) => v > bv || d2 < bd,
            };
            if better {
                best = Some((v, d2, i));
            }
        }
    }
    best.map(|(value, _, i)| {
        let (row, col) = spec.cell_of_index(i);
        let [x, y] = spec.center(row, col);
        Waypoint {
            row,
            col,
            x,
            y,
            value,
        }
    })
}
