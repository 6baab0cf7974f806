//! The agent as a simulator policy: the product's main job, an instruction in and an episode out.
//!
//! Per step: the rendered frame is observed (mapping). The episode starts with a look-around (12
//! turns of 30°, as the authors do). A decision is taken at the start and whenever a trigger fires —
//! the waypoint is reached, there is no path, the path is blocked, the robot has moved 3 m since the
//! last plan, or it is stuck — and then: the DCoN prompt is rendered, the planner answers, the answer
//! is parsed (a failure falls back to Explore and is recorded), the landmark is aligned to an observed
//! label (unobserved → the step explores), the intuition source may pick a view direction, and the
//! agent computes the value maps, the waypoint and the A* path. Between decisions the discrete robot
//! tracks the path rotate-then-forward (turn while the heading error to a point 0.5 m ahead exceeds
//! 15°, else step forward). The episode stops when the plan's Flag is set and the aligned landmark is
//! within reach (0.8 m).

use crate::config::AgentConfig;
use crate::dcon::planner::{OraclePlanner, Planner};
use crate::dcon::prompt::Templates;
use crate::frame::Detection;
use crate::io::sim::{detections, frame, pose_of};
pub use crate::navigator::DecisionRecord;
use crate::navigator::Navigator;
use crate::perception::boxes::OwnedDetection;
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
    /// away from the last look-around first turns in place again (discrete robot).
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
    nav: Navigator,
    planner: Box<dyn Planner>,
    oracle: bool,
    intuition: IntuitionSource,
    ablation: Ablation,
    maps: MapPictures,
    maps_dir: Option<PathBuf>,
    labels: Vec<&'static str>,
    look_left: usize,
    last_pos: [f32; 2],
    last_was_forward: bool,
    stalled_ticks: usize,
    /// Continuous look-around: rotation so far (rad), last yaw, next view to keep.
    look_turned: f32,
    look_prev_yaw: f32,
    look_next: usize,
    last_ref_v: f32,
    pub waypoints: Vec<[f32; 2]>,
    vlm: Option<crate::intuition::VlmIntuition>,
    /// A decision waiting for the look-around it needs.
    pending: Option<&'static str>,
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
        let oracle = planner.name() == "oracle";
        let mut nav = Navigator::new(agent);
        nav.reuse_first_answer = ablation.dcon;
        Ok(Self {
            nav,
            planner,
            oracle,
            intuition,
            ablation,
            maps,
            maps_dir,
            labels: Vec::new(),
            look_left: 0,
            last_pos: [0.0; 2],
            last_was_forward: false,
            stalled_ticks: 0,
            look_turned: 0.0,
            look_prev_yaw: 0.0,
            look_next: 0,
            last_ref_v: 0.0,
            waypoints: Vec::new(),
            vlm: None,
            pending: None,
            detections: Vec::new(),
        })
    }

    /// Maps one rendered frame: the detector's boxes when the run has them, else the labels.
    fn observe(&mut self, f: &instructnav_sim::render::Frame, s: &RobotState, t: f64) {
        detections(f, &mut self.detections);
        let views: Vec<Detection> = self.detections.iter().map(|d| d.view()).collect();
        if let Err(e) = self
            .nav
            .agent
            .observe(&frame(f, &self.labels, &views, s, t))
        {
            tracing::warn!("{}: frame rejected: {e}", self.nav.episode);
        }
    }

    /// The multimodal model behind `IntuitionSource::Vlm`.
    pub fn with_vlm(mut self, v: crate::intuition::VlmIntuition) -> Self {
        self.vlm = Some(v);
        self
    }

    /// The model's pick among the look-around's views, and how it came about.
    fn vlm_yaw(&mut self) -> Option<crate::intuition::IntuitionOutcome> {
        let v = self.vlm.as_mut()?;
        let agent = &self.nav.agent;
        let pose = agent.pose();
        let cam = &agent.config().camera;
        let (hfov, range) = (cam.hfov(), cam.depth_max_m);
        let map = &agent.map;
        let out = v.ask(
            &self.nav.templates.intuition,
            self.nav.instruction(),
            |yaw| {
                crate::values::intuition::any_navigable(
                    map,
                    pose,
                    crate::values::IntuitionCone { yaw, hfov, range },
                )
            },
        );
        if let Some(e) = &out.error {
            tracing::info!(
                "{}: intuition: {e} (answers {:?})",
                self.nav.episode,
                out.answers
            );
        }
        Some(out)
    }

    /// Keeps the current frame as view `k` of the look-around for the intuition model.
    fn keep_view(&mut self, k: usize, ctx: &StepContext) {
        let s = ctx.state;
        if let (Some(v), Some(f)) = (self.vlm.as_mut(), ctx.frame) {
            let view = crate::intuition::View {
                yaw: s.yaw,
                width: f.width,
                height: f.height,
                rgb: f.rgb.clone(),
            };
            v.capture(k, [s.x, s.y], view);
        }
    }

    /// One step of the discrete robot's in-place look-around (one 30° turn per view).
    fn look_step(&mut self, ctx: &StepContext) -> Command {
        self.keep_view(crate::intuition::VIEWS - self.look_left, ctx);
        self.look_left -= 1;
        self.last_was_forward = false;
        Command::Discrete(DiscreteAction::TurnLeft)
    }

    /// A new look-around (12 views, one full turn) from heading `yaw`.
    fn start_look_around(&mut self, yaw: f32) {
        self.look_left = crate::intuition::VIEWS;
        self.look_turned = 0.0;
        self.look_prev_yaw = yaw;
        self.look_next = 0;
    }

    /// Whether the multimodal model would be asked for views it does not have from here: the
    /// decision then waits for a fresh look-around.
    fn needs_views(&self, at: [f32; 2]) -> bool {
        self.intuition == IntuitionSource::Vlm
            && !self.ablation.intuition
            && self.vlm.as_ref().is_some_and(|v| !v.fresh_at(at))
    }

    /// Defers decision `trigger` until a fresh look-around from here has captured the views.
    fn look_before(&mut self, trigger: &'static str, yaw: f32) {
        self.pending = Some(trigger);
        if let Some(v) = self.vlm.as_mut() {
            v.clear();
        }
        self.start_look_around(yaw);
    }

    /// Landmark alignment uses this embedding model's similarity.
    pub fn with_embedder(mut self, e: Option<crate::dcon::planner::SharedEmbedder>) -> Self {
        self.nav.embedder = e;
        self
    }

    pub fn with_templates(mut self, t: Templates) -> Self {
        self.nav.templates = t;
        self
    }

    /// Decision records of the episodes run so far.
    pub fn records_mut(&mut self) -> &mut Vec<DecisionRecord> {
        &mut self.nav.records
    }

    pub fn agent(&self) -> &Agent {
        &self.nav.agent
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

    fn decide(&mut self, trigger: &'static str, ctx: &StepContext) {
        let vlm = match self.intuition {
            IntuitionSource::Vlm if !self.ablation.intuition => self.vlm_yaw(),
            _ => None,
        };
        let intuition_yaw = match self.intuition {
            IntuitionSource::Oracle if !self.ablation.intuition => self.oracle_yaw(ctx),
            _ => vlm.as_ref().and_then(|o| o.yaw),
        };
        self.nav.decide(
            self.planner.as_mut(),
            trigger,
            ctx.step,
            ctx.time,
            intuition_yaw,
        );
        let rec = self.nav.records.last_mut().expect("decide records");
        rec.intuition = vlm;
        if let Some(w) = rec.waypoint {
            self.waypoints.push(w);
        }
        let k = self
            .nav
            .records
            .iter()
            .filter(|r| r.episode == self.nav.episode)
            .count()
            - 1;
        self.write_maps(k);
    }

    fn write_maps(&self, k: usize) {
        if let Some(dir) = &self.maps_dir {
            write_decision_maps(&self.nav.agent, &dir.join(&self.nav.episode), k, self.maps);
        }
    }

    /// Rotate-then-forward toward the point 0.5 m down the path from its point nearest the robot.
    fn follow(&self) -> DiscreteAction {
        let spec = self.nav.agent.map.spec;
        let p = self.nav.agent.pose();
        let pts = self.nav.agent.path();
        let d = |&(r, c): &(usize, usize)| {
            let q = spec.center(r, c);
            (q[0] - p.x).hypot(q[1] - p.y)
        };
        let nearest = (0..pts.len())
            .min_by(|&a, &b| d(&pts[a]).total_cmp(&d(&pts[b])))
            .unwrap_or(0);
        let target = pts[nearest.min(pts.len())..]
            .iter()
            .find(|q| d(q) >= 0.5)
            .map(|&(r, c)| spec.center(r, c))
            .or_else(|| self.nav.path_end());
        let Some([tx, ty]) = target else {
            return DiscreteAction::TurnLeft;
        };
        let err = crate::values::wrap_angle((ty - p.y).atan2(tx - p.x) - p.yaw);
        let half = 15f32.to_radians() + 1e-3;
        if err > half {
            DiscreteAction::TurnLeft
        } else if err < -half {
            DiscreteAction::TurnRight
        } else {
            DiscreteAction::MoveForward
        }
    }
}

