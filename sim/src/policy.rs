//! Policies the runner can drive: the privileged shortest-path follower (it reads the geodesic field;
//! it proves the metrics and the geometry, and must score SR ≥ 0.95 / SPL ≥ 0.90) and a random policy.
//! The agent's own policy plugs in through the same trait.

use crate::episodes::{Episode, EpisodeKind, GoalField};
use crate::house::House;
use crate::render::Frame;
use crate::robot::{DiscreteAction, RobotState};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What a policy asks the robot to do this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    Discrete(DiscreteAction),
    /// Continuous robot: `(v, ω)` for one control tick.
    Velocity {
        v: f32,
        w: f32,
    },
    /// Continuous robot: end the episode here.
    Stop,
}

/// Whether the runner drives Habitat's discrete robot or the continuous unicycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobotMode {
    Discrete,
    Continuous,
}

pub struct StepContext<'a> {
    pub house: &'a House,
    pub episode: &'a Episode,
    /// Privileged: only the oracle-style policies may read it.
    pub field: &'a GoalField,
    pub state: &'a RobotState,
    /// The current view, when the policy asked for frames.
    pub frame: Option<&'a Frame>,
    pub step: usize,
    pub mode: RobotMode,
    /// The robot of this run (step length, turn angle, limits).
    pub robot: &'a crate::config::RobotSpec,
    /// Seconds since the episode started.
    pub time: f32,
}

pub trait Policy {
    fn name(&self) -> String;
    /// Reads privileged state (labelled as an upper bound in every output).
    fn privileged(&self) -> bool;
    fn wants_frames(&self) -> bool {
        false
    }
    fn reset(&mut self, _episode: &Episode, _house: &House) {}
    fn act(&mut self, ctx: &StepContext) -> Command;
}

/// Follows the geodesic field. Discrete robot: for each of the 360°/turn headings it can reach, it
/// simulates one forward step (with the simulator's own collision and sliding) and turns toward the
/// heading whose step loses the most geodesic distance (fewest turns on ties), then moves forward;
/// this is what gets a 30°-quantised robot through 0.9 m doors. Continuous robot: a proportional
/// heading controller toward the point `lookahead_m` down the steepest descent.
pub struct ShortestPath {
    /// Look-ahead along the descent, metres.
    pub lookahead_m: f32,
}

impl Default for ShortestPath {
    fn default() -> Self {
        Self { lookahead_m: 0.6 }
    }
}

