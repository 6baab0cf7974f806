//! Path tracking: the A* path becomes references `(v_ref, ω_ref)` over the smoother's horizon.
//!
//! Both modes aim at a look-ahead point: the first path point at least `lookahead` from the robot,
//! past the closest point reached so far (progress never goes back), else the path's end, chosen
//! at the robot's pose and held over the horizon's roll-out. The look-ahead shrinks to the farthest
//! of the path points up to there that the robot can drive to without its footprint touching an
//! obstacle — along the pure-pursuit arc, or the straight line after a turn in place.
//! - **Pure pursuit**: curvature `κ = 2·y_l / L²` for the look-ahead point at `(x_l, y_l)` in the robot
//!   frame, `L` its distance; on a turn tighter than `turn_min_radius` the speed is scaled by the
//!   radius, `v = v_max · min(1, 1 / (r_min·|κ|))` (Nav2's curvature regulation), `ω = κ·v`, and
//!   `v` is reduced so `|ω| ≤ ω_max`. A point more than `rotate_to_heading` off the heading (at
//!   most 90°: behind the robot) is turned to in place at up to `ω_max`, as Nav2's regulated pure
//!   pursuit does, and held until the turn ends.
//! - **Rotate then forward** (the authors' discrete robot): turn in place while the heading error
//!   exceeds `heading_tolerance`, then drive with a proportional heading correction.
//!
//! Near the goal `v ≤ v_max·d/slow_radius` and `v ≤ √(2·a_max·d)` (braking distance); inside
//! `goal_tolerance` the reference is zero. The horizon is filled by rolling the unicycle forward under
//! the tracker's own commands, so the QP sees the turns and the stop coming. Why each of these rules
//! is there (what went wrong without it) is in `docs/control.md`.

use super::{Limits, Twist};
use crate::geom::Pose2;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrackerMode {
    PurePursuit,
    RotateThenForward,
}

/// `[control.tracker]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackerParams {
    /// `"pure-pursuit"` or `"rotate-then-forward"` (the authors' discrete-robot style).
    pub mode: TrackerMode,
    pub lookahead_m: f32,
    pub goal_tolerance_m: f32,
    pub heading_tolerance_rad: f32,
    pub rotate_to_heading_rad: f32,
    pub slow_radius_m: f32,
    pub turn_min_radius_m: f32,
}

impl crate::params::Params for TrackerParams {
    fn validate(&self) -> Result<(), crate::params::ParamError> {
        use crate::params::in_range;
        in_range("lookahead_m", self.lookahead_m, 0.01, 10.0)?;
        in_range("goal_tolerance_m", self.goal_tolerance_m, 0.0, 5.0)?;
        in_range(
            "heading_tolerance_rad",
            self.heading_tolerance_rad,
            0.0,
            3.2,
        )?;
        in_range(
            "rotate_to_heading_rad",
            self.rotate_to_heading_rad,
            0.0,
            3.2,
        )?;
        in_range("slow_radius_m", self.slow_radius_m, 0.001, 10.0)?;
        in_range("turn_min_radius_m", self.turn_min_radius_m, 0.0, 100.0)
    }
}

/// Proportional gain of in-place and heading-correction turns, 1/s.
const K_HEADING: f32 = 2.0;

/// The shortest look-ahead the fit test may shrink to: two cells.
pub const MIN_LOOKAHEAD_M: f32 = 0.1;

#[derive(Debug, Clone)]
pub struct Tracker {
    pub params: TrackerParams,
    path: Vec<[f32; 2]>,
    progress: usize,
    /// The path index an in-place turn is turning toward, held until the turn ends.
    turning_to: Option<usize>,
}

impl Tracker {
    pub fn new(params: TrackerParams, capacity: usize) -> Self {
        Self {
            params,
            path: Vec::with_capacity(capacity),
            progress: 0,
            turning_to: None,
        }
    }