impl AgentPolicy {
    /// The continuous robot at the control rate: the same mapping and decisions, and between them
    /// `Agent::control` (tracker → clarabel QP → safety → watchdog) drives the base. The look-around
    /// turns in place at 1 rad/s (ramped within the angular acceleration limit); a commanded forward
    /// speed that does not move the robot for 0.5 s is a bump.
    fn act_continuous(&mut self, ctx: &StepContext) -> Command {
        let s = ctx.state;
        let t = ctx.time as f64;
        if let Some(f) = ctx.frame {
            self.observe(f, s, t);
        }
        let limits = *self.nav.agent.controller.limits();
        let last = self.nav.agent.controller.last_command();
        let moved = (s.x - self.last_pos[0]).hypot(s.y - self.last_pos[1]);
        self.last_pos = [s.x, s.y];
        // Stalled: the tracker wants to move but the robot does not (blocked, or held by the safety
        // layer at an obstacle the plan grazes). Either way the plan needs to change.
        if self.last_ref_v.abs() > 0.05 && moved < 0.002 {
            self.stalled_ticks += 1;
            if self.stalled_ticks as f32 * limits.dt >= 0.5 {
                // Commanded to move and did not: a real bump, ahead or (backing up) behind. Held by
                // the safety layer: only the plan has to change.
                if last.v.abs() > 0.05 {
                    let mut p = pose_of(s);
                    if last.v < 0.0 {
                        p.yaw += std::f32::consts::PI;
                    }
                    self.nav.agent.observe_bump(p);
                }
                self.nav.stuck = 2;
                self.stalled_ticks = 0;
            }
        } else {
            self.stalled_ticks = 0;
        }
        if self.look_left > 0 {
            return self.look_continuous(ctx);
        }
        self.nav.check_progress(ctx.time);
        if self.nav.flag && self.nav.target_reached() && last.v.abs() < 0.05 {
            return Command::Stop;
        }
        if let Some(tr) = self.pending.take().or_else(|| self.nav.trigger()) {
            if self.needs_views([s.x, s.y]) {
                self.look_before(tr, s.yaw);
                return self.look_continuous(ctx);
            }
            self.decide(tr, ctx);
        }
        let out = self.nav.agent.control(t);
        tracing::debug!(
            "{} t {t:.2} pose ({:.2},{:.2},{:.2}) ref {:?} cmd {:?} safety {:?} watchdog {:?} goal {} recovering {} path {}",
            self.nav.episode,
            s.x,
            s.y,
            s.yaw,
            out.reference,
            out.twist,
            out.safety,
            out.watchdog,
            out.goal_reached,
            out.recovering,
            self.nav.agent.path().len()
        );
        self.last_ref_v = out.reference.v;
        if self.nav.flag && self.nav.target_reached() {
            // Brake through the smoother's limits, then stop.
            let d = limits.decelerate(last);
            return if d.v.abs() < 1e-3 && d.w.abs() < 1e-3 {
                Command::Stop
            } else {
                Command::Velocity { v: d.v, w: d.w }
            };
        }
        Command::Velocity {
            v: out.twist.v,
            w: out.twist.w,
        }
    }
}