impl Policy for ShortestPath {
    fn name(&self) -> String {
        "shortest-path".into()
    }
    fn privileged(&self) -> bool {
        true
    }
    fn act(&mut self, ctx: &StepContext) -> Command {
        let nav = &ctx.house.nav;
        let s = ctx.state;
        let d = ctx.field.distance(nav, s.x, s.y);
        // VLN: walk to the goal point itself, not just into the 3 m radius.
        let done = match ctx.episode.kind {
            EpisodeKind::Vln => d <= 0.3,
            _ => ctx.field.success(nav, s.x, s.y),
        };
        let stop = match ctx.mode {
            RobotMode::Discrete => Command::Discrete(DiscreteAction::Stop),
            RobotMode::Continuous => Command::Stop,
        };
        if done || !d.is_finite() {
            return stop;
        }
        let Some(i) = nav.nearest_free(s.x, s.y, 0.3) else {
            return stop;
        };
        let cells = nav.descend(&ctx.field.dist, i, self.lookahead_m);
        let g = ctx.house.grid;
        let (r, c) = g.cell(*cells.last().expect("descend returns the start"));
        let [tx, ty] = g.center(r, c);
        let err = crate::wrap_angle((ty - s.y).atan2(tx - s.x) - s.yaw);
        match ctx.mode {
            RobotMode::Discrete => {
                let spec = *ctx.robot;
                let turn = spec.turn_deg.to_radians();
                let n = (std::f32::consts::TAU / turn).round() as i32;
                let mut best: Option<(f32, i32)> = None;
                for k in -(n / 2)..=(n / 2) {
                    let mut sim = *s;
                    sim.yaw = s.yaw + k as f32 * turn;
                    crate::robot::step_discrete(&mut sim, nav, &spec, DiscreteAction::MoveForward);
                    let dk = ctx.field.distance(nav, sim.x, sim.y);
                    let better = match best {
                        None => true,
                        Some((bd, bk)) => {
                            dk < bd - 1e-4 || ((dk - bd).abs() <= 1e-4 && k.abs() < bk.abs())
                        }
                    };
                    if better {
                        best = Some((dk, k));
                    }
                }
                let half_turn = 15f32.to_radians() + 1e-3;
                let k = match best {
                    Some((bd, k)) if bd < d - 0.01 => k,
                    // No single step makes progress: fall back to the descent direction.
                    _ if err > half_turn => 1,
                    _ if err < -half_turn => -1,
                    _ => 0,
                };
                Command::Discrete(match k.signum() {
                    1 => DiscreteAction::TurnLeft,
                    -1 => DiscreteAction::TurnRight,
                    _ => DiscreteAction::MoveForward,
                })
            }
            RobotMode::Continuous => {
                // Dynamic-window search: simulate each candidate for 0.5 s with the simulator's own
                // collision model and keep the one that ends closest (geodesically) to the goal.
                let spec = *ctx.robot;
                let p_ctl = {
                    let w = (2.5 * err).clamp(-spec.max_angular_rps, spec.max_angular_rps);
                    let v = if err.abs() > 0.6 {
                        0.0
                    } else {
                        spec.max_linear_mps * (1.0 - err.abs() / 0.6)
                    };
                    (v, w)
                };
                let mut best = (f32::INFINITY, p_ctl);
                let ws = [-1.0f32, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0];
                let vs = [0.0f32, 0.5, 1.0];
                let candidates = std::iter::once(p_ctl)
                    .chain(vs.iter().flat_map(|&fv| ws.iter().map(move |&fw| (fv, fw))))
                    .map(|(v, w)| {
                        if (v, w) == p_ctl {
                            (v, w)
                        } else {
                            (v * spec.max_linear_mps, w * spec.max_angular_rps)
                        }
                    });
                for (v, w) in candidates {
                    let mut sim = *s;
                    for _ in 0..(spec.rate_hz * 0.5) as usize {
                        crate::robot::step_continuous(&mut sim, nav, &spec, v, w);
                    }
                    let dk = ctx.field.distance(nav, sim.x, sim.y);
                    if dk < best.0 - 1e-4 {
                        best = (dk, (v, w));
                    }
                }
                let (v, w) = if best.0 < d - 0.005 { best.1 } else { p_ctl };
                Command::Velocity { v, w }
            }
        }
    }
}

/// Uniformly random actions (forward 70 %, turns 15 % each), stopping with probability 1 %.
pub struct RandomPolicy {
    seed: u64,
    rng: ChaCha8Rng,
}

impl RandomPolicy {
    pub fn new(seed: u64) -> Self {
        Self {
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
}

impl Policy for RandomPolicy {
    fn name(&self) -> String {
        "random".into()
    }
    fn privileged(&self) -> bool {
        false
    }
    fn reset(&mut self, episode: &Episode, _house: &House) {
        let salt = episode
            .id
            .bytes()
            .fold(0u64, |h, b| h.wrapping_mul(131).wrapping_add(b as u64));
        self.rng = ChaCha8Rng::seed_from_u64(crate::derive_seed(self.seed, salt));
    }
    fn act(&mut self, ctx: &StepContext) -> Command {
        let x: f32 = self.rng.random();
        match ctx.mode {
            RobotMode::Discrete => Command::Discrete(if x < 0.01 {
                DiscreteAction::Stop
            } else if x < 0.71 {
                DiscreteAction::MoveForward
            } else if x < 0.855 {
                DiscreteAction::TurnLeft
            } else {
                DiscreteAction::TurnRight
            }),
            RobotMode::Continuous => {
                if x < 0.0005 {
                    Command::Stop
                } else {
                    Command::Velocity {
                        v: self.rng.random_range(0.0..0.31),
                        w: self.rng.random_range(-1.9..1.9),
                    }
                }
            }
        }
    }
}
