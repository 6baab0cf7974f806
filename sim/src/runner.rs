//! Runs episodes: a policy drives the discrete or the continuous robot until it stops or the budget
//! ends, and the metrics are computed from the trajectory.

use crate::config::SimConfig;
use crate::detector::{stereo_depth, Detector, PerceptionMode};
use crate::episodes::{Episode, GoalField, Suite};
use crate::house::House;
use crate::metrics::{ndtw, resample, soft_spl, spl, summarize, EpisodeResult, Failure, Summary};
use crate::policy::{Command, Policy, RobotMode, StepContext};
use crate::render::{render, Frame};
use crate::robot::{step_continuous, step_discrete, DiscreteAction, RobotState};
use crate::scene::Scene;
use crate::{derive_seed, SimError};
use std::collections::HashMap;

/// Houses and scenes by seed, so a suite builds each house once.
#[derive(Default)]
pub struct HouseCache {
    /// By house spec and seed: one seed makes a different house under `[house]` and
    /// `[hard_house]`, and one cache may serve suites of both (a bench worker).
    houses: HashMap<(crate::episodes::Houses, u64), (House, Scene)>,
}

impl HouseCache {
    /// The house of `seed` in `suite` (its house spec from `cfg`).
    pub fn get(&mut self, seed: u64, suite: &Suite, cfg: &SimConfig) -> &(House, Scene) {
        let spec = *suite.house_spec(cfg);
        self.houses.entry((suite.houses, seed)).or_insert_with(|| {
            let h = House::generate(seed, &spec, cfg.robot.radius_m);
            let s = Scene::new(&h);
            (h, s)
        })
    }
}

