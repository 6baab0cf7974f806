//! Runs episodes: a policy drives the discrete or the continuous robot until it stops or the budget
//! ends, and the metrics are computed from the trajectory.

use crate::config::SimConfig;
use crate::episodes::{Episode, GoalField, Suite};
use crate::house::House;
use crate::metrics::{spl, summarize, EpisodeResult, Summary};
use crate::policy::{Command, Policy, RobotMode, StepContext};
use crate::render::{render, Frame};
use crate::robot::{step_continuous, step_discrete, DiscreteAction, RobotState};
use crate::scene::Scene;
use crate::SimError;
use std::collections::HashMap;

/// Houses and scenes by seed, so a suite builds each house once.
#[derive(Default)]
pub struct HouseCache {
    houses: HashMap<u64, (House, Scene)>,
}

impl HouseCache {
    pub fn get(&mut self, seed: u64, cfg: &SimConfig) -> &(House, Scene) {
        self.houses.entry(seed).or_insert_with(|| {
            let h = House::generate(seed, &cfg.house, cfg.robot.radius_m);
            let s = Scene::new(&h);
            (h, s)
        })
    }
}

/// Observer of every step (the agent's recorder, tests).
pub trait StepObserver {
    fn step(&mut self, _ep: &Episode, _state: &RobotState, _frame: Option<&Frame>, _t: f32) {}
    /// The policy's command at time `t` (after [`StepObserver::step`] for the same step).
    fn command(&mut self, _cmd: &Command, _t: f32) {}
}

impl StepObserver for () {}

pub fn run_episode(
    ep: &Episode,
    house: &House,
    scene: &Scene,
    policy: &mut dyn Policy,
    mode: RobotMode,
    cfg: &SimConfig,
    observer: &mut dyn StepObserver,
) -> Result<EpisodeResult, SimError> {
    let field = GoalField::new(ep, house)?;
    let nav = &house.nav;
    if !nav.is_free_at(ep.start[0], ep.start[1]) {
        return Err(SimError::BadEpisode {
            id: ep.id.clone(),
            message: format!(
                "start ({:.2}, {:.2}) is not on free floor of house {}",
                ep.start[0], ep.start[1], ep.house_seed
            ),
        });
    }
    let mut state = RobotState::new(ep.start[0], ep.start[1], ep.start[2]);
    policy.reset(ep, house);
    let budget = match mode {
        RobotMode::Discrete => cfg.robot.max_steps,
        RobotMode::Continuous => (cfg.robot.max_seconds * cfg.robot.rate_hz) as usize,
    };
    let dt = match mode {
        RobotMode::Discrete => 1.0,
        RobotMode::Continuous => 1.0 / cfg.robot.rate_hz,
    };
    let mut frame = Frame::new(cfg.camera.width, cfg.camera.height);
    let mut path = vec![[state.x, state.y]];
    let mut osr = field.success(nav, state.x, state.y) && ep.kind != crate::EpisodeKind::Vln
        || field.distance(nav, state.x, state.y) <= ep.goal.radius_m
            && ep.kind == crate::EpisodeKind::Vln;
    let mut stop_called = false;
    let mut steps = 0;
    while steps < budget {
        let wants = policy.wants_frames();
        if wants {
            render(
                scene,
                house,
                &cfg.camera,
                state.pose(),
                steps as u32,
                &mut frame,
            );
        }
        observer.step(ep, &state, wants.then_some(&frame), steps as f32 * dt);
        let ctx = StepContext {
            house,
            episode: ep,
            field: &field,
            state: &state,
            frame: wants.then_some(&frame),
            step: steps,
            mode,
            robot: &cfg.robot,
            time: steps as f32 * dt,
        };
        let cmd = policy.act(&ctx);
        observer.command(&cmd, steps as f32 * dt);
        steps += 1;
        match (cmd, mode) {
            (Command::Discrete(DiscreteAction::Stop), _) | (Command::Stop, _) => {
                stop_called = true;
                break;
            }
            (Command::Discrete(a), RobotMode::Discrete) => {
                step_discrete(&mut state, nav, &cfg.robot, a);
            }
            (Command::Velocity { v, w }, RobotMode::Continuous) => {
                step_continuous(&mut state, nav, &cfg.robot, v, w);
            }
            (Command::Discrete(a), RobotMode::Continuous) => {
                // A discrete action on the continuous robot: one tick of the matching motion.
                let (v, w) = match a {
                    DiscreteAction::MoveForward => (cfg.robot.max_linear_mps, 0.0),
                    DiscreteAction::TurnLeft => (0.0, cfg.robot.max_angular_rps),
                    DiscreteAction::TurnRight => (0.0, -cfg.robot.max_angular_rps),
                    DiscreteAction::Stop => (0.0, 0.0),
                };
                step_continuous(&mut state, nav, &cfg.robot, v, w);
            }
            (Command::Velocity { .. }, RobotMode::Discrete) => {
                return Err(SimError::BadEpisode {
                    id: ep.id.clone(),
                    message: format!(
                        "policy {} sent a velocity to the discrete robot",
                        policy.name()
                    ),
                });
            }
        }
        path.push([state.x, state.y]);
        osr |= field.success(nav, state.x, state.y);
    }
    let success = stop_called && field.success(nav, state.x, state.y);
    let ne = field.distance(nav, state.x, state.y);
    Ok(EpisodeResult {
        id: ep.id.clone(),
        kind: ep.kind,
        instruction: ep.instruction.clone(),
        policy: policy.name(),
        success,
        spl: spl(success, ep.geodesic_m, state.path_length),
        ne,
        tl: state.path_length,
        osr,
        geodesic_m: ep.geodesic_m,
        steps,
        stop_called,
        collisions: state.collisions,
        path,
    })
}

/// Runs every episode of `suite`; `progress` sees each result as it completes.
pub fn run_suite(
    suite: &Suite,
    policy: &mut dyn Policy,
    mode: RobotMode,
    cfg: &SimConfig,
    cache: &mut HouseCache,
    mut progress: impl FnMut(&EpisodeResult),
) -> Result<(Vec<EpisodeResult>, Summary), SimError> {
    let mut results = Vec::new();
    for ep in &suite.episodes {
        let (house, scene) = cache.get(ep.house_seed, cfg);
        let r = run_episode(ep, house, scene, policy, mode, cfg, &mut ())?;
        progress(&r);
        results.push(r);
    }
    let summary = summarize(
        &suite.suite,
        suite.seed,
        &policy.name(),
        policy.privileged(),
        &results,
    );
    Ok((results, summary))
}
