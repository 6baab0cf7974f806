//! The agent as a simulator policy: the product's main job, an instruction in and an episode out.
//!
//! The simulator adapter only: it turns rendered frames into the agent's inputs (labels, or the
//! detector's boxes), the robot state into the pose, and the runtime's commands into the
//! simulator's; everything the robot does around the core (look-around, view capture, bump and
//! stall handling, triggers, the decision) is the [`Runtime`] the robot runs too. Decisions are
//! answered in lock-step. The privileged sources (the goal told to the oracle and expert
//! planners, the oracle intuition) live here and nowhere else.

use crate::config::AgentConfig;
use crate::dcon::planner::{EpisodeGoal, Planner};
use crate::dcon::prompt::Templates;
use crate::frame::Detection;
use crate::io::sim::{detections, frame, pose_of};
use crate::perception::boxes::OwnedDetection;
pub use crate::runtime::DecisionRecord;
use crate::runtime::{
    Answerer, Command as RtCommand, DiscreteMove, IntuitionUse, Motion, Navigator, RgbView,
    Runtime, Tick,
};
use crate::values::Weights;
use crate::viz::write_decision_maps;
use crate::Agent;
use instructnav_sim::policy::{Command, Policy, RobotMode, StepContext};
use instructnav_sim::render::instance_labels;
use instructnav_sim::robot::{DiscreteAction, RobotState};
use instructnav_sim::{Episode, House};
use std::path::PathBuf;

/// Where the intuition map's direction comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IntuitionSource {
    None,
    /// Privileged: the view (of 12, 30° apart) closest to the shortest path's direction.
    Oracle,
    /// A multimodal model picks one of the look-around's views ([`crate::intuition`]); a decision
    /// away from the last look-around first turns in place again.
    Vlm,
}

/// Sources removed for the paper's Table 4 ablations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Ablation {
    /// No dynamic re-planning: the first answer is reused at every later decision.
    pub dcon: bool,
    pub semantic: bool,
    pub action: bool,
    pub trajectory: bool,
    pub intuition: bool,
}

pub use crate::viz::MapPictures;

pub struct AgentPolicy {
    rt: Runtime,
    answerer: Answerer,
    intuition: IntuitionSource,
    maps: MapPictures,
    maps_dir: Option<PathBuf>,
    labels: Vec<&'static str>,
    mode: Option<RobotMode>,
    pub waypoints: Vec<[f32; 2]>,
    /// The current frame's detections (simulator detector mode), reused across frames.
    detections: Vec<OwnedDetection>,
}

impl AgentPolicy {
    pub fn new(
        cfg: &AgentConfig,
        planner: Box<dyn Planner>,
        intuition: IntuitionSource,
        ablation: Ablation,
        maps: MapPictures,
        maps_dir: Option<PathBuf>,
    ) -> Result<Self, crate::AgentError> {
        let mut agent = Agent::new(cfg)?;
        let v = &cfg.values;
        agent.set_weights(Weights {
            semantic: if ablation.semantic { 0.0 } else { v.w_semantic },
            action: if ablation.action { 0.0 } else { v.w_action },
            trajectory: if ablation.trajectory {
                0.0
            } else {
                v.w_trajectory
            },
            intuition: if ablation.intuition {
                0.0
            } else {
                v.w_intuition
            },
        });
        let mut nav = Navigator::new(agent);
        nav.reuse_first_answer = ablation.dcon;
        let mut rt = Runtime::new(nav, Motion::Discrete);
        let use_ = match intuition {
            _ if ablation.intuition => IntuitionUse::None,
            IntuitionSource::None => IntuitionUse::None,
            IntuitionSource::Oracle => IntuitionUse::Fixed,
            IntuitionSource::Vlm => IntuitionUse::Model,
        };
        rt.set_intuition(use_, crate::intuition::DEFAULT_SHOWN)
            .expect("the default view count is valid");
        Ok(Self {
            rt,
            answerer: Answerer::new(planner),
            intuition,
            maps,
            maps_dir,
            labels: Vec::new(),
            mode: None,
            waypoints: Vec::new(),
            detections: Vec::new(),
        })
    }

    /// Maps one rendered frame: the detector's boxes when the run has them, else the labels.
    fn observe(&mut self, f: &instructnav_sim::render::Frame, s: &RobotState, t: f64) {
        detections(f, &mut self.detections);
        let views: Vec<Detection> = self.detections.iter().map(|d| d.view()).collect();
        let agent = &mut self.rt.nav.agent;
        if let Err(e) = agent.observe(&frame(f, &self.labels, &views, s, t)) {
            tracing::warn!("{}: frame rejected: {e}", self.rt.nav.episode);
        }
    }

    /// The multimodal model behind `IntuitionSource::Vlm`, shown `views` of the 12 (4, 6 or 12).
    pub fn with_vlm(
        mut self,
        model: crate::intuition::IntuitionModel,
        views: usize,
    ) -> Result<Self, String> {
        if self.rt.intuition() == IntuitionUse::Model {
            self.rt.set_intuition(IntuitionUse::Model, views)?;
        }
        self.answerer.intuition = Some(model);
        Ok(self)
    }

    /// Landmark alignment uses this embedding model's similarity.
    pub fn with_embedder(mut self, e: Option<crate::dcon::planner::SharedEmbedder>) -> Self {
        self.answerer.embedder = e;
        self
    }

