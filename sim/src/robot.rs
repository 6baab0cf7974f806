//! Robots: Habitat's discrete actions and a continuous unicycle, both a disk of the configured radius
//! that collides with the house and slides along walls.
//!
//! A move is split into steps of at most 2 cm; each step goes through if the disk still overlaps no
//! obstacle cell ([`NavGrid::fits`], exact). A blocked step tries its x-only and y-only parts (sliding, as Habitat does), and
//! stops the move when neither goes through; that counts as a collision. Path length adds what was
//! actually travelled.

use crate::config::RobotSpec;
use crate::navgrid::NavGrid;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RobotState {
    pub x: f32,
    pub y: f32,
    pub yaw: f32,
    pub path_length: f32,
    pub collisions: u32,
}

impl RobotState {
    pub fn new(x: f32, y: f32, yaw: f32) -> Self {
        Self {
            x,
            y,
            yaw,
            path_length: 0.0,
            collisions: 0,
        }
    }
    pub fn pose(&self) -> [f32; 3] {
        [self.x, self.y, self.yaw]
    }
}

/// Habitat discrete actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DiscreteAction {
    MoveForward,
    TurnLeft,
    TurnRight,
    Stop,
}

/// Moves by `(dx, dy)` with collision and sliding; returns whether anything blocked the move.
pub fn translate(state: &mut RobotState, nav: &NavGrid, dx: f32, dy: f32) -> bool {
    let len = dx.hypot(dy);
    if len == 0.0 {
        return false;
    }
    let n = (len / 0.02).ceil() as usize;
    let (sx, sy) = (dx / n as f32, dy / n as f32);
    let mut blocked = false;
    for _ in 0..n {
        let candidates = [(sx, sy), (sx, 0.0), (0.0, sy)];
        let next = candidates
            .iter()
            .find(|(ax, ay)| (*ax != 0.0 || *ay != 0.0) && nav.fits(state.x + ax, state.y + ay));
        match next {
            Some(&(ax, ay)) => {
                if (ax, ay) != (sx, sy) {
                    blocked = true;
                }
                state.x += ax;
                state.y += ay;
                state.path_length += ax.hypot(ay);
            }
            None => {
                blocked = true;
                break;
            }
        }
    }
    if blocked {
        state.collisions += 1;
    }
    blocked
}

/// One discrete action (forward `forward_step_m`, turns of `turn_deg`).
pub fn step_discrete(
    state: &mut RobotState,
    nav: &NavGrid,
    spec: &RobotSpec,
    a: DiscreteAction,
) -> bool {
    match a {
        DiscreteAction::MoveForward => {
            let d = spec.forward_step_m;
            translate(state, nav, d * state.yaw.cos(), d * state.yaw.sin())
        }
        DiscreteAction::TurnLeft => {
            state.yaw = crate::wrap_angle(state.yaw + spec.turn_deg.to_radians());
            false
        }
        DiscreteAction::TurnRight => {
            state.yaw = crate::wrap_angle(state.yaw - spec.turn_deg.to_radians());
            false
        }
        DiscreteAction::Stop => false,
    }
}

/// One tick of the continuous unicycle: `(v, ω)` clamped to the limits (NaN is 0), then
/// integrated at the midpoint heading over `1 / rate_hz`.
pub fn step_continuous(
    state: &mut RobotState,
    nav: &NavGrid,
    spec: &RobotSpec,
    v: f32,
    w: f32,
) -> bool {
    let fix = |x: f32, m: f32| if x.is_nan() { 0.0 } else { x.clamp(-m, m) };
    let (v, w) = (fix(v, spec.max_linear_mps), fix(w, spec.max_angular_rps));
    let dt = 1.0 / spec.rate_hz;
    let mid = state.yaw + 0.5 * w * dt;
    let blocked = translate(state, nav, v * dt * mid.cos(), v * dt * mid.sin());
    state.yaw = crate::wrap_angle(state.yaw + w * dt);
    blocked
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::navgrid::Grid2;

    fn corridor() -> NavGrid {
        let grid = Grid2 {
            res: 0.05,
            origin: [0.0, 0.0],
            rows: 40,
            cols: 100,
        };
        let mut blocked = vec![false; grid.len()];
        for r in 0..40 {
            blocked[grid.index(r, 80)] = true; // wall at x = 4.0
        }
        NavGrid::from_blocked(grid, &blocked, 0.17)
    }

    #[test]
    fn forward_stops_at_the_wall_and_slides_along_it() {
        let nav = corridor();
        let spec = crate::config::SimConfig::default().robot;
        let mut s = RobotState::new(1.0, 1.0, 0.0);
        for _ in 0..40 {
            step_discrete(&mut s, &nav, &spec, DiscreteAction::MoveForward);
        }
        assert!(
            s.x <= 4.0 - 0.17 + 1e-4 && s.x > 4.0 - 0.17 - 0.021,
            "stops within one 2 cm step of contact: {s:?}"
        );
        assert!(s.collisions > 0);
        let x_stop = s.x;
        // Diagonal into the wall: x is blocked, y keeps going (sliding).
        s.yaw = 0.5;
        step_discrete(&mut s, &nav, &spec, DiscreteAction::MoveForward);
        assert!(s.y > 1.05 && (s.x - x_stop).abs() < 0.06, "{s:?}");
        let mut t = RobotState::new(1.0, 1.0, 0.0);
        step_continuous(&mut t, &nav, &spec, 10.0, f32::NAN);
        assert!(
            (t.x - (1.0 + spec.max_linear_mps / spec.rate_hz)).abs() < 1e-4,
            "{t:?}"
        );
    }
}
