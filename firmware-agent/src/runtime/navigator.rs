//! The decision loop around the [`Agent`], the same in the simulator, in recorded-stream replay and
//! on the robot: when to decide ([`Navigator::trigger`]), the DCoN prompt ([`Navigator::request`]),
//! and what an answer does ([`Navigator::complete`]): parse (a failure falls back to Explore, and
//! the fallback is recorded), align the landmark to an observed label (unobserved → Explore), apply
//! it to the value maps and plan the A* path (no path → Explore), and record the decision.
//! Alignment is exact → synonyms → embedding similarity ≥ [`EMBED_THRESHOLD`] when an embedder
//! is set.
//!
//! Who answers is not the navigator's business: the simulator and replay ask the planner in
//! lock-step ([`Navigator::decide`]); the robot runtime asks it on another thread with a deadline
//! and hands the answer (or the missed deadline) to [`Navigator::complete`].

use super::decision::{interpret, plan_interpreted, Interpreted};
use crate::dcon::planner::{similarity_fn, Planner, PlannerError, SharedEmbedder};
use crate::dcon::prompt::{DecisionRequest, Templates};
use crate::dcon::NavAction;
use crate::geom::Pose2;
use crate::{Agent, PlanOutcome};
use serde::Serialize;
use std::time::Instant;

/// Why a decision is due. Serialised in snake_case, as records have always named them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Trigger {
    /// The first decision of an episode.
    Start,
    /// The last plan failed or left no path.
    NoPath,
    WaypointReached,
    /// 3 m driven since the last plan.
    #[serde(rename = "moved_3m")]
    Moved3m,
    /// Bumped or stalled (see [`Event`]).
    Stuck,
    /// A cell of the path ahead is no longer navigable.
    PathBlocked,
    /// The progress clock ran out ([`PROGRESS_TIMEOUT_S`]).
    NoProgress,
    /// The localisation jumped.
    PoseJump,
    /// The robot's planner answered after its deadline; the decision that fell back is re-taken.
    AfterLateAnswer,
}

impl Trigger {
    pub fn as_str(self) -> &'static str {
        match self {
            Trigger::Start => "start",
            Trigger::NoPath => "no_path",
            Trigger::WaypointReached => "waypoint_reached",
            Trigger::Moved3m => "moved_3m",
            Trigger::Stuck => "stuck",
            Trigger::PathBlocked => "path_blocked",
            Trigger::NoProgress => "no_progress",
            Trigger::PoseJump => "pose_jump",
            Trigger::AfterLateAnswer => "after_late_answer",
        }
    }
}

impl std::fmt::Display for Trigger {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Something that happened to the robot, reported by whoever drives the navigator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// A bump at this pose (the base's hazard sensor, or a forward move that did not move): the
    /// cells just ahead become obstacles; two make the robot `stuck`.
    Bump(Pose2),
    /// Commanded to move and held (by the safety layer, say) long enough: re-plan now.
    Stalled,
    /// The localisation jumped: re-plan once.
    PoseJump,
    /// A late answer freed the robot's planner: re-take the decision that fell back.
    LateAnswer,
}

/// Within this distance of the aligned landmark a flagged plan stops the episode.
pub const REACH_M: f32 = 0.8;

/// A waypoint closer than this to the robot counts as reached.
pub const WAYPOINT_REACHED_M: f32 = 0.35;

/// The "arrived" stops apply only this close to the flagged landmark (the success radii of the
/// tasks are 1 m and more).
pub const ARRIVED_MAX_M: f32 = 1.0;

/// No progress: a robot that has stayed within this distance of one spot for
/// [`PROGRESS_TIMEOUT_S`] re-plans (`no_progress`), as Nav2's progress checker does.
pub const PROGRESS_RADIUS_M: f32 = 0.3;
/// See [`PROGRESS_RADIUS_M`].
pub const PROGRESS_TIMEOUT_S: f32 = 10.0;
/// Previous actions the DCoN prompt's chain names, newest last: an episode's whole chain in the
/// simulator (episodes decide far fewer times), the recent part of it on a robot that runs for
/// hours, so the prompt and its latency stay bounded.
pub const CHAIN_KEPT: usize = 32;

