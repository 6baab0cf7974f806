//! The one runtime around the [`Navigator`], driven identically by the simulator adapter, by
//! recorded-stream replay and by the ROS 2 node: per control tick it detects bumps and stalls,
//! runs the look-around (and keeps its views for the intuition model), runs the progress clock,
//! evaluates the re-plan triggers, hands out a [`DecisionJob`] when one falls due, and produces the
//! command.
//!
//! ```text
//! caller per tick:  observe frame / update pose  →  Runtime::tick(now, step, rgb)
//!   Tick::Act(cmd)       → send cmd
//!   Tick::Decide(job)    → lock-step: Answerer::answer(job), Runtime::complete; then follow(now)
//!                          robot: job to the decision thread; follow(now) now, adopt(...) later
//! ```
//!
//! The discrete robot (simulator only) turns in 30° steps and tracks the path rotate-then-forward
//! (turn while the heading error to a point 0.5 m ahead exceeds 15°, else step forward); a forward
//! step that moves less than 5 cm is a bump. The continuous robot (simulator and TurtleBot 4) runs
//! `Agent::control` (tracker → clarabel QP → safety → watchdog); a commanded forward speed that does
//! not move it for 0.5 s is a stall, and a bump too when the smoother's own command was moving; once
//! the target is reached it brakes within the smoother's limits and then stops.

use super::decision::{plan_interpreted, Answered, DecisionJob};
use super::look::{LookAround, LookEnd, LookRecord, LOOK_TURN_RPS};
use super::navigator::{DecisionRecord, Event, Navigator, PendingDecision, Trigger};
use crate::control::Twist;
use crate::geom::Pose2;
use crate::intuition::{View, ViewSet};
use crate::map::Cell;
use crate::PlanOutcome;

/// How the robot moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// Habitat's discrete actions (forward 0.25 m, turn 30°): the simulator's discrete robot.
    Discrete,
    /// Velocity commands at the control rate.
    Continuous,
}

/// One discrete action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DiscreteMove {
    Forward,
    Left,
    Right,
}

/// What the robot does this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    Velocity(Twist),
    Discrete(DiscreteMove),
    /// The episode's target is reached: stop (the robot publishes zero from now on).
    Stop,
}

/// The outcome of [`Runtime::tick`].
#[derive(Debug)]
pub enum Tick {
    Act(Command),
    /// A decision is due: answer it (now or on another thread), then [`Runtime::follow`].
    Decide(Box<DecisionJob>),
}

/// Where the intuition map's direction comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IntuitionUse {
    None,
    /// The caller sets [`DecisionJob::fixed_yaw`] (the simulator's privileged oracle).
    Fixed,
    /// A multimodal model picks one of the look-around's views; a decision away from the last
    /// look-around first turns in place again.
    Model,
}

/// One RGB frame, borrowed.
#[derive(Debug, Clone, Copy)]
pub struct RgbView<'a> {
    pub width: usize,
    pub height: usize,
    pub rgb: &'a [u8],
}

/// The runtime's counters (reports, tests).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct RuntimeStats {
    pub bumps: u64,
    pub stalls: u64,
    pub looks: Vec<LookRecord>,
    /// Decisions whose intuition query gave no direction (the map stayed empty for them).
    pub intuition_empty: u64,
}

pub struct Runtime {
    pub nav: Navigator,
    motion: Motion,
    intuition: IntuitionUse,
    look: LookAround,
    views: Option<ViewSet>,
    /// A decision waiting for the look-around it needs.
    pending: Option<Trigger>,
    /// A job is out and not yet completed.
    awaiting: bool,
    /// The caller cannot take a decision now (the robot's answer thread is still busy).
    hold: bool,
    stopped: bool,
    last_pos: [f32; 2],
    last_was_forward: bool,
    stalled_ticks: usize,
    last_ref_v: f32,
    /// The command published last (the brake ramps down from it).
    published: Twist,
    pub stats: RuntimeStats,
}

impl Runtime {
    pub fn new(nav: Navigator, motion: Motion) -> Self {
        Runtime {
            nav,
            motion,
            intuition: IntuitionUse::None,
            look: LookAround::default(),
            views: None,
            pending: None,
            awaiting: false,
            hold: false,
            stopped: false,
            last_pos: [0.0; 2],
            last_was_forward: false,
            stalled_ticks: 0,
            last_ref_v: 0.0,
            published: Twist::ZERO,
            stats: RuntimeStats::default(),
        }
    }

