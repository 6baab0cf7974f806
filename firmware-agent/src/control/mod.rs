//! From the A* path to `/cmd_vel`: tracker → smoother → safety → watchdog, each replaceable (the
//! Nav2 split of controller, velocity smoother and collision monitor).
//!
//! - [`tracker`]: the path becomes a reference sequence `(v_ref, ω_ref)` over the horizon.
//! - [`qp`]: a receding-horizon QP (clarabel) smooths it under the base's velocity and acceleration
//!   limits; [`clamp`] is the Nav2-style per-axis alternative.
//! - [`safety`]: the footprint swept along the predicted trajectory against the occupancy grid, which
//!   trusts neither the planner nor the LLM; [`watchdog`]: stale inputs or an overrun give zero.
//!
//! Whatever happens upstream, [`Limits::sanitize`] makes the final command finite and in limits.

pub mod clamp;
pub mod controller;
pub mod qp;
pub mod safety;
pub mod tracker;
pub mod watchdog;

/// A 3 m x 2 m map (40 x 60 cells of 0.05 m, origin at 0) whose cells `(row, col)` are obstacles
/// where `obstacle` says so and navigable elsewhere, for the control tests.
#[cfg(test)]
pub(crate) fn test_map(obstacle: impl Fn(usize, usize) -> bool) -> crate::map::WorldMap {
    use crate::map::{CellClass, GridSpec, WorldMap};
    let spec = GridSpec {
        rows: 40,
        cols: 60,
        resolution: 0.05,
        origin: [0.0, 0.0],
    };
    let mut m = WorldMap::new(spec, 1, 1, 1);
    for r in 0..40 {
        for c in 0..60 {
            let class = if obstacle(r, c) {
                CellClass::Obstacle
            } else {
                CellClass::Navigable
            };
            m.set_class((r, c), class);
        }
    }
    m
}

/// [`test_map`] with a wall from x = 2.5 m (cells 50.. of 60).
#[cfg(test)]
pub(crate) fn wall_map() -> crate::map::WorldMap {
    test_map(|_, c| c >= 50)
}

pub use controller::{ControlOutput, Controller};

use crate::params::{in_range, nested, ParamError, Params};
use controller::{RecoveryParams, SmootherKind};
use qp::QpParams;
use safety::SafetyParams;
use tracker::TrackerParams;
use watchdog::WatchdogParams;

/// The `[control]` table: which smoother, and each stage's own table (`[control.tracker]`,
/// `[control.qp]`, `[control.safety]`, `[control.watchdog]`, `[control.recovery]`).
#[derive(Debug, Clone, serde::Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    pub smoother: SmootherKind,
    pub tracker: TrackerParams,
    /// The QP's weights and deadband, and the horizon both smoothers plan over (and the safety
    /// layer sweeps).
    pub qp: QpParams,
    pub safety: SafetyParams,
    pub watchdog: WatchdogParams,
    pub recovery: RecoveryParams,
}

impl Params for ControlConfig {
    fn validate(&self) -> Result<(), ParamError> {
        nested("tracker", &self.tracker)?;
        nested("qp", &self.qp)?;
        nested("safety", &self.safety)?;
        nested("watchdog", &self.watchdog)?;
        nested("recovery", &self.recovery)
    }
}

/// The mobile base (`[robot]` in the robot file): footprint and limits.
#[derive(Debug, Clone, serde::Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    pub radius_m: f32,
    pub max_linear_mps: f32,
    pub max_angular_rps: f32,
    pub max_linear_accel: f32,
    pub max_angular_accel: f32,
    pub control_rate_hz: f32,
}

impl Params for RobotConfig {
    fn validate(&self) -> Result<(), ParamError> {
        in_range("radius_m", self.radius_m, 0.01, 5.0)?;
        in_range("max_linear_mps", self.max_linear_mps, 0.01, 10.0)?;
        in_range("max_angular_rps", self.max_angular_rps, 0.01, 20.0)?;
        in_range("max_linear_accel", self.max_linear_accel, 0.01, 50.0)?;
        in_range("max_angular_accel", self.max_angular_accel, 0.01, 100.0)?;
        in_range("control_rate_hz", self.control_rate_hz, 1.0, 1000.0)
    }
}

/// A velocity command in `base_link`: forward speed (m/s) and yaw rate (rad/s, counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Twist {
    pub v: f32,
    pub w: f32,
}

impl Twist {
    pub const ZERO: Twist = Twist { v: 0.0, w: 0.0 };
}

/// The base's limits at the control rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub v_max: f32,
    pub w_max: f32,
    pub a_max: f32,
    pub alpha_max: f32,
    /// Control period, seconds.
    pub dt: f32,
}

impl Limits {
    pub fn from_robot(r: &RobotConfig) -> Self {
        Self {
            v_max: r.max_linear_mps,
            w_max: r.max_angular_rps,
            a_max: r.max_linear_accel,
            alpha_max: r.max_angular_accel,
            dt: 1.0 / r.control_rate_hz,
        }
    }

    /// Largest change of v per tick.
    pub fn dv(&self) -> f32 {
        self.a_max * self.dt
    }

    /// Largest change of ω per tick.
    pub fn dw(&self) -> f32 {
        self.alpha_max * self.dt
    }

    /// The command nearest `t` that is finite and within the velocity limits (NaN becomes 0).
    pub fn sanitize(&self, t: Twist) -> Twist {
        let fix = |x: f32, m: f32| if x.is_nan() { 0.0 } else { x.clamp(-m, m) };
        Twist {
            v: fix(t.v, self.v_max),
            w: fix(t.w, self.w_max),
        }
    }

    /// The command one tick after `prev` that slows down as fast as the limits allow (the fallback).
    pub fn decelerate(&self, prev: Twist) -> Twist {
        let prev = self.sanitize(prev);
        let toward_zero = |x: f32, d: f32| x - x.signum() * x.abs().min(d);
        Twist {
            v: toward_zero(prev.v, self.dv()),
            w: toward_zero(prev.w, self.dw()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sanitize_and_decelerate_stay_in_limits() {
        let l = Limits {
            v_max: 0.31,
            w_max: 1.9,
            a_max: 1.0,
            alpha_max: 3.0,
            dt: 0.05,
        };
        assert_eq!(
            l.sanitize(Twist {
                v: f32::NAN,
                w: f32::INFINITY
            }),
            Twist { v: 0.0, w: 1.9 }
        );
        assert_eq!(
            l.sanitize(Twist {
                v: -9.0,
                w: f32::NEG_INFINITY
            }),
            Twist { v: -0.31, w: -1.9 }
        );
        let d = l.decelerate(Twist { v: 0.3, w: -0.1 });
        assert!((d.v - 0.25).abs() < 1e-6 && d.w == 0.0, "{d:?}");
        assert_eq!(
            l.decelerate(Twist {
                v: f32::NAN,
                w: 0.0
            }),
            Twist::ZERO
        );
    }
}
