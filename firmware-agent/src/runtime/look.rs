//! The look-around: a full turn in place, one picture kept per 30° for the intuition model (as the
//! authors do at the start of an episode, and again before a decision away from the last one).
//!
//! Discrete robot: twelve `Turn Left` steps of 30°, the view of step `k` kept before the turn.
//! Continuous robot (simulator and TurtleBot 4 alike): brake to a stop, then turn at
//! [`LOOK_TURN_RPS`] through the smoother and the safety layer, keeping the first frame at or past
//! each 30° of measured turn. A turn that is held (after [`HELD_AFTER_S`] of turning, less than
//! [`HELD_FRACTION`] of the commanded angle measured: the safety layer holds it, or a recorded
//! stream's robot does not obey) or does not finish within [`look_timeout_s`] ends there with the
//! views it has, and the cut is recorded.

use crate::intuition::VIEWS;
use std::f32::consts::TAU;

/// Turn rate of the continuous robot's look-around, rad/s.
pub const LOOK_TURN_RPS: f32 = 1.0;

/// The most a continuous look-around may take: twice the full turn at [`LOOK_TURN_RPS`], plus
/// braking.
pub fn look_timeout_s() -> f32 {
    2.0 * TAU / LOOK_TURN_RPS + 2.0
}

/// A turn is judged held after this long ...
pub const HELD_AFTER_S: f64 = 2.0;
/// ... when it has measured less than this fraction of the commanded angle.
pub const HELD_FRACTION: f32 = 0.25;

/// How a look-around ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LookEnd {
    /// The full turn.
    Complete,
    /// The turn did not happen (held by the safety layer, or a recording that does not obey).
    Held,
    /// Out of time.
    TimedOut,
    /// A new instruction or episode started.
    Interrupted,
}

/// One look-around, as recorded in the runtime's report.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LookRecord {
    pub start_s: f64,
    pub end_s: f64,
    /// Radians turned (continuous robot).
    pub turned_rad: f32,
    /// Views kept for the intuition model.
    pub views: usize,
    pub end: LookEnd,
}

/// The state of the look-around in progress.
#[derive(Debug, Clone, Default)]
pub struct LookAround {
    /// Discrete: turns left. Continuous: non-zero while turning.
    left: usize,
    turned: f32,
    prev_yaw: f32,
    next: usize,
    started_s: f64,
    /// When the turn itself began (after braking).
    turn_started_s: Option<f64>,
}

impl LookAround {
    /// Starts a look-around from heading `yaw` at `now`.
    pub fn start(&mut self, yaw: f32, now: f64) {
        *self = LookAround {
            left: VIEWS,
            turned: 0.0,
            prev_yaw: yaw,
            next: 0,
            started_s: now,
            turn_started_s: None,
        };
    }

    pub fn active(&self) -> bool {
        self.left > 0
    }

    pub fn started_s(&self) -> f64 {
        self.started_s
    }

    pub fn turned(&self) -> f32 {
        self.turned
    }

    /// Discrete: the view index the current step keeps, then one turn is used up.
    pub fn discrete_step(&mut self) -> usize {
        let k = VIEWS - self.left;
        self.left -= 1;
        k
    }

    /// Continuous: accumulates the measured turn to heading `yaw` (nothing while braking); a full
    /// turn ends the look-around.
    pub fn turn_to(&mut self, yaw: f32, braking: bool, now: f64) {
        let d = crate::geom::wrap_angle(yaw - self.prev_yaw);
        self.prev_yaw = yaw;
        if braking {
            return;
        }
        self.turn_started_s.get_or_insert(now);
        self.turned += d;
        if self.turned >= TAU - 1e-3 {
            self.left = 0;
        }
    }

    /// Continuous: the view indices a frame taken now fills (the first frame at or past each 30°
    /// of turn).
    pub fn views_due(&mut self) -> std::ops::Range<usize> {
        let step = TAU / VIEWS as f32;
        let from = self.next;
        while self.next < VIEWS && self.turned + 1e-3 >= self.next as f32 * step {
            self.next += 1;
        }
        from..self.next
    }

    /// Whether a continuous turn that is still going has run out of time at `now`.
    pub fn timed_out(&self, now: f64) -> bool {
        self.active() && now - self.started_s > look_timeout_s() as f64
    }

    /// Whether a continuous turn that is still going is held at `now` (see [`HELD_FRACTION`]).
    pub fn held(&self, now: f64) -> bool {
        self.active()
            && self.turn_started_s.is_some_and(|t0| {
                let dt = now - t0;
                dt > HELD_AFTER_S && self.turned < HELD_FRACTION * LOOK_TURN_RPS * dt as f32
            })
    }

    /// Ends the look-around now.
    pub fn stop(&mut self) {
        self.left = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Views are kept at 0°, 30°, ... of measured turn; braking turns count for nothing; a full
    /// turn ends it.
    #[test]
    fn continuous_views_follow_the_measured_turn() {
        let mut l = LookAround::default();
        l.start(1.0, 0.0);
        assert!(l.active());
        l.turn_to(1.2, true, 0.0);
        assert_eq!(l.turned(), 0.0, "braking");
        l.turn_to(1.2, false, 0.05);
        assert_eq!(l.views_due(), 0..1, "view 0 at once");
        let step = TAU / 12.0;
        l.turn_to(1.2 + 2.5 * step, false, 0.1);
        assert_eq!(l.views_due(), 1..3);
        let mut yaw = 1.2 + 2.5 * step;
        while l.active() {
            yaw += 0.05;
            l.turn_to(yaw, false, 0.2);
        }
        assert_eq!(
            l.views_due(),
            3..VIEWS,
            "a frame after the turn fills the rest"
        );
        assert!(l.turned() >= TAU - 1e-3);
        assert!(!l.timed_out(100.0), "ended");
    }

    #[test]
    fn a_slow_turn_times_out_and_a_turn_that_does_not_happen_is_held() {
        let mut l = LookAround::default();
        l.start(0.0, 10.0);
        l.turn_to(0.0, false, 10.0);
        assert!(!l.timed_out(10.0 + look_timeout_s() as f64 - 0.1));
        assert!(l.timed_out(10.0 + look_timeout_s() as f64 + 0.1));
        assert!(!l.held(11.9), "too early to tell");
        assert!(l.held(12.1), "no turn in 2 s");
        // Turning at a third of the commanded rate is slow, not held.
        let mut l = LookAround::default();
        l.start(0.0, 0.0);
        let mut t = 0.0;
        while t < 3.0 {
            t += 0.05;
            l.turn_to(t as f32 * LOOK_TURN_RPS / 3.0, false, t);
        }
        assert!(!l.held(t));
    }

    #[test]
    fn discrete_steps_keep_views_in_order() {
        let mut l = LookAround::default();
        l.start(0.0, 0.0);
        let ks: Vec<usize> = std::iter::from_fn(|| l.active().then(|| l.discrete_step())).collect();
        assert_eq!(ks, (0..VIEWS).collect::<Vec<_>>());
    }
}
