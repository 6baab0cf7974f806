//! Fusion and waypoint selection.
//!
//! Paper profile: `m = w_i m_i + w_a m_a + w_t m_t + w_s m_s` on navigable cells, 0 elsewhere.
//! Reference-code profile (the authors' released code): `m = 0.25 (m_s + m_a + m_i + m_t)`, clipped to
//! [0.1, 1] on navigable cells, then 0 within 0.25 m of an obstacle.
//! The waypoint is the argmax over the navigable cells the robot can reach; ties go to the cell
//! nearest the robot, then row-major order. [`argmax_where`] takes the argmax over a subset
//! (an Approach's cells near the landmark) with the same tie-break.

use super::{ValueMaps, Waypoint, Weights, REFERENCE_CLIP, REFERENCE_OBSTACLE_CLEARANCE_M};
use crate::geom::Pose2;
use crate::map::{GridSpec, Window};

/// Writes the fused map over `win`, per row the largest value over the row's reachable cells into
/// `v.row_max`, and the largest over all navigable cells into `v.fused_max`. Returns the largest over
/// the reachable cells (`None` when no cell is reachable).
pub fn fuse(v: &mut ValueMaps, win: Window, w: Weights, reference: bool) -> Option<f32> {
    let cols = v.spec.cols;
    let (lo, hi) = REFERENCE_CLIP;
    let mut best = f32::NEG_INFINITY;
    let mut all = 0.0f32;
    for r in win.r0..win.r1 {
        let row = r * cols + win.c0..r * cols + win.c1;
        let cells = v.fused[row.clone()]
            .iter_mut()
            .zip(&v.navigable[row.clone()])
            .zip(&v.semantic[row.clone()])
            .zip(&v.action[row.clone()])
            .zip(&v.trajectory[row.clone()])
            .zip(&v.intuition[row.clone()])
            .zip(&v.obstacle_dist[row.clone()]);
        for ((((((out, &nav), &s), &a), &t), &i), &clear) in cells {
            let m = w.semantic * s + w.action * a + w.trajectory * t + w.intuition * i;
            let m = if reference {
                let clipped = if m < lo {
                    lo
                } else if m > hi {
                    hi
                } else {
                    m
                };
                if clear < REFERENCE_OBSTACLE_CLEARANCE_M {
                    0.0
                } else {
                    clipped
                }
            } else {
                m
            };
            *out = if nav { m } else { 0.0 };
        }
        let m = super::lanes::masked_max(&v.fused[row.clone()], &v.reachable[row.clone()]);
        v.row_max[r] = m;
        best = if m > best { m } else { best };
        let a = super::lanes::masked_max(&v.fused[row.clone()], &v.navigable[row]);
        all = if a > all { a } else { all };
    }
    v.fused_max = all;
    (best > f32::NEG_INFINITY).then_some(best)
}

/// The waypoint for the maximum `best` that [`fuse`] returned: among the `candidates` of `win`
/// holding it, the one nearest the robot, first in row-major order on equal distance. Only rows
/// whose `row_max` is `best` are scanned.
pub fn argmax(
    fused: &[f32],
    candidates: &[bool],
    row_max: &[f32],
    best: f32,
    spec: &GridSpec,
    win: Window,
    robot: Pose2,
) -> Option<Waypoint> {
    let cols = spec.cols;
    let mut pick = Pick::default();
    for r in (win.r0..win.r1).filter(|&r| row_max[r] == best) {
        let base = r * cols;
        for c in win.c0..win.c1 {
            let i = base + c;
            if candidates[i] && fused[i] == best {
                pick.offer(best, i, spec, robot);
            }
        }
    }
    pick.waypoint(fused, spec)
}

/// The argmax of `fused` over the cells of `win` that `keep` accepts, with [`argmax`]'s tie-break
/// (one pass over the window; `None` when it accepts none).
pub fn argmax_where(
    fused: &[f32],
    keep: impl Fn(usize) -> bool,
    spec: &GridSpec,
    win: Window,
    robot: Pose2,
) -> Option<Waypoint> {
    let mut pick = Pick::default();
    for r in win.r0..win.r1 {
        let start = r * spec.cols + win.c0;
        for (i, &value) in (start..).zip(&fused[start..r * spec.cols + win.c1]) {
            if keep(i) {
                pick.offer(value, i, spec, robot);
            }
        }
    }
    pick.waypoint(fused, spec)
}

/// The best cell offered so far: the larger value, then the nearer to the robot, then the first
/// offered (cells are offered in row-major order).
#[derive(Default)]
struct Pick(Option<(f32, f32, usize)>);

impl Pick {
    fn offer(&mut self, value: f32, i: usize, spec: &GridSpec, robot: Pose2) {
        let (r, c) = spec.cell_of_index(i);
        let [x, y] = spec.center(r, c);
        let d2 = (x - robot.x).powi(2) + (y - robot.y).powi(2);
        if self
            .0
            .is_none_or(|(bv, bd, _)| value > bv || (value == bv && d2 < bd))
        {
            self.0 = Some((value, d2, i));
        }
    }

    fn waypoint(&self, fused: &[f32], spec: &GridSpec) -> Option<Waypoint> {
        self.0.map(|(_, _, i)| {
            let (row, col) = spec.cell_of_index(i);
            let [x, y] = spec.center(row, col);
            Waypoint {
                row,
                col,
                x,
                y,
                value: fused[i],
            }
        })
    }
}
