//! Path tracking: the A* path becomes references `(v_ref, ω_ref)` over the smoother's horizon.
//!
//! Both modes aim at a look-ahead point: the first path point at least `lookahead` from the robot,
//! past the closest point reached so far (progress never goes back), else the path's end.
//! - **Pure pursuit**: curvature `κ = 2·y_l / L²` for the look-ahead point at `(x_l, y_l)` in the robot
//!   frame, `L` its distance; `v = v_max / (1 + c_turn·|κ|)`, `ω = κ·v`, and `v` is reduced so `|ω| ≤ ω_max`.
//!   A point behind the robot (`x_l < 0`) is turned to in place.
//! - **Rotate then forward** (the authors' discrete robot): turn in place while the heading error
//!   exceeds `heading_tolerance`, then drive with a proportional heading correction.
//!
//! Near the goal `v ≤ v_max·d/slow_radius` and `v ≤ √(2·a_max·d)` (braking distance); inside
//! `goal_tolerance` the reference is zero. The horizon is filled by rolling the unicycle forward under
//! the tracker's own commands, so the QP sees the turns and the stop coming.

use super::{Limits, Twist};
use crate::values::Pose2;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrackerMode {
    PurePursuit,
    RotateThenForward,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerParams {
    pub mode: TrackerMode,
    pub lookahead_m: f32,
    pub goal_tolerance_m: f32,
    pub heading_tolerance_rad: f32,
    pub slow_radius_m: f32,
    pub turn_slowdown: f32,
}

/// Proportional gain of in-place and heading-correction turns, 1/s.
const K_HEADING: f32 = 2.0;

#[derive(Debug, Clone)]
pub struct Tracker {
    pub params: TrackerParams,
    path: Vec<[f32; 2]>,
    progress: usize,
}

impl Tracker {
    pub fn new(params: TrackerParams, capacity: usize) -> Self {
        Self {
            params,
            path: Vec::with_capacity(capacity),
            progress: 0,
        }
    }

    /// Replaces the path (world points, start first). Points beyond the capacity are dropped and
    /// `false` is returned.
    pub fn set_path(&mut self, points: impl IntoIterator<Item = [f32; 2]>) -> bool {
        self.path.clear();
        self.progress = 0;
        let cap = self.path.capacity();
        let mut complete = true;
        for p in points {
            if self.path.len() == cap {
                complete = false;
                break;
            }
            self.path.push(p);
        }
        complete
    }

    pub fn clear(&mut self) {
        self.path.clear();
        self.progress = 0;
    }

    pub fn path(&self) -> &[[f32; 2]] {
        &self.path
    }

    /// Distance from `pose` to the path's end (infinite without a path).
    pub fn distance_to_goal(&self, pose: Pose2) -> f32 {
        self.path
            .last()
            .map_or(f32::INFINITY, |g| (g[0] - pose.x).hypot(g[1] - pose.y))
    }

    pub fn goal_reached(&self, pose: Pose2) -> bool {
        self.path.is_empty() || self.distance_to_goal(pose) < self.params.goal_tolerance_m
    }

    /// Fills `out` with references for the next `out.len()` ticks, advancing progress for `pose`.
    pub fn references(&mut self, pose: Pose2, l: &Limits, out: &mut [Twist]) {
        self.progress = self.advance(pose, self.progress);
        let mut p = pose;
        let mut progress = self.progress;
        for r in out.iter_mut() {
            progress = self.advance(p, progress);
            *r = self.command(p, progress, l);
            p = Pose2 {
                x: p.x + r.v * p.yaw.cos() * l.dt,
                y: p.y + r.v * p.yaw.sin() * l.dt,
                yaw: p.yaw + r.w * l.dt,
            };
        }
    }

    fn advance(&self, p: Pose2, mut i: usize) -> usize {
        let d = |k: usize| (self.path[k][0] - p.x).hypot(self.path[k][1] - p.y);
        while i + 1 < self.path.len() && d(i + 1) <= d(i) {
            i += 1;
        }
        i
    }

    fn command(&self, p: Pose2, progress: usize, l: &Limits) -> Twist {
        let pp = &self.params;
        let Some(goal) = self.path.last() else {
            return Twist::ZERO;
        };
        let d_goal = (goal[0] - p.x).hypot(goal[1] - p.y);
        if d_goal < pp.goal_tolerance_m {
            return Twist::ZERO;
        }
        let target = self.path[progress..]
            .iter()
            .find(|q| (q[0] - p.x).hypot(q[1] - p.y) >= pp.lookahead_m)
            .unwrap_or(goal);
        let (dx, dy) = (target[0] - p.x, target[1] - p.y);
        let (c, s) = (p.yaw.cos(), p.yaw.sin());
        let (xl, yl) = (c * dx + s * dy, -s * dx + c * dy);
        let alpha = yl.atan2(xl);
        let turn_in_place = |a: f32| Twist {
            v: 0.0,
            w: (K_HEADING * a).clamp(-l.w_max, l.w_max),
        };
        let mut v_cap = l.v_max.min((2.0 * l.a_max * d_goal).sqrt());
        if d_goal < pp.slow_radius_m {
            v_cap = v_cap.min(l.v_max * d_goal / pp.slow_radius_m);
        }
        match pp.mode {
            TrackerMode::PurePursuit => {
                if xl < 0.0 {
                    return turn_in_place(alpha);
                }
                let l2 = (dx * dx + dy * dy).max(1e-6);
                let kappa = 2.0 * yl / l2;
                let mut v = (l.v_max / (1.0 + pp.turn_slowdown * kappa.abs())).min(v_cap);
                if (kappa * v).abs() > l.w_max {
                    v = l.w_max / kappa.abs();
                }
                Twist { v, w: kappa * v }
            }
            TrackerMode::RotateThenForward => {
                if alpha.abs() > pp.heading_tolerance_rad {
                    return turn_in_place(alpha);
                }
                Twist {
                    v: v_cap,
                    w: (K_HEADING * alpha).clamp(-l.w_max, l.w_max),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped TurtleBot 4 limits (0.31 m/s, 1.9 rad/s, 0.9 m/s², 3.2 rad/s², 20 Hz).
    fn limits() -> Limits {
        Limits::from_robot(&crate::config::AgentConfig::embedded().robot)
    }

    fn params(mode: TrackerMode) -> TrackerParams {
        TrackerParams {
            mode,
            lookahead_m: 0.4,
            goal_tolerance_m: 0.1,
            heading_tolerance_rad: 0.35,
            slow_radius_m: 0.6,
            turn_slowdown: 1.0,
        }
    }

    /// Follows an L-shaped path with ideal kinematics and reaches its end.
    #[test]
    fn both_modes_reach_the_end_of_an_l_path() {
        for mode in [TrackerMode::PurePursuit, TrackerMode::RotateThenForward] {
            let l = limits();
            let mut t = Tracker::new(params(mode), 256);
            let pts = (0..=40)
                .map(|k| [k as f32 * 0.05, 0.0])
                .chain((1..=40).map(|k| [2.0, k as f32 * 0.05]));
            assert!(t.set_path(pts));
            let mut p = Pose2::default();
            let mut refs = [Twist::ZERO; 10];
            let mut ticks = 0;
            while !t.goal_reached(p) && ticks < 2000 {
                t.references(p, &l, &mut refs);
                let r = refs[0];
                assert!(r.v.abs() <= l.v_max + 1e-6 && r.w.abs() <= l.w_max + 1e-6);
                p = Pose2 {
                    x: p.x + r.v * p.yaw.cos() * l.dt,
                    y: p.y + r.v * p.yaw.sin() * l.dt,
                    yaw: p.yaw + r.w * l.dt,
                };
                ticks += 1;
            }
            assert!(t.goal_reached(p), "{mode:?} stuck at {p:?}");
            assert!(
                ticks as f32 * l.dt > 4.0 / l.v_max,
                "{mode:?} cannot beat v_max: {ticks} ticks"
            );
        }
    }

    #[test]
    fn slows_near_the_goal_and_turns_to_points_behind() {
        let l = limits();
        let mut t = Tracker::new(params(TrackerMode::PurePursuit), 16);
        t.set_path([[0.0, 0.0], [0.3, 0.0]]);
        let mut refs = [Twist::ZERO; 1];
        t.references(Pose2::default(), &l, &mut refs);
        assert!(refs[0].v < l.v_max * 0.3 / 0.6 + 1e-6, "{:?}", refs[0]);
        t.set_path([[0.0, 0.0], [-1.0, 0.0]]);
        t.references(Pose2::default(), &l, &mut refs);
        assert_eq!(refs[0].v, 0.0);
        assert!(refs[0].w.abs() > 0.5);
        let mut t = Tracker::new(params(TrackerMode::PurePursuit), 2);
        assert!(!t.set_path([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]));
    }
}
