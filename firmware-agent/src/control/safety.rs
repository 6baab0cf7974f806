//! The safety layer: it trusts neither the planner nor the LLM, only the occupancy grid.
//!
//! The footprint (a parry2d ball of radius `radius`) and the footprint with its margin (`radius +
//! margin`) are swept along two predicted trajectories from the current pose: the smoother's plan,
//! and the command about to be sent held constant for its stopping time `|v|/a_max` plus two ticks
//! (so a wrong plan cannot hide a wall). Every pose is tested against the obstacle cells under it
//! (parry2d cuboids). Two limits follow, with `s` the distance travelled before the bare footprint's
//! first contact and `s_m` the same for the footprint with its margin:
//! - hard: `v ≤ √(2·a_max·(s − ε))`, i.e. the robot can always brake before contact; `s < ε` stops it;
//! - soft: `v ≤ max(v_creep, √(2·a_max·s_m), |v_last| − a_max·dt)`: the margin slows the robot to a
//!   creep near walls, never harder than the acceleration limit (`v_last` the command sent last
//!   tick), and never holds it, so a robot that drifted next to a wall can still drive along or
//!   away from it (a hard margin would freeze it wherever the plan grazes the margin).
//!
//! Turning in place never moves a round footprint into anything and is kept. If the bare footprint
//! already touches an obstacle, only motion away from it is allowed. Unknown cells count as free:
//! the robot must be able to enter unexplored space.

use super::{Limits, Twist};
use crate::geom::Pose2;
use crate::map::{CellClass, WorldMap};
use parry2d::math::{Pose, Vec2};
use parry2d::query::intersection_test;
use parry2d::shape::{Ball, Cuboid};

/// Clearance below which the robot stops outright, metres.
const STOP_CLEARANCE_M: f32 = 0.01;

/// The speed the margin slows the robot to, m/s: slow enough that the hard limit, swept every
/// tick, always has room to brake (0.05 m/s stops within 1.4 mm at 0.9 m/s²).
const CREEP_SPEED_MPS: f32 = 0.05;

#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct SafetyVerdict {
    /// Distance along the predicted motion before the first contact (infinite if none).
    pub clear_m: f32,
    /// The command was slowed.
    pub limited: bool,
    /// Forward motion was stopped.
    pub stopped: bool,
}

/// `[control.safety]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyParams {
    /// Footprint inflation for the collision check, metres (slows to a creep, never holds).
    pub margin_m: f32,
}

impl crate::params::Params for SafetyParams {
    fn validate(&self) -> Result<(), crate::params::ParamError> {
        crate::params::in_range("margin_m", self.margin_m, 0.0, 1.0)
    }
}

#[derive(Debug, Clone)]
pub struct SafetyLayer {
    /// Footprint plus margin.
    footprint: Ball,
    /// The footprint itself.
    bare: Ball,
    cell: Cuboid,
    limits: Limits,
}

impl SafetyLayer {
    pub fn new(radius_m: f32, margin_m: f32, resolution_m: f32, limits: Limits) -> Self {
        Self {
            footprint: Ball::new(radius_m + margin_m),
            bare: Ball::new(radius_m),
            cell: Cuboid::new(Vec2::new(resolution_m * 0.5, resolution_m * 0.5)),
            limits,
        }
    }

    /// Whether the footprint at `p` touches an obstacle cell; also returns the direction (world) from
    /// the robot to the touching cells' mean, for the "move away only" rule.
    fn contact(&self, map: &WorldMap, p: Pose2, ball: &Ball) -> Option<[f32; 2]> {
        let spec = map.spec;
        let r = ball.radius + spec.resolution;
        let lo = spec.cell_of(p.x - r, p.y + r);
        let hi = spec.cell_of(p.x + r, p.y - r);
        let (r0, c0) = lo.unwrap_or_else(|| clamp_cell(&spec, p.x - r, p.y + r));
        let (r1, c1) = hi.unwrap_or_else(|| clamp_cell(&spec, p.x + r, p.y - r));
        let me = Pose::new(Vec2::new(p.x, p.y), p.yaw);
        let mut sum = [0.0f32; 2];
        let mut n = 0;
        for row in r0..=r1 {
            for col in c0..=c1 {
                if map.class(spec.index(row, col)) != CellClass::Obstacle {
                    continue;
                }
                let [cx, cy] = spec.center(row, col);
                let hit =
                    intersection_test(&me, ball, &Pose::new(Vec2::new(cx, cy), 0.0), &self.cell)
                        .map(|h| h.intersecting)
                        .unwrap_or(true);
                if hit {
                    sum[0] += cx - p.x;
                    sum[1] += cy - p.y;
                    n += 1;
                }
            }
        }
        (n > 0).then_some([sum[0] / n as f32, sum[1] / n as f32])
    }

