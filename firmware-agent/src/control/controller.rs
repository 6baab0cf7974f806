//! One control tick: watchdog → tracker → smoother → safety → sanitize, in that order.
//!
//! Recovery: when the safety layer has held the tracker's forward motion for `recovery.after_s`
//! (the path grazes an obstacle, or pure pursuit cuts a corner into one), the references become a
//! straight back-up at [`BACKUP_SPEED_MPS`] for `recovery.backup_m`, still through the smoother and
//! the safety layer, then tracking resumes from the new pose. Without it a robot held in front of a
//! corner waits for ever: turning in place does not change a round footprint's clearance, and the
//! tracker keeps asking for the same arc.

use super::clamp::clamp_step;
use super::qp::{QpBuildError, QpSmoother, SmoothStatus};
use super::safety::{SafetyLayer, SafetyVerdict};
use super::tracker::Tracker;
use super::watchdog::{Watchdog, WatchdogTrip};
use super::{Limits, Twist};
use crate::config::AgentConfig;
use crate::geom::Pose2;
use crate::map::WorldMap;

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
    /// The references were the recovery's back-up, not the tracker's.
    pub recovering: bool,
}

/// Which velocity smoother runs after the tracker (`[control] smoother`).
#[derive(Debug, Clone, Copy, serde::Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum SmootherKind {
    /// The receding-horizon QP (clarabel).
    Qp,
    /// Per-axis clamping, like the Nav2 velocity smoother.
    Clamp,
}

/// `[control.recovery]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecoveryParams {
    /// Forward motion held by the safety layer this long (seconds) starts a back-up ...
    pub after_s: f32,
    /// ... of this many metres (0 disables the recovery), then tracking resumes.
    pub backup_m: f32,
}

impl crate::params::Params for RecoveryParams {
    fn validate(&self) -> Result<(), crate::params::ParamError> {
        use crate::params::in_range;
        in_range("after_s", self.after_s, 0.05, 60.0)?;
        in_range("backup_m", self.backup_m, 0.0, 2.0)
    }
}

/// Reverse speed of the recovery's back-up, m/s.
pub const BACKUP_SPEED_MPS: f32 = 0.1;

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
    /// Consecutive ticks the safety layer held the tracker's forward motion.
    held_ticks: usize,
    recovery_after_ticks: usize,
    backup_ticks: usize,
    /// Ticks of back-up left in a running recovery.
    backing: usize,
    /// The last tick was stopped by the watchdog.
    tripped: bool,
}

impl Controller {
    pub fn new(cfg: &AgentConfig) -> Result<Self, QpBuildError> {
        let c = &cfg.control;
        let limits = Limits::from_robot(&cfg.robot);
        let smoother = match c.smoother {
            SmootherKind::Qp => Smoother::Qp(Box::new(QpSmoother::new(c.qp, limits)?)),
            SmootherKind::Clamp => Smoother::Clamp,
        };
        Ok(Self {
            tracker: Tracker::new(c.tracker, cfg.arena.max_path_cells),
            smoother,
            safety: SafetyLayer::new(
                cfg.robot.radius_m,
                c.safety.margin_m,
                cfg.map.resolution_m,
                limits,
            ),
            watchdog: Watchdog::new(c.watchdog, limits.dt as f64),
            limits,
            last: Twist::ZERO,
            refs: vec![Twist::ZERO; c.qp.horizon],
            clamp_plan: vec![Twist::ZERO; c.qp.horizon],
            held_ticks: 0,
            recovery_after_ticks: (c.recovery.after_s / limits.dt).ceil().max(1.0) as usize,
            backup_ticks: (c.recovery.backup_m / BACKUP_SPEED_MPS / limits.dt).ceil() as usize,
            backing: 0,
            tripped: false,
        })
    }

    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The last command published.
    pub fn last_command(&self) -> Twist {
        self.last
    }

    /// Whether the watchdog stopped the last tick.
    pub fn watchdog_tripped(&self) -> bool {
        self.tripped
    }

    pub fn reset(&mut self) {
        self.tracker.clear();
        self.last = Twist::ZERO;
        self.held_ticks = 0;
        self.backing = 0;
        self.watchdog.reset();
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
        self.tick_with(now, pose, sensor_stamp, pose_stamp, map, None)
    }