    /// The intuition source; `shown` views (4, 6 or 12) go to a model.
    pub fn set_intuition(&mut self, use_: IntuitionUse, shown: usize) -> Result<(), String> {
        self.views = match use_ {
            IntuitionUse::Model => Some(ViewSet::new(shown)?),
            _ => None,
        };
        self.intuition = use_;
        Ok(())
    }

    /// How the robot moves (the simulator's robot mode is known at the first step).
    pub fn set_motion(&mut self, m: Motion) {
        self.motion = m;
    }

    pub fn intuition(&self) -> IntuitionUse {
        self.intuition
    }

    /// Whether the look-around keeps pictures (the caller need not copy RGB otherwise).
    pub fn wants_rgb(&self) -> bool {
        self.views.is_some() && self.look.active()
    }

    /// While held, no decision falls due (the triggers wait).
    pub fn hold_decisions(&mut self, hold: bool) {
        self.hold = hold;
    }

    pub fn stopped(&self) -> bool {
        self.stopped
    }

    /// A new episode (or instruction) from `start` at `now`: the map is cleared and a look-around
    /// begins.
    pub fn reset(&mut self, episode: &str, instruction: &str, start: Pose2, now: f64) {
        if self.look.active() {
            self.end_look(now, LookEnd::Interrupted);
        }
        self.nav.reset(episode, instruction, start);
        self.pending = None;
        self.awaiting = false;
        self.stopped = false;
        if let Some(v) = self.views.as_mut() {
            v.clear();
        }
        self.last_pos = [start.x, start.y];
        self.last_was_forward = false;
        self.stalled_ticks = 0;
        self.last_ref_v = 0.0;
        self.published = Twist::ZERO;
        self.look.start(start.yaw, now);
    }

    /// The robot's state for this tick (the caller has observed the frame or updated the pose):
    /// a command, or a decision to answer first. `rgb`: a frame taken this tick, if any (kept
    /// for the intuition model while looking around). `step`: the caller's step or frame count
    /// (records).
    pub fn tick(&mut self, now: f64, step: usize, rgb: Option<RgbView>) -> Tick {
        match self.motion {
            Motion::Discrete => self.tick_discrete(now, step, rgb),
            Motion::Continuous => self.tick_continuous(now, step, rgb),
        }
    }

    fn tick_discrete(&mut self, now: f64, step: usize, rgb: Option<RgbView>) -> Tick {
        let p = self.nav.agent.pose();
        if self.last_was_forward && (p.x - self.last_pos[0]).hypot(p.y - self.last_pos[1]) < 0.05 {
            self.stats.bumps += 1;
            self.nav.report(Event::Bump(p));
        }
        self.last_pos = [p.x, p.y];
        if self.look.active() {
            return Tick::Act(self.look_step(now, rgb));
        }
        if self.nav.done() {
            return Tick::Act(Command::Stop);
        }
        // The discrete robot has no progress clock: its steps are not seconds (the records of the
        // discrete benchmark stay as they were).
        if let Some((t, looked)) = self.due() {
            if !looked && self.needs_views(p) {
                self.look_before(t, p.yaw, now);
                return Tick::Act(self.look_step(now, rgb));
            }
            return self.job(t, step, now);
        }
        Tick::Act(self.follow(now))
    }

    fn tick_continuous(&mut self, now: f64, step: usize, rgb: Option<RgbView>) -> Tick {
        let p = self.nav.agent.pose();
        let limits = *self.nav.agent.controller.limits();
        let last = self.nav.agent.controller.last_command();
        let moved = (p.x - self.last_pos[0]).hypot(p.y - self.last_pos[1]);
        self.last_pos = [p.x, p.y];
        // Stalled: the tracker wants to move but the robot does not (blocked, or held by the safety
        // layer at an obstacle the plan grazes). Either way the plan needs to change.
        if self.last_ref_v.abs() > 0.05 && moved < 0.002 {
            self.stalled_ticks += 1;
            if self.stalled_ticks as f32 * limits.dt >= 0.5 {
                // Commanded to move and did not: a real bump, ahead or (backing up) behind. Held by
                // the safety layer: only the plan has to change.
                if last.v.abs() > 0.05 {
                    let mut b = p;
                    if last.v < 0.0 {
                        b.yaw += std::f32::consts::PI;
                    }
                    self.stats.bumps += 1;
                    self.nav.report(Event::Bump(b));
                }
                self.stats.stalls += 1;
                self.nav.report(Event::Stalled);
                self.stalled_ticks = 0;
            }
        } else {
            self.stalled_ticks = 0;
        }
        if self.look.active() {
            return Tick::Act(self.look_continuous(now, rgb));
        }
        self.nav.check_progress(now as f32);
        if self.stopped || (self.nav.done() && self.published.v.abs() < 0.05) {
            return Tick::Act(self.stop());
        }
        if !self.awaiting && !self.hold {
            if let Some((t, looked)) = self.due() {
                if !looked && self.needs_views(p) {
                    self.look_before(t, p.yaw, now);
                    return Tick::Act(self.look_continuous(now, rgb));
                }
                return self.job(t, step, now);
            }
        }
        Tick::Act(self.follow(now))
    }