    /// A test of whether the footprint fits at a point, for the tracker's look-ahead: the footprint
    /// with its margin, or the bare footprint when the robot at `pose` already touches with its
    /// margin (every motion would fail the margin test there, including the way out).
    pub fn fits_near<'a>(&'a self, map: &'a WorldMap, pose: Pose2) -> impl Fn(Pose2) -> bool + 'a {
        let ball = if self.contact(map, pose, &self.footprint).is_some() {
            &self.bare
        } else {
            &self.footprint
        };
        move |p| self.contact(map, p, ball).is_none()
    }

    /// Distances travelled along `steps` (commands of `dt` each) from `p` before the first contact
    /// of the footprint with its margin and of the bare footprint (infinite if none).
    fn clearances(
        &self,
        map: &WorldMap,
        mut p: Pose2,
        steps: impl Iterator<Item = Twist>,
    ) -> Clear {
        let dt = self.limits.dt;
        let mut s = 0.0;
        let mut margin = f32::INFINITY;
        for t in steps {
            // Sub-steps keep the footprint from jumping over a cell.
            let sub = ((t.v.abs() * dt) / (self.cell.half_extents.x))
                .ceil()
                .max(1.0) as usize;
            let h = dt / sub as f32;
            for _ in 0..sub {
                let next = Pose2 {
                    x: p.x + t.v * p.yaw.cos() * h,
                    y: p.y + t.v * p.yaw.sin() * h,
                    yaw: p.yaw + t.w * h,
                };
                // The margin ball holds the bare one: until it touches, neither does the bare.
                if margin.is_infinite() && self.contact(map, next, &self.footprint).is_some() {
                    margin = s;
                }
                if margin.is_finite() && self.contact(map, next, &self.bare).is_some() {
                    return Clear { margin, bare: s };
                }
                s += t.v.abs() * h;
                p = next;
            }
        }
        Clear {
            margin,
            bare: f32::INFINITY,
        }
    }

    /// Limits `cmd` so that the robot can stop before any contact along the predicted motion;
    /// `last` is the command sent the tick before.
    pub fn check(
        &self,
        map: &WorldMap,
        pose: Pose2,
        plan: &[Twist],
        cmd: Twist,
        last: Twist,
    ) -> (Twist, SafetyVerdict) {
        let l = &self.limits;
        let cmd = l.sanitize(cmd);
        if let Some(dir) = self.contact(map, pose, &self.bare) {
            let heading = [pose.yaw.cos(), pose.yaw.sin()];
            let toward = cmd.v * (heading[0] * dir[0] + heading[1] * dir[1]) > 0.0;
            let out = if toward {
                Twist { v: 0.0, w: cmd.w }
            } else {
                cmd
            };
            return (
                out,
                SafetyVerdict {
                    clear_m: 0.0,
                    limited: toward,
                    stopped: toward,
                },
            );
        }
        let stop_ticks = ((cmd.v.abs() / l.a_max) / l.dt).ceil() as usize + 2;
        let along_plan = self.clearances(
            map,
            pose,
            std::iter::once(cmd).chain(plan.iter().skip(1).copied()),
        );
        let held = self.clearances(map, pose, std::iter::repeat_n(cmd, stop_ticks));
        let clear = along_plan.bare.min(held.bare);
        let margin = along_plan.margin.min(held.margin);
        let hard = if clear < STOP_CLEARANCE_M {
            0.0
        } else {
            (2.0 * l.a_max * (clear - STOP_CLEARANCE_M)).sqrt()
        };
        let soft = (2.0 * l.a_max * margin)
            .sqrt()
            .max(CREEP_SPEED_MPS)
            .max(l.sanitize(last).v.abs() - l.dv());
        let v_allowed = hard.min(soft);
        if cmd.v.abs() <= v_allowed {
            return (
                cmd,
                SafetyVerdict {
                    clear_m: clear,
                    limited: false,
                    stopped: false,
                },
            );
        }
        let v = cmd.v.signum() * v_allowed;
        (
            Twist { v, w: cmd.w },
            SafetyVerdict {
                clear_m: clear,
                limited: true,
                stopped: v == 0.0,
            },
        )
    }
}

/// First-contact distances of one sweep, metres.
#[derive(Debug, Clone, Copy)]
struct Clear {
    margin: f32,
    bare: f32,
}