    pub fn with_templates(mut self, t: Templates) -> Self {
        self.rt.nav.templates = t;
        self
    }

    /// Decision records of the episodes run so far.
    pub fn records_mut(&mut self) -> &mut Vec<DecisionRecord> {
        &mut self.rt.nav.records
    }

    pub fn agent(&self) -> &Agent {
        &self.rt.nav.agent
    }

    /// The view (of 12, 30° apart around the robot's heading) nearest the shortest path's direction.
    fn oracle_yaw(&self, ctx: &StepContext) -> Option<f32> {
        let nav = &ctx.house.nav;
        let s = ctx.state;
        let i = nav.nearest_free(s.x, s.y, 0.3)?;
        let cells = nav.descend(&ctx.field.dist, i, 2.0);
        let (r, c) = ctx.house.grid.cell(*cells.last()?);
        let [tx, ty] = ctx.house.grid.center(r, c);
        if (tx - s.x).hypot(ty - s.y) < 0.2 {
            return None;
        }
        let want = (ty - s.y).atan2(tx - s.x);
        let step = std::f32::consts::TAU / 12.0;
        let k = ((want - s.yaw) / step).round();
        Some(s.yaw + k * step)
    }

    /// Answers a due decision in lock-step and applies it.
    fn decide(&mut self, mut job: crate::runtime::DecisionJob, ctx: &StepContext) {
        if self.rt.intuition() == IntuitionUse::Fixed {
            job.fixed_yaw = self.oracle_yaw(ctx);
        }
        let answered = self.answerer.answer(&job);
        let rec = self.rt.complete(job, answered);
        if let Some(w) = rec.waypoint {
            self.waypoints.push(w);
        }
        let nav = &self.rt.nav;
        let k = nav
            .records
            .iter()
            .filter(|r| r.episode == nav.episode)
            .count()
            - 1;
        if let Some(dir) = &self.maps_dir {
            write_decision_maps(&nav.agent, &dir.join(&nav.episode), k, self.maps);
        }
    }
}

impl Policy for AgentPolicy {
    fn name(&self) -> String {
        let i = match self.intuition {
            IntuitionSource::None => "none",
            IntuitionSource::Oracle => "oracle",
            IntuitionSource::Vlm => "vlm",
        };
        format!(
            "instructnav(dcon={}, intuition={i})",
            self.answerer.planner.name()
        )
    }
    fn privileged(&self) -> bool {
        self.answerer.planner.privileged() || self.intuition == IntuitionSource::Oracle
    }
    fn wants_frames(&self) -> bool {
        true
    }
    fn reset(&mut self, ep: &Episode, house: &House) {
        self.labels = instance_labels(house);
        if self.answerer.planner.privileged() {
            self.answerer.planner.set_goal(&EpisodeGoal {
                episode: ep.id.clone(),
                categories: ep.goal.categories.clone(),
                step_by_step: ep.kind == instructnav_sim::EpisodeKind::Vln,
            });
        }
        self.answerer.reset(&ep.instruction);
        let start = crate::geom::Pose2 {
            x: ep.start[0],
            y: ep.start[1],
            yaw: ep.start[2],
        };
        // The robot mode is known at the first step; the runtime's look-around starts now.
        self.mode = None;
        self.rt.reset(&ep.id, &ep.instruction, start, 0.0);
        self.waypoints.clear();
    }
    fn act(&mut self, ctx: &StepContext) -> Command {
        if self.mode != Some(ctx.mode) {
            self.mode = Some(ctx.mode);
            let motion = match ctx.mode {
                RobotMode::Continuous => Motion::Continuous,
                RobotMode::Discrete => Motion::Discrete,
            };
            self.rt.set_motion(motion);
        }
        let s = ctx.state;
        let t = ctx.time as f64;
        // Odometry every step, as the robot has it; the frame when there is one.
        self.rt.nav.agent.update_pose(pose_of(s), t);
        let frame = ctx.frame;
        if let Some(f) = frame {
            self.observe(f, s, t);
        }
        let rgb = frame.map(|f| RgbView {
            width: f.width,
            height: f.height,
            rgb: &f.rgb,
        });
        let cmd = match self.rt.tick(t, ctx.step, rgb) {
            Tick::Act(c) => c,
            Tick::Decide(job) => {
                self.decide(*job, ctx);
                self.rt.follow(t)
            }
        };
        tracing::debug!(
            "{} step {}: pose ({:.2}, {:.2}, {:.2}) path {} cells, end {:?}, command {cmd:?}",
            self.rt.nav.episode,
            ctx.step,
            s.x,
            s.y,
            s.yaw,
            self.rt.nav.agent.path().len(),
            self.rt.nav.path_end(),
        );
        match (cmd, ctx.mode) {
            (RtCommand::Stop, RobotMode::Discrete) => Command::Discrete(DiscreteAction::Stop),
            (RtCommand::Stop, RobotMode::Continuous) => Command::Stop,
            (RtCommand::Discrete(m), _) => Command::Discrete(match m {
                DiscreteMove::Forward => DiscreteAction::MoveForward,
                DiscreteMove::Left => DiscreteAction::TurnLeft,
                DiscreteMove::Right => DiscreteAction::TurnRight,
            }),
            (RtCommand::Velocity(v), _) => Command::Velocity { v: v.v, w: v.w },
        }
    }
}