impl AgentPolicy {
    /// The continuous robot's look-around: brake to a stop, then one full turn in place at
    /// [`LOOK_TURN_RPS`] through the smoother and the safety layer, keeping the first frame at or
    /// past each 30° of turn as a view for the intuition model.
    fn look_continuous(&mut self, ctx: &StepContext) -> Command {
        let s = ctx.state;
        let t = ctx.time as f64;
        self.nav.agent.update_pose(pose_of(s), t);
        let turned = crate::values::wrap_angle(s.yaw - self.look_prev_yaw);
        self.look_prev_yaw = s.yaw;
        let braking = self.nav.agent.controller.last_command().v.abs() > 1e-3;
        let step = std::f32::consts::TAU / crate::intuition::VIEWS as f32;
        if !braking {
            self.look_turned += turned;
            if ctx.frame.is_some() {
                while self.look_next < crate::intuition::VIEWS
                    && self.look_turned + 1e-3 >= self.look_next as f32 * step
                {
                    self.keep_view(self.look_next, ctx);
                    self.look_next += 1;
                }
            }
            if self.look_turned >= std::f32::consts::TAU - 1e-3 {
                self.look_left = 0;
            }
        }
        let w = if braking { 0.0 } else { LOOK_TURN_RPS };
        let out = self
            .nav
            .agent
            .control_toward(t, crate::control::Twist { v: 0.0, w });
        self.last_ref_v = 0.0;
        Command::Velocity {
            v: out.twist.v,
            w: out.twist.w,
        }
    }
}