/// One decision, as written to `decisions.jsonl` and the `decision` topic.
#[derive(Debug, Clone, Serialize)]
pub struct DecisionRecord {
    pub episode: String,
    pub step: usize,
    pub time_s: f32,
    pub trigger: Trigger,
    pub planner: String,
    pub privileged: bool,
    pub prompt: String,
    pub answer: String,
    pub parse_error: Option<String>,
    pub action: NavAction,
    pub landmark: Option<String>,
    pub aligned_landmark: Option<String>,
    pub flag: bool,
    pub fallback: Option<String>,
    /// Wall-clock time the planner took (not deterministic; left out of replay outputs).
    pub latency_ms: f64,
    pub intuition_yaw: Option<f32>,
    /// The multimodal model's answers behind `intuition_yaw` (the VLM intuition source only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub intuition: Option<crate::intuition::IntuitionOutcome>,
    pub waypoint: Option<[f32; 2]>,
    pub path_cells: usize,
    pub plan_error: Option<String>,
}

/// A decision that is due: the request and its rendered prompt.
#[derive(Debug, Clone)]
pub struct PendingDecision {
    pub trigger: Trigger,
    pub step: usize,
    pub time_s: f32,
    pub request: DecisionRequest,
    pub prompt: String,
}

pub struct Navigator {
    pub agent: Agent,
    pub templates: Templates,
    /// Ablation "w/o DCoN": the first answer is reused at every later decision.
    pub reuse_first_answer: bool,
    pub episode: String,
    instruction: String,
    previous: Vec<(NavAction, Option<String>)>,
    /// The last plan's Flag, set only with an aligned landmark.
    pub flag: bool,
    pub target: Option<String>,
    /// The robot stands where a flagged approach to the target ends: the plan's waypoint was
    /// already reached when it was made (no cell the robot fits on is nearer the target), or the
    /// decision came from reaching the waypoint of the same flagged approach.
    arrived: bool,
    first_answer: Option<String>,
    last_plan_pos: [f32; 2],
    /// Where and since when (stream seconds) the robot has stayed within [`PROGRESS_RADIUS_M`].
    progress_at: [f32; 2],
    progress_since: f32,
    /// Bumps since the last plan (≥ 2 fire the `stuck` trigger); see [`Navigator::report`].
    stuck: usize,
    /// A reason to re-plan that fires once (progress clock, pose jump, late answer).
    replan: Option<Trigger>,
    pub records: Vec<DecisionRecord>,
    /// Embedding similarity for landmark alignment (MiniLM), when given.
    pub embedder: Option<SharedEmbedder>,
}

impl Navigator {
    pub fn new(agent: Agent) -> Self {
        Navigator {
            templates: agent.config().prompts.clone(),
            agent,
            reuse_first_answer: false,
            episode: String::new(),
            instruction: String::new(),
            previous: Vec::new(),
            flag: false,
            target: None,
            arrived: false,
            first_answer: None,
            last_plan_pos: [0.0; 2],
            progress_at: [0.0; 2],
            progress_since: f32::NAN,
            stuck: 0,
            replan: None,
            records: Vec::new(),
            embedder: None,
        }
    }

    /// A new episode: the instruction, and the pose the map is centred on.
    pub fn reset(&mut self, episode: &str, instruction: &str, start: Pose2) {
        self.agent.reset(start);
        self.episode = episode.to_string();
        self.instruction = instruction.to_string();
        self.previous.clear();
        self.flag = false;
        self.target = None;
        self.arrived = false;
        self.first_answer = None;
        self.last_plan_pos = [start.x, start.y];
        self.progress_at = [start.x, start.y];
        self.progress_since = f32::NAN;
        self.stuck = 0;
        self.replan = None;
    }

