//! One control tick: watchdog → tracker → smoother → safety → sanitize, in that order.

use super::clamp::clamp_step;
use super::qp::{QpBuildError, QpParams, QpSmoother, SmoothStatus};
use super::safety::{SafetyLayer, SafetyVerdict};
use super::tracker::{Tracker, TrackerParams};
use super::watchdog::{Watchdog, WatchdogTrip};
use super::{Limits, Twist};
use crate::config::{AgentConfig, SmootherKind};
use crate::map::WorldMap;
use crate::values::Pose2;

/// Everything one tick decided, for logs, recordings and tests.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ControlOutput {
    /// The command to publish.
    pub twist: Twist,
    /// The tracker's first reference.
    pub reference: Twist,
    pub status: SmoothStatus,
    pub solve_us: f32,
    pub safety: SafetyVerdict,
    pub watchdog: Option<WatchdogTrip>,
    pub goal_reached: bool,
}

pub enum Smoother {
    Qp(Box<QpSmoother>),
    Clamp,
}

pub struct Controller {
    pub tracker: Tracker,
    smoother: Smoother,
    safety: SafetyLayer,
    watchdog: Watchdog,
    limits: Limits,
    last: Twist,
    refs: Vec<Twist>,
    clamp_plan: Vec<Twist>,
}

impl Controller {
    pub fn new(cfg: &AgentConfig) -> Result<Self, QpBuildError> {
        let c = &cfg.control;
        let limits = Limits::from_robot(&cfg.robot);
        let smoother = match c.smoother {
            SmootherKind::Qp => {
                Smoother::Qp(Box::new(QpSmoother::new(QpParams::from_config(c), limits)?))
            }
            SmootherKind::Clamp => Smoother::Clamp,
        };
        Ok(Self {
            tracker: Tracker::new(
                TrackerParams {
                    mode: c.tracker,
                    lookahead_m: c.lookahead_m,
                    goal_tolerance_m: c.goal_tolerance_m,
                    heading_tolerance_rad: c.heading_tolerance_rad,
                    slow_radius_m: c.slow_radius_m,
                    turn_slowdown: c.turn_slowdown,
                },
                cfg.arena.max_path_cells,
            ),
            smoother,
            safety: SafetyLayer::new(
                cfg.robot.radius_m,
                c.safety_margin_m,
                cfg.map.resolution_m,
                limits,
            ),
            watchdog: Watchdog::new(
                c.watchdog_timeout_s as f64,
                c.overrun_factor as f64,
                limits.dt as f64,
            ),
            limits,
            last: Twist::ZERO,
            refs: vec![Twist::ZERO; c.horizon],
            clamp_plan: vec![Twist::ZERO; c.horizon],
        })
    }

    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The last command published.
    pub fn last_command(&self) -> Twist {
        self.last
    }

    pub fn reset(&mut self) {
        self.tracker.clear();
        self.last = Twist::ZERO;
        self.watchdog = Watchdog::new(
            self.watchdog.timeout_s,
            self.watchdog.overrun_factor,
            self.watchdog.period_s,
        );
    }

    /// One tick at time `now` for the robot at `pose`, with the stamps of the newest sensor frame and
    /// pose, against the occupancy of `map`.
    pub fn tick(
        &mut self,
        now: f64,
        pose: Pose2,
        sensor_stamp: Option<f64>,
        pose_stamp: Option<f64>,
        map: &WorldMap,
    ) -> ControlOutput {
        let goal_reached = self.tracker.goal_reached(pose);
        if let Some(trip) = self.watchdog.check(now, sensor_stamp, pose_stamp) {
            self.last = Twist::ZERO;
            return ControlOutput {
                twist: Twist::ZERO,
                reference: Twist::ZERO,
                status: SmoothStatus::Fallback,
                solve_us: 0.0,
                safety: SafetyVerdict::default(),
                watchdog: Some(trip),
                goal_reached,
            };
        }
        if goal_reached {
            self.refs.fill(Twist::ZERO);
        } else {
            self.tracker.references(pose, &self.limits, &mut self.refs);
        }
        let (cmd, status, solve_us, plan): (Twist, SmoothStatus, f32, &[Twist]) =
            match &mut self.smoother {
                Smoother::Qp(qp) => {
                    let (t, s, us) = qp.step(&self.refs, self.last);
                    (t, s, us, qp.plan())
                }
                Smoother::Clamp => {
                    let mut prev = self.last;
                    for (p, r) in self.clamp_plan.iter_mut().zip(&self.refs) {
                        *p = clamp_step(*r, prev, &self.limits);
                        prev = *p;
                    }
                    (
                        self.clamp_plan[0],
                        SmoothStatus::Clamped,
                        0.0,
                        &self.clamp_plan,
                    )
                }
            };
        let (safe, verdict) = self.safety.check(map, pose, plan, cmd);
        let twist = self.limits.sanitize(safe);
        self.last = twist;
        ControlOutput {
            twist,
            reference: self.refs[0],
            status,
            solve_us,
            safety: verdict,
            watchdog: None,
            goal_reached,
        }
    }
}