fn clamp_cell(spec: &crate::map::GridSpec, x: f32, y: f32) -> (usize, usize) {
    let c = ((x - spec.origin[0]) / spec.resolution)
        .floor()
        .clamp(0.0, (spec.cols - 1) as f32) as usize;
    let rb = ((y - spec.origin[1]) / spec.resolution)
        .floor()
        .clamp(0.0, (spec.rows - 1) as f32) as usize;
    (spec.rows - 1 - rb, c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::wall_map;

    /// The shipped TurtleBot 4 limits (0.31 m/s, 1.9 rad/s, 0.9 m/s², 3.2 rad/s², 20 Hz).
    fn limits() -> Limits {
        Limits::from_robot(&crate::config::AgentConfig::embedded().robot)
    }

    #[test]
    fn slows_then_stops_in_front_of_a_wall_and_lets_the_robot_turn_or_back_off() {
        let m = wall_map(); // wall from x = 2.5
        let s = SafetyLayer::new(0.17, 0.03, 0.05, limits());
        let fwd = Twist { v: 0.31, w: 0.0 };
        let far = Pose2 {
            x: 1.0,
            y: 1.0,
            yaw: 0.0,
        };
        let (t, v) = s.check(&m, far, &[fwd; 10], fwd, fwd);
        assert_eq!(t, fwd);
        assert!(!v.limited && v.clear_m.is_infinite());
        let near = Pose2 {
            x: 2.25,
            y: 1.0,
            yaw: 0.0,
        };
        let (t, v) = s.check(&m, near, &[fwd; 10], fwd, fwd);
        assert!(v.limited && t.v < 0.31, "{t:?} {v:?}");
        assert!(
            t.v * t.v / (2.0 * 0.9) <= v.clear_m + 1e-4,
            "can brake within the clearance"
        );
        let touching = Pose2 {
            x: 2.34,
            y: 1.0,
            yaw: 0.0,
        };
        let (t, v) = s.check(&m, touching, &[fwd; 10], Twist { v: 0.2, w: 0.5 }, fwd);
        assert!(v.stopped && t.v == 0.0 && t.w == 0.5, "{t:?}");
        let (t, _) = s.check(&m, touching, &[], Twist { v: -0.1, w: 0.0 }, Twist::ZERO);
        assert_eq!(t.v, -0.1, "backing away is allowed");
        // A plan that claims to turn away does not hide the wall in front of a fast robot.
        let swerve = [Twist { v: 0.31, w: 1.9 }; 10];
        let (t, v) = s.check(&m, near, &swerve, fwd, fwd);
        assert!(v.limited && t.v < 0.31);
    }

    /// The margin slows but never holds: a robot whose margin is about to graze the wall while its
    /// bare footprint has room creeps on (it used to stop for good, with no way out but a replan),
    /// one aimed at the wall with no room left stops, and driving along the wall is not slowed.
    #[test]
    fn the_margin_slows_to_a_creep_and_the_bare_footprint_stops() {
        let m = wall_map(); // wall from x = 2.5
        let s = SafetyLayer::new(0.17, 0.03, 0.05, limits());
        // Margin ball edge 5 mm from the wall, bare footprint 35 mm.
        let grazing = Pose2 {
            x: 2.295,
            y: 1.0,
            yaw: 0.3,
        };
        let fwd = Twist { v: 0.31, w: 0.0 };
        let creep = Twist {
            v: CREEP_SPEED_MPS,
            w: 0.0,
        };
        let (t, v) = s.check(&m, grazing, &[fwd; 10], fwd, creep);
        assert!(v.limited && !v.stopped, "{t:?} {v:?}");
        assert!((t.v - CREEP_SPEED_MPS).abs() < 1e-6, "{t:?}");
        assert!(t.v * t.v / (2.0 * 0.9) <= v.clear_m - STOP_CLEARANCE_M);
        // Coming in at full speed the margin does not cut to a creep at once; only the bare
        // footprint's braking distance binds.
        let (t, v) = s.check(&m, grazing, &[fwd; 10], fwd, fwd);
        let hard = (2.0 * 0.9 * (v.clear_m - STOP_CLEARANCE_M)).sqrt();
        assert!((t.v - hard).abs() < 1e-6 && t.v > 0.15, "{t:?} {v:?}");
        let along = Pose2 {
            yaw: std::f32::consts::FRAC_PI_2,
            ..grazing
        };
        let (t, v) = s.check(&m, along, &[fwd; 10], fwd, fwd);
        assert_eq!(t, fwd, "{v:?}");
        let no_room = Pose2 {
            x: 2.325,
            y: 1.0,
            yaw: 0.0,
        };
        let (t, v) = s.check(&m, no_room, &[fwd; 10], fwd, fwd);
        assert!(v.stopped && t.v == 0.0, "{t:?} {v:?}");
    }
}