    /// Called at the control rate with the stream clock: a robot that has stayed within
    /// [`PROGRESS_RADIUS_M`] for [`PROGRESS_TIMEOUT_S`] re-plans. The stall test (commanded forward,
    /// not moving) misses a robot that turns in place: held by the fit test it turned back and
    /// forth on one spot for four minutes (objnav-val-043 on the continuous robot).
    pub fn check_progress(&mut self, now_s: f32) {
        let p = self.agent.pose();
        let far = (p.x - self.progress_at[0]).hypot(p.y - self.progress_at[1]) > PROGRESS_RADIUS_M;
        if far || self.progress_since.is_nan() {
            self.progress_at = [p.x, p.y];
            self.progress_since = now_s;
        } else if now_s - self.progress_since >= PROGRESS_TIMEOUT_S && self.replan.is_none() {
            self.replan = Some(Trigger::NoProgress);
            self.progress_since = now_s;
        }
    }

    pub fn instruction(&self) -> &str {
        &self.instruction
    }

    /// Something happened to the robot (see [`Event`]).
    pub fn report(&mut self, e: Event) {
        match e {
            Event::Bump(pose) => {
                self.agent.observe_bump(pose);
                self.stuck += 1;
            }
            Event::Stalled => self.stuck = self.stuck.max(2),
            Event::PoseJump => self.replan = Some(Trigger::PoseJump),
            Event::LateAnswer => self.replan = Some(Trigger::AfterLateAnswer),
        }
    }

    /// The pending once-only re-plan reason, if any (tests, logs).
    pub fn replan(&self) -> Option<Trigger> {
        self.replan
    }

    /// Labels observed so far, in the order the map learnt them.
    pub fn observed(&self) -> Vec<String> {
        self.agent
            .map
            .observed_labels()
            .map(|(_, n)| n.to_string())
            .collect()
    }

    /// The plan is flagged and its landmark is within [`REACH_M`], or the robot has arrived where a
    /// flagged approach ends and is within [`ARRIVED_MAX_M`] of the landmark (it can get no nearer:
    /// the landmark is on a desk against a wall, say): stop. Without the second rule a robot just
    /// beyond the reach re-planned the same waypoint at its feet, one decision per step, or, the
    /// trajectory map having lowered the cells it had just visited, went off to a far corner.
    pub fn target_reached(&self) -> bool {
        if self.arrived {
            return true;
        }
        let Some(t) = &self.target else { return false };
        let Some(id) = self.agent.map.labels.find(t) else {
            return false;
        };
        let p = self.agent.pose();
        self.agent.map.distance_to_label(id, p.x, p.y) <= REACH_M
    }

    pub fn done(&self) -> bool {
        self.flag && self.target_reached()
    }

    pub fn path_end(&self) -> Option<[f32; 2]> {
        let spec = self.agent.map.spec;
        self.agent.path().last().map(|&(r, c)| spec.center(r, c))
    }

    /// Why a decision is due now, if one is: the first one, no path, the waypoint reached, 3 m
    /// since the last plan, stuck, the path ahead blocked, or the caller's `replan` reason.
    ///
    /// The 3 m re-plan is skipped while the plan approaches its final target (Flag set, landmark
    /// observed): it would only swap one instance of the target for another (the trajectory map
    /// keeps lowering the cells on the way), and with several instances in sight the robot went
    /// from one to the next without reaching any.
    pub fn trigger(&self) -> Option<Trigger> {
        let p = self.agent.pose();
        let Some(out) = self.agent.last_outcome() else {
            return Some(Trigger::Start);
        };
        if let Some(r) = self.replan {
            return Some(r);
        }
        if out.error.is_some() || self.agent.path().len() < 2 {
            return Some(Trigger::NoPath);
        }
        if self
            .path_end()
            .is_some_and(|e| (e[0] - p.x).hypot(e[1] - p.y) < WAYPOINT_REACHED_M)
        {
            return Some(Trigger::WaypointReached);
        }
        let committed = self.flag && out.landmark_found;
        if !committed && (p.x - self.last_plan_pos[0]).hypot(p.y - self.last_plan_pos[1]) >= 3.0 {
            return Some(Trigger::Moved3m);
        }
        if self.stuck >= 2 {
            return Some(Trigger::Stuck);
        }
        let spec = self.agent.map.spec;
        let blocked = self
            .agent
            .path()
            .iter()
            .take(12)
            .skip(1)
            .any(|&(r, c)| !self.agent.map.is_navigable(spec.index(r, c)));
        blocked.then_some(Trigger::PathBlocked)
    }