/// Turn rate of the continuous robot's look-around, rad/s.
const LOOK_TURN_RPS: f32 = 1.0;

impl Policy for AgentPolicy {
    fn name(&self) -> String {
        let i = match self.intuition {
            IntuitionSource::None => "none",
            IntuitionSource::Oracle => "oracle",
            IntuitionSource::Vlm => "vlm",
        };
        format!("instructnav(dcon={}, intuition={i})", self.planner.name())
    }
    fn privileged(&self) -> bool {
        self.planner.privileged() || self.intuition == IntuitionSource::Oracle
    }
    fn wants_frames(&self) -> bool {
        true
    }
    fn reset(&mut self, ep: &Episode, house: &House) {
        self.labels = instance_labels(house);
        if self.oracle {
            self.planner = Box::new(OraclePlanner {
                goals: ep.goal.categories.clone(),
            });
        }
        self.planner.reset(&ep.instruction);
        let start = crate::values::Pose2 {
            x: ep.start[0],
            y: ep.start[1],
            yaw: ep.start[2],
        };
        self.nav.reset(&ep.id, &ep.instruction, start);
        self.pending = None;
        if let Some(v) = self.vlm.as_mut() {
            v.clear();
        }
        self.last_pos = [start.x, start.y];
        self.last_was_forward = false;
        self.stalled_ticks = 0;
        self.start_look_around(start.yaw);
        self.last_ref_v = 0.0;
        self.waypoints.clear();
    }
    fn act(&mut self, ctx: &StepContext) -> Command {
        if ctx.mode == RobotMode::Continuous {
            return self.act_continuous(ctx);
        }
        let s = ctx.state;
        if let Some(f) = ctx.frame {
            self.observe(f, s, ctx.time as f64);
        } else {
            self.nav.agent.update_pose(pose_of(s), ctx.time as f64);
        }
        if self.last_was_forward && (s.x - self.last_pos[0]).hypot(s.y - self.last_pos[1]) < 0.05 {
            self.nav.stuck += 1;
            self.nav.agent.observe_bump(pose_of(s));
        }
        self.last_pos = [s.x, s.y];
        if self.look_left > 0 {
            return self.look_step(ctx);
        }
        if self.nav.flag && self.nav.target_reached() {
            return Command::Discrete(DiscreteAction::Stop);
        }
        if let Some(t) = self.pending.take().or_else(|| self.nav.trigger()) {
            // The model needs views from here: turn in place first, decide after.
            if self.needs_views([s.x, s.y]) {
                self.look_before(t, s.yaw);
                return self.look_step(ctx);
            }
            self.decide(t, ctx);
            if self.nav.flag && self.nav.target_reached() {
                return Command::Discrete(DiscreteAction::Stop);
            }
        }
        let a = self.follow();
        tracing::debug!(
            "{} step {}: pose ({:.2}, {:.2}, {:.2}) path {} cells, end {:?}, stuck {}, action {a:?}",
            self.nav.episode,
            ctx.step,
            s.x,
            s.y,
            s.yaw,
            self.nav.agent.path().len(),
            self.nav.path_end(),
            self.nav.stuck
        );
        self.last_was_forward = a == DiscreteAction::MoveForward;
        Command::Discrete(a)
    }
}