    /// [`Controller::tick`], with `fixed` (when given) as the reference over the whole horizon
    /// instead of the tracker's (a turn in place for the look-around, say): still smoothed, checked
    /// by the safety layer and the watchdog; it neither starts nor runs a recovery.
    pub fn tick_with(
        &mut self,
        now: f64,
        pose: Pose2,
        sensor_stamp: Option<f64>,
        pose_stamp: Option<f64>,
        map: &WorldMap,
        fixed: Option<Twist>,
    ) -> ControlOutput {
        let goal_reached = fixed.is_none() && self.tracker.goal_reached(pose);
        let trip = self.watchdog.check(now, sensor_stamp, pose_stamp);
        self.tripped = trip.is_some();
        if let Some(trip) = trip {
            self.last = Twist::ZERO;
            return ControlOutput {
                twist: Twist::ZERO,
                reference: Twist::ZERO,
                status: SmoothStatus::Fallback,
                solve_us: 0.0,
                safety: SafetyVerdict::default(),
                watchdog: Some(trip),
                goal_reached,
                recovering: false,
            };
        }
        let recovering = fixed.is_none() && self.backing > 0 && !goal_reached;
        if let Some(f) = fixed {
            self.refs.fill(f);
        } else if recovering {
            self.backing -= 1;
            self.refs.fill(Twist {
                v: -BACKUP_SPEED_MPS,
                w: 0.0,
            });
        } else if goal_reached {
            self.backing = 0;
            self.refs.fill(Twist::ZERO);
        } else {
            let fits = self.safety.fits_near(map, pose);
            self.tracker
                .references(pose, &self.limits, &mut self.refs, fits);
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
        let (safe, verdict) = self.safety.check(map, pose, plan, cmd, self.last);
        let twist = self.limits.sanitize(safe);
        self.last = twist;
        if fixed.is_some() {
            self.held_ticks = 0;
        } else if !recovering && verdict.stopped && self.refs[0].v > 0.0 {
            self.held_ticks += 1;
            if self.held_ticks >= self.recovery_after_ticks && self.backup_ticks > 0 {
                self.backing = self.backup_ticks;
                self.held_ticks = 0;
            }
        } else {
            self.held_ticks = 0;
        }
        ControlOutput {
            twist,
            reference: self.refs[0],
            status,
            solve_us,
            safety: verdict,
            watchdog: None,
            goal_reached,
            recovering,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::wall_map;

    /// Drives `ticks` control ticks with ideal unicycle kinematics toward a path through the wall;
    /// returns the outputs and the poses.
    fn drive(cfg: &AgentConfig, ticks: usize) -> Vec<(ControlOutput, Pose2)> {
        let map = wall_map();
        let mut c = Controller::new(cfg).unwrap();
        c.tracker
            .set_path((0..=60).map(|k| [1.5 + k as f32 * 0.05, 1.0]));
        let dt = c.limits().dt;
        let mut p = Pose2 {
            x: 1.5,
            y: 1.0,
            yaw: 0.0,
        };
        let mut out = Vec::new();
        for k in 0..ticks {
            let now = k as f64 * dt as f64;
            let o = c.tick(now, p, Some(now), Some(now), &map);
            p = Pose2 {
                x: p.x + o.twist.v * p.yaw.cos() * dt,
                y: p.y + o.twist.v * p.yaw.sin() * dt,
                yaw: p.yaw + o.twist.w * dt,
            };
            out.push((o, p));
        }
        out
    }

    /// Held in front of the wall, the robot backs up `recovery.backup_m` once the safety layer has
    /// held it `recovery.after_s`, within the limits and without touching the wall; with the
    /// recovery disabled it stays held.
    #[test]
    fn held_by_the_safety_layer_it_backs_up_then_tracks_again() {
        let cfg = AgentConfig::embedded();
        let l = Limits::from_robot(&cfg.robot);
        let run = drive(&cfg, 400);
        let bare_contact_x = 2.5 - cfg.robot.radius_m;
        assert!(
            run.iter().all(|(_, p)| p.x < bare_contact_x),
            "touched the wall"
        );
        // The safety layer may brake harder than the smoother would; speeding up (the back-up
        // included) stays within the acceleration limit.
        for w in run.windows(2) {
            let (a, b) = (w[0].0.twist, w[1].0.twist);
            assert!(
                b.v.abs() <= l.v_max + 1e-6 && b.v.abs() - a.v.abs() <= l.dv() + 1e-5,
                "{a:?} -> {b:?} ({:?})",
                w[1].0
            );
        }
        let first = run
            .iter()
            .position(|(o, _)| o.recovering)
            .expect("a recovery starts");
        let held_from = run
            .iter()
            .position(|(o, _)| o.safety.stopped)
            .expect("the safety layer holds the robot");
        let after = (first - held_from) as f32 * l.dt;
        assert!(
            (after - cfg.control.recovery.after_s).abs() <= 2.0 * l.dt,
            "recovery {after} s after the hold"
        );
        let end = first
            + run[first..]
                .iter()
                .position(|(o, _)| !o.recovering)
                .unwrap();
        let x_start = run[first].1.x;
        let backed = x_start - run[end..].iter().map(|(_, p)| p.x).fold(x_start, f32::min);
        assert!(
            (backed - cfg.control.recovery.backup_m).abs() < 0.05,
            "backed up {backed} m"
        );
        assert!(
            run[end..].iter().any(|(o, _)| o.twist.v > 0.05),
            "tracks forward again"
        );

        let mut off = cfg.clone();
        off.control.recovery.backup_m = 0.0;
        let run = drive(&off, 400);
        assert!(run.iter().all(|(o, _)| !o.recovering));
        assert!(run[300..].iter().all(|(o, _)| o.twist.v == 0.0));
    }
}