/// Observer of every step (the agent's recorder, tests).
pub trait StepObserver {
    /// Whether the camera frames should be rendered for this observer even when the policy
    /// takes none (a recorder of a baseline's episode).
    fn wants_frames(&self) -> bool {
        false
    }
    /// One control step: the robot's state and, on a camera tick, the frame.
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
    // The camera runs at its own rate on the continuous robot (`[camera] rate_hz`); rendering
    // at every 20 Hz control tick would be work no real camera does.
    let ticks_per_frame = match mode {
        RobotMode::Discrete => 1,
        RobotMode::Continuous => cfg.camera.ticks_per_frame(cfg.robot.rate_hz),
    };
    let mut frame = Frame::new(cfg.camera.width, cfg.camera.height);
    let (policy_sees, observer_sees) = (policy.wants_frames(), observer.wants_frames());
    let perception = match cfg.perception.mode {
        PerceptionMode::Detector => PerceptionMode::Detector,
        _ => PerceptionMode::Gt,
    };
    let mut detector =
        (perception == PerceptionMode::Detector).then(|| Detector::new(&cfg.perception.detector));
    let mut holes = Vec::new();
    let ep_seed = derive_seed(
        ep.house_seed,
        ep.id
            .bytes()
            .fold(0u64, |h, b| h.wrapping_mul(131) ^ b as u64),
    );
    // Instance ids of the goal (object k renders as k + 1) and the pixels that count as seen.
    let goal_ids: Vec<u16> = ep.goal.instances.iter().map(|&k| k as u16 + 1).collect();
    let seen_px = ((cfg.perception.detector.min_area
        * (cfg.camera.width * cfg.camera.height) as f32)
        .ceil() as usize)
        .max(1);
    let mut goal_seen = false;
    let mut path = vec![[state.x, state.y]];
    let mut osr = field.success(nav, state.x, state.y) && ep.kind != crate::EpisodeKind::Vln
        || field.distance(nav, state.x, state.y) <= ep.goal.radius_m
            && ep.kind == crate::EpisodeKind::Vln;
    let mut stop_called = false;
    let mut steps = 0;
    while steps < budget {
        let wants = (policy_sees || observer_sees) && steps.is_multiple_of(ticks_per_frame);
        if wants {
            render(
                scene,
                house,
                &cfg.camera,
                state.pose(),
                steps as u32,
                &mut frame,
            );
            if !goal_seen {
                let n = frame
                    .instance
                    .iter()
                    .filter(|k| goal_ids.contains(k))
                    .count();
                goal_seen = n >= seen_px;
            }
            if let Some(det) = detector.as_mut() {
                let seed = derive_seed(ep_seed, steps as u64);
                let (w, h) = (frame.width, frame.height);
                let depth = &cfg.perception.depth;
                stereo_depth(&mut frame.depth, w, h, depth, &cfg.camera, seed, &mut holes);
                let mut out = frame.detections.take().unwrap_or_default();
                det.detect(&frame, house, &cfg.camera, state.pose(), seed, &mut out);
                frame.detections = Some(out);
            }
        }
        observer.step(ep, &state, wants.then_some(&frame), steps as f32 * dt);
        let ctx = StepContext {
            house,
            episode: ep,
            field: &field,
            state: &state,
            frame: (wants && policy_sees).then_some(&frame),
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
    let (ne, ne_snapped) = field.distance_snapped(nav, state.x, state.y);
    let goal_seen = policy_sees.then_some(goal_seen);
    let (ndtw, sdtw) = if ep.kind == crate::EpisodeKind::Vln {
        let g = house.grid;
        let reference: Vec<[f32; 2]> = nav
            .nearest_free(ep.start[0], ep.start[1], 0.3)
            .map(|i| nav.descend(&field.dist, i, 1000.0))
            .unwrap_or_default()
            .into_iter()
            .map(|i| {
                let (r, c) = g.cell(i);
                g.center(r, c)
            })
            .collect();
        let d_th = crate::EpisodeKind::Vln.success_radius();
        let v = ndtw(&resample(&reference, 0.25), &resample(&path, 0.25), d_th);
        (Some(v), Some(if success { v } else { 0.0 }))
    } else {
        (None, None)
    };
    let failure = (!success).then(|| Failure::classify(stop_called, &path, goal_seen, osr));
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
        soft_spl: soft_spl(ne, ep.geodesic_m, state.path_length),
        ndtw,
        sdtw,
        ne_snapped,
        goal_seen,
        failure,
        perception,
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
        let (house, scene) = cache.get(ep.house_seed, suite, cfg);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episodes::Houses;

    /// One cache serving suites of both house specs (a bench worker) keeps their houses apart: the
    /// same seed makes a larger house under `[hard_house]`.
    #[test]
    fn house_cache_keys_by_spec_and_seed() {
        let cfg = SimConfig::default();
        let standard = Suite::generate("objnav-mini", 2024, &cfg).unwrap();
        let mut hard = standard.clone();
        hard.houses = match standard.houses {
            Houses::Standard => Houses::Hard,
            Houses::Hard => Houses::Standard,
        };
        let seed = standard.episodes[0].house_seed;
        let mut cache = HouseCache::default();
        let a = cache.get(seed, &standard, &cfg).0.size;
        let b = cache.get(seed, &hard, &cfg).0.size;
        assert_ne!(a, b, "two specs, one seed: two houses");
        assert_eq!(cache.get(seed, &standard, &cfg).0.size, a);
    }

    /// Turns in place for `steps` steps, counting the frames it is given.
    struct Counter {
        steps: usize,
        frames: Vec<usize>,
    }

    impl Policy for Counter {
        fn name(&self) -> String {
            "counter".into()
        }
        fn privileged(&self) -> bool {
            false
        }
        fn wants_frames(&self) -> bool {
            true
        }
        fn act(&mut self, ctx: &StepContext) -> Command {
            if ctx.frame.is_some() {
                self.frames.push(ctx.step);
            }
            match (ctx.step + 1 >= self.steps, ctx.mode) {
                (true, _) => Command::Stop,
                (false, RobotMode::Continuous) => Command::Velocity { v: 0.0, w: 0.5 },
                (false, RobotMode::Discrete) => Command::Discrete(DiscreteAction::TurnLeft),
            }
        }
    }

    /// Records the steps on which it saw a frame.
    #[derive(Default)]
    struct Recorder {
        frames: Vec<usize>,
        steps: usize,
    }

    impl StepObserver for Recorder {
        fn wants_frames(&self) -> bool {
            true
        }
        fn step(&mut self, _: &Episode, _: &RobotState, frame: Option<&Frame>, _: f32) {
            if frame.is_some() {
                self.frames.push(self.steps);
            }
            self.steps += 1;
        }
    }

    fn frames_seen(cfg: &SimConfig, mode: RobotMode, policy: &mut dyn Policy) -> Vec<usize> {
        let suite = Suite::generate("objnav-mini", 2024, cfg).unwrap();
        let ep = &suite.episodes[0];
        let mut cache = HouseCache::default();
        let (house, scene) = cache.get(ep.house_seed, &suite, cfg);
        let mut rec = Recorder::default();
        run_episode(ep, house, scene, policy, mode, cfg, &mut rec).unwrap();
        rec.frames
    }

    /// The continuous robot sees a frame at the camera's rate, not at every control tick; the
    /// discrete robot after every action; a recorder gets frames for a policy that takes none.
    #[test]
    fn frames_come_at_the_camera_rate() {
        let mut cfg = SimConfig::default();
        cfg.camera.width = 32;
        cfg.camera.height = 24;
        assert_eq!((cfg.robot.rate_hz, cfg.camera.rate_hz), (20.0, 10.0));
        // (camera rate, robot, steps, the steps that get a frame)
        let cases: [(f32, RobotMode, usize, &[usize]); 4] = [
            (10.0, RobotMode::Continuous, 9, &[0, 2, 4, 6, 8]),
            (5.0, RobotMode::Continuous, 9, &[0, 4, 8]),
            // A camera faster than control: every tick.
            (50.0, RobotMode::Continuous, 4, &[0, 1, 2, 3]),
            // Discrete: a frame after every action, whatever the rate.
            (5.0, RobotMode::Discrete, 4, &[0, 1, 2, 3]),
        ];
        for (hz, mode, steps, want) in cases {
            cfg.camera.rate_hz = hz;
            let mut p = Counter {
                steps,
                frames: vec![],
            };
            let seen = frames_seen(&cfg, mode, &mut p);
            assert_eq!(p.frames, want, "{hz} Hz, {mode:?}");
            assert_eq!(
                seen, p.frames,
                "the observer sees the frames the policy sees"
            );
        }

        let mut blind = crate::policy::ShortestPath::default();
        cfg.camera.rate_hz = 10.0;
        let seen = frames_seen(&cfg, RobotMode::Continuous, &mut blind);
        assert!(
            seen.len() > 3 && seen.iter().all(|s| s % 2 == 0),
            "{seen:?}"
        );
    }

    #[test]
    fn camera_rate_is_checked() {
        let text = crate::config::EMBEDDED_SIM_TOML.replace("rate_hz = 10.0", "rate_hz = 0.0");
        let e = SimConfig::from_str(&text, std::path::Path::new("sim.toml")).unwrap_err();
        assert!(e.to_string().contains("camera.rate_hz"), "{e}");
    }
}