    /// Replaces the path (world points, start first). Points beyond the capacity are dropped and
    /// `false` is returned.
    pub fn set_path(&mut self, points: impl IntoIterator<Item = [f32; 2]>) -> bool {
        self.path.clear();
        self.progress = 0;
        self.turning_to = None;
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
        self.turning_to = None;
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
    /// `fits` says whether the footprint fits at a pose (the map's test); the look-ahead found for
    /// `pose` with it serves the whole horizon.
    pub fn references(
        &mut self,
        pose: Pose2,
        l: &Limits,
        out: &mut [Twist],
        fits: impl Fn(Pose2) -> bool,
    ) {
        if self.path.is_empty() {
            out.fill(Twist::ZERO);
            return;
        }
        self.progress = self.advance(pose, self.progress);
        let index = match self.turning_to.filter(|&k| k >= self.progress) {
            Some(k) => k,
            None => {
                let lookahead = self.clear_lookahead(pose, self.progress, &fits);
                self.target_index(pose, self.progress, lookahead)
            }
        };
        let target = self.path[index];
        self.turning_to = self.turns_in_place(pose, target).then_some(index);
        let mut p = pose;
        for r in out.iter_mut() {
            *r = self.command(p, target, l);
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

    /// Index of the look-ahead point for `lookahead` from `p`: the first path point past `progress`
    /// at least that far, else the path's end.
    fn target_index(&self, p: Pose2, progress: usize, lookahead: f32) -> usize {
        self.path[progress..]
            .iter()
            .position(|q| (q[0] - p.x).hypot(q[1] - p.y) >= lookahead)
            .map_or(self.path.len() - 1, |k| progress + k)
    }

    /// The look-ahead distance for `p`: the configured one if the robot can drive to its point,
    /// else the distance to the farthest path point before it that it can drive to, but at least
    /// [`MIN_LOOKAHEAD_M`] (the safety layer guards the rest). A look-ahead point a few mm away
    /// is passed within one step of the horizon's roll-out, whose later references then turned
    /// the other way: the smoother averaged the two and the robot stood still, turning neither way.
    fn clear_lookahead(&self, p: Pose2, progress: usize, fits: &impl Fn(Pose2) -> bool) -> f32 {
        let lookahead = self.params.lookahead_m;
        if self.path.is_empty() || lookahead <= MIN_LOOKAHEAD_M {
            return lookahead;
        }
        let far = self.target_index(p, progress, lookahead);
        let near = self.target_index(p, progress, MIN_LOOKAHEAD_M).min(far);
        let dist = |k: usize| (self.path[k][0] - p.x).hypot(self.path[k][1] - p.y);
        for k in (near..=far).rev() {
            if self.drivable(p, self.path[k], fits) {
                return if k == far {
                    lookahead
                } else {
                    dist(k).max(MIN_LOOKAHEAD_M)
                };
            }
        }
        MIN_LOOKAHEAD_M
    }

    /// Whether the footprint fits all along the motion toward `target`: the pure-pursuit arc
    /// (tangent to the heading, through the target), or after a turn in place the straight line
    /// (target behind the robot, or the rotate-then-forward mode). Sampled every 2.5 cm.
    fn drivable(&self, p: Pose2, target: [f32; 2], fits: &impl Fn(Pose2) -> bool) -> bool {
        const STEP_M: f32 = 0.025;
        let (dx, dy) = (target[0] - p.x, target[1] - p.y);
        let (c, s) = (p.yaw.cos(), p.yaw.sin());
        let [xl, yl] = robot_frame(p, target);
        let l2 = dx * dx + dy * dy;
        let arc = self.params.mode == TrackerMode::PurePursuit
            && yl.atan2(xl).abs() <= self.rotate_limit();
        let kappa = 2.0 * yl / l2.max(1e-9);
        // Arc length to the target: the arc turns through twice the angle between heading and chord.
        let length = if arc && kappa.abs() > 1e-4 {
            2.0 * yl.atan2(xl) / kappa
        } else {
            l2.sqrt()
        };
        let n = (length / STEP_M).ceil().max(1.0) as usize;
        (1..=n).all(|i| {
            let t = length * i as f32 / n as f32;
            let q = if !arc {
                Pose2 {
                    x: p.x + dx * t / length.max(1e-9),
                    y: p.y + dy * t / length.max(1e-9),
                    yaw: dy.atan2(dx),
                }
            } else if kappa.abs() > 1e-4 {
                let phi = kappa * t;
                let (fx, fy) = (phi.sin() / kappa, (1.0 - phi.cos()) / kappa);
                Pose2 {
                    x: p.x + c * fx - s * fy,
                    y: p.y + s * fx + c * fy,
                    yaw: p.yaw + phi,
                }
            } else {
                Pose2 {
                    x: p.x + c * t,
                    y: p.y + s * t,
                    yaw: p.yaw,
                }
            };
            fits(q)
        })
    }

    /// Whether the reference toward `target` from `p` is a turn in place (pure pursuit: the point
    /// is more than `rotate_to_heading` off the heading).
    fn turns_in_place(&self, p: Pose2, target: [f32; 2]) -> bool {
        let [xl, yl] = robot_frame(p, target);
        self.params.mode == TrackerMode::PurePursuit
            && !self.goal_reached(p)
            && yl.atan2(xl).abs() > self.rotate_limit()
    }

    /// How far off the heading a look-ahead point is turned to in place (at most 90°: behind).
    fn rotate_limit(&self) -> f32 {
        self.params
            .rotate_to_heading_rad
            .min(std::f32::consts::FRAC_PI_2)
    }

    /// The reference at `p` toward look-ahead point `target`.
    fn command(&self, p: Pose2, target: [f32; 2], l: &Limits) -> Twist {
        let pp = &self.params;
        let Some(goal) = self.path.last() else {
            return Twist::ZERO;
        };
        let d_goal = (goal[0] - p.x).hypot(goal[1] - p.y);
        if d_goal < pp.goal_tolerance_m {
            return Twist::ZERO;
        }
        let [xl, yl] = robot_frame(p, target);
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
                if alpha.abs() > self.rotate_limit() {
                    return turn_in_place(alpha);
                }
                let (dx, dy) = (target[0] - p.x, target[1] - p.y);
                let l2 = (dx * dx + dy * dy).max(1e-6);
                let kappa = 2.0 * yl / l2;
                let regulated = (1.0 / (pp.turn_min_radius_m * kappa.abs()).max(1e-6)).min(1.0);
                let mut v = (l.v_max * regulated).min(v_cap);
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

/// `target` in the frame of the robot at `p`: x ahead, y to the left.
fn robot_frame(p: Pose2, target: [f32; 2]) -> [f32; 2] {
    let (dx, dy) = (target[0] - p.x, target[1] - p.y);
    let (c, s) = (p.yaw.cos(), p.yaw.sin());
    [c * dx + s * dy, -s * dx + c * dy]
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
            rotate_to_heading_rad: 0.785,
            slow_radius_m: 0.6,
            turn_min_radius_m: 0.9,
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
                t.references(p, &l, &mut refs, |_| true);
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
        t.references(Pose2::default(), &l, &mut refs, |_| true);
        assert!(refs[0].v < l.v_max * 0.3 / 0.6 + 1e-6, "{:?}", refs[0]);
        t.set_path([[0.0, 0.0], [-1.0, 0.0]]);
        t.references(Pose2::default(), &l, &mut refs, |_| true);
        assert_eq!(refs[0].v, 0.0);
        assert!(refs[0].w.abs() > 0.5);
        let mut t = Tracker::new(params(TrackerMode::PurePursuit), 2);
        assert!(!t.set_path([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]));
    }

    /// Curvature regulation: an arc wider than `turn_min_radius` is driven at full speed, a
    /// tighter one at `v_max · r / r_min`.
    #[test]
    fn only_turns_tighter_than_the_minimum_radius_slow_the_robot() {
        let l = limits();
        let arc = |radius: f32| {
            // Points on a circle through the robot, tangent to its heading (centre at (0, r)).
            let mut t = Tracker::new(params(TrackerMode::PurePursuit), 256);
            t.set_path((0..=60).map(|k| {
                let phi = k as f32 * 0.02 / radius;
                [radius * phi.sin(), radius * (1.0 - phi.cos())]
            }));
            let mut refs = [Twist::ZERO; 1];
            t.references(Pose2::default(), &l, &mut refs, |_| true);
            refs[0]
        };
        let wide = arc(2.0);
        assert!((wide.v - l.v_max).abs() < 1e-4, "{wide:?}");
        assert!((wide.w - wide.v / 2.0).abs() < 0.01, "{wide:?}");
        let tight = arc(0.45);
        assert!((tight.v - l.v_max * 0.45 / 0.9).abs() < 0.01, "{tight:?}");
        assert!((tight.w * 0.45 - tight.v).abs() < 0.01, "{tight:?}");
    }

    /// An in-place turn keeps its direction until it ends, on random paths between random boxes
    /// (the fit test's look-ahead depends on the heading; re-chosen every tick, the point swung
    /// from one side to the other and the robot turned back and forth on the spot).
    #[test]
    fn an_in_place_turn_never_reverses() {
        use crate::control::safety::SafetyLayer;
        let l = limits();
        let mut next = crate::xorshift(0x853c_49e6_748f_ea9bu64);
        let mut rnd = move |n: u64| next() % n;
        let (mut turns, mut reversals) = (0, 0);
        for _case in 0..60 {
            let boxes: Vec<(usize, usize)> = (0..6)
                .map(|_| (rnd(34) as usize, rnd(54) as usize))
                .collect();
            let map = crate::control::test_map(|r, c| {
                boxes
                    .iter()
                    .any(|&(br, bc)| (br..br + 6).contains(&r) && (bc..bc + 6).contains(&c))
            });
            let safety = SafetyLayer::new(0.17, 0.03, map.spec.resolution, l);
            // A polyline through random free points, sampled every 5 cm.
            let free = |p: [f32; 2]| {
                let at = Pose2 {
                    x: p[0],
                    y: p[1],
                    yaw: 0.0,
                };
                safety.fits_near(&map, at)(at)
            };
            let corners: Vec<[f32; 2]> = (0..40)
                .map(|_| [0.3 + rnd(240) as f32 * 0.01, 0.3 + rnd(140) as f32 * 0.01])
                .filter(|&p| free(p))
                .take(4)
                .collect();
            if corners.len() < 2 {
                continue;
            }
            let mut pts = vec![corners[0]];
            for w in corners.windows(2) {
                let n = ((w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]) / 0.05).ceil() as usize;
                pts.extend((1..=n).map(|k| {
                    let t = k as f32 / n as f32;
                    [
                        w[0][0] + (w[1][0] - w[0][0]) * t,
                        w[0][1] + (w[1][1] - w[0][1]) * t,
                    ]
                }));
            }
            let mut t = Tracker::new(params(TrackerMode::PurePursuit), 1024);
            t.set_path(pts.iter().copied());
            let mut p = Pose2 {
                x: corners[0][0],
                y: corners[0][1],
                yaw: rnd(628) as f32 * 0.01,
            };
            let mut refs = [Twist::ZERO; 10];
            let mut last_turn = 0.0f32;
            for _ in 0..1500 {
                if t.goal_reached(p) {
                    break;
                }
                let fits = safety.fits_near(&map, p);
                t.references(p, &l, &mut refs, &fits);
                let r = refs[0];
                if r.v == 0.0 && r.w != 0.0 {
                    turns += 1;
                    if last_turn * r.w < 0.0 {
                        reversals += 1;
                    }
                    last_turn = r.w;
                } else {
                    last_turn = 0.0;
                }
                p = Pose2 {
                    x: p.x + r.v * p.yaw.cos() * l.dt,
                    y: p.y + r.v * p.yaw.sin() * l.dt,
                    yaw: p.yaw + r.w * l.dt,
                };
            }
        }
        assert!(turns > 100, "the cases turn in place ({turns} ticks)");
        assert_eq!(
            reversals, 0,
            "{reversals} reversals in {turns} in-place ticks"
        );
    }

    /// A path that keeps 0.225 m from a box while turning round its corner: pure pursuit with the
    /// full look-ahead cuts the corner into the footprint's margin; with the map's fit test the
    /// look-ahead shrinks there and the footprint keeps clear, and the robot still gets round.
    #[test]
    fn the_look_ahead_does_not_cut_a_corner_into_an_obstacle() {
        use crate::control::safety::SafetyLayer;
        let l = limits();
        // The box: x < 1 m, y > 1 m.
        let map = crate::control::test_map(|r, c| r < 20 && c < 20);
        let (radius, margin) = (0.17, 0.03);
        let safety = SafetyLayer::new(radius, margin, map.spec.resolution, l);
        let to_box = |p: Pose2| (p.x - 1.0).max(0.0).hypot((1.0 - p.y).max(0.0));
        let run = |with_map: bool| {
            let mut t = Tracker::new(params(TrackerMode::PurePursuit), 256);
            let south = (0..=22).map(|k| [1.225, 1.875 - k as f32 * 0.05]);
            let west = (1..=22).map(|k| [1.225 - k as f32 * 0.05, 0.775]);
            assert!(t.set_path(south.chain(west)));
            let mut p = Pose2 {
                x: 1.225,
                y: 1.875,
                yaw: -std::f32::consts::FRAC_PI_2,
            };
            let mut refs = [Twist::ZERO; 10];
            let (mut closest, mut ticks) = (f32::INFINITY, 0);
            while !t.goal_reached(p) && ticks < 2000 {
                let fits = safety.fits_near(&map, p);
                t.references(p, &l, &mut refs, |q| !with_map || fits(q));
                let r = refs[0];
                p = Pose2 {
                    x: p.x + r.v * p.yaw.cos() * l.dt,
                    y: p.y + r.v * p.yaw.sin() * l.dt,
                    yaw: p.yaw + r.w * l.dt,
                };
                closest = closest.min(to_box(p));
                ticks += 1;
            }
            (t.goal_reached(p), closest)
        };
        let (reached, closest) = run(false);
        assert!(reached && closest < radius + margin, "{closest}");
        let (reached, closest) = run(true);
        assert!(reached, "stuck with the fit test");
        // Cell squares are tested, so the footprint keeps at least the margin from the box's edge.
        assert!(closest >= radius + margin - 1e-3, "{closest}");
    }
}
