//! The watchdog: a zero command when the inputs are stale or the control loop is late.
//! Trips when the newest sensor frame or pose is older than `timeout` (0.5 s by default), when none
//! has arrived yet, or when the time since the previous tick exceeds `overrun_factor` periods.

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum WatchdogTrip {
    NoData,
    StaleSensor { age_s: f64 },
    StalePose { age_s: f64 },
    Overrun { gap_s: f64 },
}

/// `[control.watchdog]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WatchdogParams {
    /// Zero command when the newest sensor frame or pose is older than this, seconds.
    pub timeout_s: f64,
    /// ... or when a control tick comes later than this many periods.
    pub overrun_factor: f64,
}

impl crate::params::Params for WatchdogParams {
    fn validate(&self) -> Result<(), crate::params::ParamError> {
        use crate::params::in_range;
        in_range("timeout_s", self.timeout_s as f32, 0.01, 60.0)?;
        in_range("overrun_factor", self.overrun_factor as f32, 1.0, 100.0)
    }
}

#[derive(Debug, Clone)]
pub struct Watchdog {
    pub params: WatchdogParams,
    /// The control period, seconds.
    pub period_s: f64,
    last_tick: Option<f64>,
}

impl Watchdog {
    pub fn new(params: WatchdogParams, period_s: f64) -> Self {
        Self {
            params,
            period_s,
            last_tick: None,
        }
    }

    /// Forgets the previous tick (a new episode: the first tick is never an overrun).
    pub fn reset(&mut self) {
        self.last_tick = None;
    }

    /// Call once per control tick with the clock and the stamps of the newest inputs.
    pub fn check(
        &mut self,
        now: f64,
        sensor_stamp: Option<f64>,
        pose_stamp: Option<f64>,
    ) -> Option<WatchdogTrip> {
        let gap = self.last_tick.map(|t| now - t);
        self.last_tick = Some(now);
        let (Some(s), Some(p)) = (sensor_stamp, pose_stamp) else {
            return Some(WatchdogTrip::NoData);
        };
        // A stamp from the future (clock jump, bad recording) counts as stale too.
        let age = |t: f64| {
            if t > now + self.params.timeout_s {
                f64::INFINITY
            } else {
                now - t
            }
        };
        if !within(age(s), self.params.timeout_s) {
            return Some(WatchdogTrip::StaleSensor { age_s: age(s) });
        }
        if !within(age(p), self.params.timeout_s) {
            return Some(WatchdogTrip::StalePose { age_s: age(p) });
        }
        match gap {
            Some(g) if !within(g, self.params.overrun_factor * self.period_s) => {
                Some(WatchdogTrip::Overrun { gap_s: g })
            }
            _ => None,
        }
    }
}

/// `x <= limit`, false for NaN (a NaN age or gap trips the watchdog).
fn within(x: f64, limit: f64) -> bool {
    x <= limit
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trips_on_stale_inputs_and_overruns() {
        let mut w = Watchdog::new(
            WatchdogParams {
                timeout_s: 0.5,
                overrun_factor: 2.0,
            },
            0.05,
        );
        assert_eq!(w.check(0.0, None, None), Some(WatchdogTrip::NoData));
        assert_eq!(w.check(0.05, Some(0.0), Some(0.0)), None);
        assert!(matches!(
            w.check(0.10, Some(-0.5), Some(0.1)),
            Some(WatchdogTrip::StaleSensor { .. })
        ));
        assert!(matches!(
            w.check(0.15, Some(0.1), Some(-1.0)),
            Some(WatchdogTrip::StalePose { .. })
        ));
        assert!(matches!(
            w.check(0.40, Some(0.35), Some(0.35)),
            Some(WatchdogTrip::Overrun { .. })
        ));
        assert_eq!(w.check(0.45, Some(0.4), Some(0.4)), None);
        assert!(w.check(0.50, Some(f64::NAN), Some(0.4)).is_some());
        assert!(
            w.check(0.55, Some(99.0), Some(0.4)).is_some(),
            "future stamps are not trusted"
        );
    }
}