    /// The prompt for a decision due now.
    pub fn request(&self, trigger: Trigger, step: usize, time_s: f32) -> PendingDecision {
        let request = DecisionRequest {
            instruction: self.instruction.clone(),
            previous: self.previous.clone(),
            observed: self.observed(),
        };
        let prompt = request.render(&self.templates.dcon);
        PendingDecision {
            trigger,
            step,
            time_s,
            request,
            prompt,
        }
    }

    /// The first answer, when the w/o-DCoN ablation reuses it for every later decision.
    pub fn reused_answer(&self) -> Option<&str> {
        self.first_answer
            .as_deref()
            .filter(|_| self.reuse_first_answer)
    }

    /// The answer to `p` from `planner` (or the first answer again, under the w/o-DCoN ablation).
    pub fn ask(
        &self,
        planner: &mut dyn Planner,
        p: &PendingDecision,
    ) -> Result<String, PlannerError> {
        match self.reused_answer() {
            Some(a) => Ok(a.to_string()),
            None => planner.answer(&p.request, &p.prompt),
        }
    }

    /// Lock-step decision: ask `planner` now and apply its answer.
    pub fn decide(
        &mut self,
        planner: &mut dyn Planner,
        trigger: Trigger,
        step: usize,
        time_s: f32,
        intuition_yaw: Option<f32>,
    ) -> &DecisionRecord {
        let p = self.request(trigger, step, time_s);
        let t0 = Instant::now();
        let answer = self.ask(planner, &p);
        let latency_ms = t0.elapsed().as_secs_f64() * 1e3;
        let who = (planner.name(), planner.privileged());
        self.complete(p, answer, latency_ms, who, intuition_yaw)
    }

    /// Applies an answer (or the planner's failure, e.g. a missed deadline) to the maps and plan:
    /// [`interpret`] → [`plan_interpreted`] on this agent → [`Navigator::finish`].
    pub fn complete(
        &mut self,
        p: PendingDecision,
        answer: Result<String, PlannerError>,
        latency_ms: f64,
        who: (String, bool),
        intuition_yaw: Option<f32>,
    ) -> &DecisionRecord {
        let mut i = {
            let sim = self.embedder.as_ref().map(similarity_fn);
            let sim = sim.as_ref().map(|f| f as &dyn Fn(&str, &str) -> f32);
            interpret(answer, &p.request.observed, sim)
        };
        let agent = &mut self.agent;
        let out = plan_interpreted(&mut i, intuition_yaw, |d| agent.apply(d));
        self.finish(p, i, out, latency_ms, who, intuition_yaw)
    }