    fn stop(&mut self) -> Command {
        self.stopped = true;
        self.published = Twist::ZERO;
        Command::Stop
    }

    /// The command after this tick's decision (or while one is out): follow the path.
    pub fn follow(&mut self, now: f64) -> Command {
        match self.motion {
            Motion::Discrete => {
                if self.nav.done() {
                    return Command::Stop;
                }
                let a = self.follow_discrete();
                self.last_was_forward = a == DiscreteMove::Forward;
                Command::Discrete(a)
            }
            Motion::Continuous => {
                if self.stopped {
                    return Command::Stop;
                }
                let out = self.nav.agent.control(now);
                let p = self.nav.agent.pose();
                tracing::debug!(
                    "{} t {now:.2} pose ({:.2},{:.2},{:.2}) ref {:?} cmd {:?} safety {:?} watchdog {:?} goal {} recovering {} path {}",
                    self.nav.episode,
                    p.x,
                    p.y,
                    p.yaw,
                    out.reference,
                    out.twist,
                    out.safety,
                    out.watchdog,
                    out.goal_reached,
                    out.recovering,
                    self.nav.agent.path().len()
                );
                self.last_ref_v = out.reference.v;
                if self.nav.done() {
                    // Brake through the smoother's limits from what was sent, then stop.
                    let limits = *self.nav.agent.controller.limits();
                    let d = limits.decelerate(self.published);
                    if d.v.abs() < 1e-3 && d.w.abs() < 1e-3 {
                        return self.stop();
                    }
                    self.published = d;
                    return Command::Velocity(d);
                }
                self.published = out.twist;
                Command::Velocity(out.twist)
            }
        }
    }

    /// Completes `job` in lock-step: plans the answer on the agent and records the decision.
    pub fn complete(&mut self, job: DecisionJob, mut a: Answered) -> &DecisionRecord {
        let agent = &mut self.nav.agent;
        let out = plan_interpreted(&mut a.interpreted, a.intuition_yaw, |d| agent.apply(d));
        self.record(job.pending, a, out)
    }

    /// Completes the decision `pending` with a plan made elsewhere on a snapshot of the map: `a`
    /// as planned (after its fallbacks), the outcome and the path's cells.
    pub fn adopt(
        &mut self,
        pending: PendingDecision,
        a: Answered,
        out: PlanOutcome,
        path: &[Cell],
    ) -> &DecisionRecord {
        self.nav.agent.adopt(out, path);
        self.record(pending, a, out)
    }

    fn record(
        &mut self,
        mut pending: PendingDecision,
        a: Answered,
        out: PlanOutcome,
    ) -> &DecisionRecord {
        self.awaiting = false;
        if let Some(p) = a.prompt {
            pending.prompt = p;
        }
        if a.intuition.as_ref().is_some_and(|o| o.yaw.is_none()) {
            self.stats.intuition_empty += 1;
        }
        let yaw = a.intuition_yaw;
        self.nav
            .finish(pending, a.interpreted, out, a.latency_ms, a.who, yaw);
        let rec = self.nav.records.last_mut().expect("finish records");
        rec.intuition = a.intuition;
        rec
    }

    /// The decision fell due: the job, with the intuition query when a model is configured.
    fn job(&mut self, t: Trigger, step: usize, now: f64) -> Tick {
        let pending = self.nav.request(t, step, now as f32);
        let agent = &self.nav.agent;
        let pose = agent.pose();
        let intuition = match (&self.views, self.intuition) {
            (Some(v), IntuitionUse::Model) => {
                let cam = &agent.config().camera;
                let (hfov, range) = (cam.hfov(), cam.depth_max_m);
                let map = &agent.map;
                Some(v.job(
                    &self.nav.templates.intuition,
                    self.nav.instruction(),
                    |yaw| {
                        crate::values::intuition::any_navigable(
                            map,
                            pose,
                            crate::values::IntuitionCone { yaw, hfov, range },
                        )
                    },
                ))
            }
            _ => None,
        };
        self.awaiting = true;
        Tick::Decide(Box::new(DecisionJob {
            pending,
            reuse: self.nav.reused_answer().map(str::to_string),
            intuition,
            fixed_yaw: None,
        }))
    }

    /// The decision due now, and whether a look-around was just made for it (a look-around that
    /// was cut short is not repeated: the decision goes ahead with the views it has).
    fn due(&mut self) -> Option<(Trigger, bool)> {
        match self.pending.take() {
            Some(t) => Some((t, true)),
            None => self.nav.trigger().map(|t| (t, false)),
        }
    }

    /// Whether the model would be asked for views it does not have from here.
    fn needs_views(&self, p: Pose2) -> bool {
        self.intuition == IntuitionUse::Model
            && self.views.as_ref().is_some_and(|v| !v.fresh_at([p.x, p.y]))
    }

    /// Defers decision `t` until a fresh look-around from here has captured the views.
    fn look_before(&mut self, t: Trigger, yaw: f32, now: f64) {
        self.pending = Some(t);
        if let Some(v) = self.views.as_mut() {
            v.clear();
        }
        self.look.start(yaw, now);
    }

    fn keep_view(&mut self, k: usize, rgb: Option<RgbView>) {
        let p = self.nav.agent.pose();
        if let (Some(v), Some(f)) = (self.views.as_mut(), rgb) {
            if f.rgb.len() == f.width * f.height * 3 {
                let view = View {
                    yaw: p.yaw,
                    width: f.width,
                    height: f.height,
                    rgb: f.rgb.to_vec(),
                };
                v.capture(k, [p.x, p.y], view);
            }
        }
    }

    fn end_look(&mut self, now: f64, end: LookEnd) {
        self.look.stop();
        let views = self.views.as_ref().map_or(0, ViewSet::count);
        if end != LookEnd::Complete {
            tracing::warn!(
                "{}: look-around {end:?} after {:.1} s, {:.0}° turned, {views} views",
                self.nav.episode,
                now - self.look.started_s(),
                self.look.turned().to_degrees()
            );
        }
        self.stats.looks.push(LookRecord {
            start_s: self.look.started_s(),
            end_s: now,
            turned_rad: self.look.turned(),
            views,
            end,
        });
    }

    /// One step of the discrete robot's look-around (one 30° turn per view).
    fn look_step(&mut self, now: f64, rgb: Option<RgbView>) -> Command {
        let k = self.look.discrete_step();
        self.keep_view(k, rgb);
        if !self.look.active() {
            self.end_look(now, LookEnd::Complete);
        }
        self.last_was_forward = false;
        Command::Discrete(DiscreteMove::Left)
    }

    /// The continuous look-around: brake to a stop, then one full turn in place at
    /// [`LOOK_TURN_RPS`] through the smoother and the safety layer.
    fn look_continuous(&mut self, now: f64, rgb: Option<RgbView>) -> Command {
        let p = self.nav.agent.pose();
        let braking = self.nav.agent.controller.last_command().v.abs() > 1e-3;
        self.look.turn_to(p.yaw, braking, now);
        if !braking && rgb.is_some() {
            for k in self.look.views_due() {
                self.keep_view(k, rgb);
            }
        }
        if self.look.held(now) {
            self.end_look(now, LookEnd::Held);
        } else if self.look.timed_out(now) {
            self.end_look(now, LookEnd::TimedOut);
        } else if !self.look.active() {
            self.end_look(now, LookEnd::Complete);
        }
        let w = if braking { 0.0 } else { LOOK_TURN_RPS };
        let out = self.nav.agent.control_toward(now, Twist { v: 0.0, w });
        self.last_ref_v = 0.0;
        self.published = out.twist;
        Command::Velocity(out.twist)
    }

    /// Rotate-then-forward toward the point 0.5 m down the path from its point nearest the robot.
    fn follow_discrete(&self) -> DiscreteMove {
        let agent = &self.nav.agent;
        let spec = agent.map.spec;
        let p = agent.pose();
        let pts = agent.path();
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
            return DiscreteMove::Left;
        };
        let err = crate::geom::wrap_angle((ty - p.y).atan2(tx - p.x) - p.yaw);
        let half = 15f32.to_radians() + 1e-3;
        if err > half {
            DiscreteMove::Left
        } else if err < -half {
            DiscreteMove::Right
        } else {
            DiscreteMove::Forward
        }
    }
}