    /// Records a decision whose plan is in place (planned on this agent, or made elsewhere and
    /// [`adopted`](Agent::adopt)): the Flag, the target, whether the robot has arrived, the plan
    /// history and the record.
    pub fn finish(
        &mut self,
        p: PendingDecision,
        i: Interpreted,
        out: PlanOutcome,
        latency_ms: f64,
        (planner, privileged): (String, bool),
        intuition_yaw: Option<f32>,
    ) -> &DecisionRecord {
        let Interpreted {
            text,
            planner_ok,
            parse_error,
            action,
            landmark,
            aligned,
            flag,
            fallback,
        } = i;
        if self.first_answer.is_none() && planner_ok {
            self.first_answer = Some(text.clone());
        }
        // Before the new plan replaces them: was this decision due to reaching the waypoint of a
        // flagged approach to the same target?
        let same_approach_reached = p.trigger == Trigger::WaypointReached
            && self.flag
            && self.target == aligned
            && self
                .previous
                .last()
                .is_some_and(|(a, _)| a.normalise(None).0 == NavAction::Approach);
        self.flag = flag && aligned.is_some();
        self.target = aligned.clone();
        let pose = self.agent.pose();
        let near_target = |t: &str| {
            let map = &self.agent.map;
            map.labels
                .find(t)
                .is_some_and(|id| map.distance_to_label(id, pose.x, pose.y) <= ARRIVED_MAX_M)
        };
        let at_waypoint = out.error.is_none()
            && self
                .path_end()
                .is_some_and(|e| (e[0] - pose.x).hypot(e[1] - pose.y) < WAYPOINT_REACHED_M);
        self.arrived = self.flag
            && action == NavAction::Approach
            && (at_waypoint || same_approach_reached)
            && aligned.as_deref().is_some_and(near_target);
        if self.previous.len() == CHAIN_KEPT {
            self.previous.remove(0);
        }
        self.previous.push((action, landmark.clone()));
        self.last_plan_pos = [pose.x, pose.y];
        // A new plan gets its own 10 s (a robot that stood while a slow planner answered would
        // otherwise re-plan at once).
        self.progress_since = f32::NAN;
        self.stuck = 0;
        // The re-plan this decision answered is done; one reported while it was out (a late
        // answer, a pose jump while the robot's planner thought) still stands.
        if self.replan == Some(p.trigger) {
            self.replan = None;
        }
        self.records.push(DecisionRecord {
            episode: self.episode.clone(),
            step: p.step,
            time_s: p.time_s,
            trigger: p.trigger,
            planner,
            privileged,
            prompt: p.prompt,
            answer: text,
            parse_error,
            action,
            landmark,
            aligned_landmark: aligned,
            flag: self.flag,
            fallback,
            latency_ms,
            intuition_yaw,
            intuition: None,
            waypoint: out.waypoint.map(|w| [w.x, w.y]),
            path_cells: out.path_cells,
            plan_error: out.error.map(|e| e.to_string()),
        });
        self.records.last().expect("just pushed")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::AgentConfig;
    use crate::map::CellClass;

    /// A free corridor along x from the robot at the origin, with a sofa 9.5 m ahead.
    fn corridor() -> Navigator {
        let mut cfg = AgentConfig::embedded();
        cfg.perception.object_min_frames = 1;
        let mut nav = Navigator::new(Agent::new(&cfg).unwrap());
        nav.reset("corridor", "Get me to a sofa quickly.", Pose2::default());
        let m = &mut nav.agent.map;
        let spec = m.spec;
        let sofa = m.labels.intern("sofa").unwrap();
        let id = m.new_object(sofa, 0).unwrap();
        // By cell index: stepping world coordinates in 0.05 m could skip a column to rounding.
        let (r, c) = spec.cell_of(0.0, 0.0).unwrap();
        for row in r - 10..=r + 10 {
            for col in c - 10..=c + 190 {
                if col == c + 190 {
                    m.set_class((row, col), CellClass::Obstacle);
                    m.assign_object((row, col), id, 0);
                } else {
                    m.set_class((row, col), CellClass::Navigable);
                }
            }
        }
        nav
    }

    /// After 3 m of driving, a plan approaching its final target (Flag) keeps going; any other plan
    /// is re-made.
    #[test]
    fn the_3m_replan_skips_an_approach_to_the_final_target() {
        for (flag, expect) in [(true, None), (false, Some(Trigger::Moved3m))] {
            let mut nav = corridor();
            let p = nav.request(Trigger::Start, 0, 0.0);
            let answer = format!(
                r#"{{"Reason": "", "Action": "Approach", "Landmark": "sofa", "Flag": {flag}}}"#
            );
            let rec = nav.complete(p, Ok(answer), 0.0, ("test".into(), false), None);
            assert_eq!(rec.aligned_landmark.as_deref(), Some("sofa"));
            assert!(rec.path_cells > 100, "{rec:?}");
            let moved = Pose2 {
                x: 3.1,
                y: 0.0,
                yaw: 0.0,
            };
            nav.agent.update_pose(moved, 1.0);
            assert_eq!(nav.trigger(), expect, "flag {flag}");
        }
    }

    /// Ten seconds within 0.3 m of one spot re-plan once per ten seconds; moving on resets.
    #[test]
    fn standing_ten_seconds_in_one_spot_re_plans() {
        let mut nav = corridor();
        let p = nav.request(Trigger::Start, 0, 0.0);
        let answer = r#"{"Reason": "", "Action": "Explore", "Landmark": "", "Flag": false}"#;
        nav.complete(p, Ok(answer.into()), 0.0, ("test".into(), false), None);
        let at = |nav: &mut Navigator, x: f32, t: f32| {
            nav.agent.update_pose(Pose2 { x, y: 0.0, yaw: t }, t as f64);
            nav.check_progress(t);
        };
        for k in 0..=99 {
            at(&mut nav, 0.002 * k as f32, k as f32 * 0.1);
        }
        assert_eq!(nav.replan, None, "9.9 s");
        at(&mut nav, 0.2, 10.0);
        assert_eq!(nav.trigger(), Some(Trigger::NoProgress));
        nav.replan = None;
        at(&mut nav, 0.25, 15.0);
        assert_eq!(nav.replan, None, "fires once per timeout");
        at(&mut nav, 0.6, 19.0);
        at(&mut nav, 0.6, 28.0);
        assert_eq!(nav.replan, None, "moved on at 19 s");
        at(&mut nav, 0.6, 29.0);
        assert_eq!(nav.replan, Some(Trigger::NoProgress));
        // The decision it leads to starts the clock again, however long the robot stood.
        let p = nav.request(Trigger::NoProgress, 0, 29.0);
        nav.complete(p, Ok(answer.into()), 0.0, ("test".into(), false), None);
        at(&mut nav, 0.6, 45.0);
        at(&mut nav, 0.6, 54.0);
        assert_eq!(nav.replan, None, "9 s since the decision");
    }

    /// A re-plan reported while a decision was out (the robot's late answer) survives that
    /// decision's completion; the decision that answers it clears it.
    #[test]
    fn a_replan_reported_while_a_decision_is_out_stands() {
        let mut nav = corridor();
        let answer = r#"{"Reason": "", "Action": "Explore", "Landmark": "", "Flag": false}"#;
        let p = nav.request(Trigger::Start, 0, 0.0);
        nav.report(Event::LateAnswer);
        nav.complete(p, Ok(answer.into()), 0.0, ("test".into(), false), None);
        assert_eq!(nav.trigger(), Some(Trigger::AfterLateAnswer));
        let p = nav.request(Trigger::AfterLateAnswer, 1, 1.0);
        nav.complete(p, Ok(answer.into()), 0.0, ("test".into(), false), None);
        assert_eq!(nav.replan(), None);
    }

    /// Flagged approach from 0.95 m before the sofa. With a table between (x 8.8–9.45 m) no cell the
    /// robot fits on is nearer: the fresh waypoint is at its feet and it has arrived, though the
    /// sofa is beyond [`REACH_M`]. Without the table the waypoint is ahead and it has not.
    #[test]
    fn a_flagged_approach_with_no_nearer_cell_has_arrived() {
        for (table, arrived) in [(true, true), (false, false)] {
            let mut nav = corridor();
            let m = &mut nav.agent.map;
            let (r, c) = m.spec.cell_of(0.0, 0.0).unwrap();
            if table {
                for row in r - 10..=r + 10 {
                    for col in c + 176..c + 190 {
                        m.set_class((row, col), CellClass::Obstacle);
                    }
                }
            }
            let [x, y] = m.spec.center(r, c + 171);
            nav.agent.update_pose(Pose2 { x, y, yaw: 0.0 }, 1.0);
            assert!(!nav.target_reached());
            let p = nav.request(Trigger::Start, 0, 0.0);
            let answer =
                r#"{"Reason": "", "Action": "Approach", "Landmark": "sofa", "Flag": true}"#;
            let rec = nav.complete(p, Ok(answer.into()), 0.0, ("test".into(), false), None);
            assert!(rec.plan_error.is_none(), "{rec:?}");
            let waypoint = rec.waypoint;
            assert_eq!(nav.target_reached(), arrived, "table {table}: {waypoint:?}");
        }
    }
}
