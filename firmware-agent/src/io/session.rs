//! One robot run over ROS 2 inputs, shared by MCAP replay and the ROS 2 node: ingested frames are
//! observed, poses update the agent, an instruction (from its topic or the command line) starts the
//! navigation; decisions are due by the navigator's triggers; control ticks produce `cmd_vel`.
//!
//! Who answers a decision and when is the caller's: replay answers in lock-step on the recorded
//! clock, the node on a worker thread with a deadline. Outputs carry the stream's clock, so a
//! replay's outputs are a pure function of its input file and the planner's answers.

use crate::config::AgentConfig;
use crate::geom::Pose2;
use crate::io::ros::decode::IngestError;
use crate::io::ros::msgs::{
    Header, MapMetaData, OccupancyGrid, Path, Point, Pose, PoseStamped, Quaternion, Time,
};
use crate::io::ros::sync::{Ingest, IngestStats, Ingested};
use crate::io::ros::topics::Input;
use crate::io::samples::Samples;
use crate::map::{Cell, WorldMap};
use crate::runtime::episode::RuntimeStats;
use crate::runtime::{
    Answered, Command, DecisionJob, Event, IntuitionUse, Motion, Navigator, PendingDecision,
    RgbView, Runtime, Tick,
};
use crate::values::ValueMaps;
use crate::{Agent, AgentError, PlanOutcome};
use std::time::Instant;

/// Something to publish.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    CmdVel {
        stamp: f64,
        v: f32,
        w: f32,
    },
    /// The decision record as JSON, without its wall-clock latency.
    Decision {
        stamp: f64,
        json: String,
    },
    ValueMap {
        stamp: f64,
        grid: OccupancyGrid,
    },
    Path {
        stamp: f64,
        path: Path,
    },
    /// The navigation state as JSON (see [`Session::status_change`]).
    Status {
        stamp: f64,
        json: String,
    },
}

/// Per-run figures (wall-clock timings are here, never in the outputs).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct SessionReport {
    pub ingest: IngestStats,
    pub frames_rejected_by_agent: u64,
    pub frames_observed: u64,
    /// Mapping counters (invalid depth, points used, objects) since the instruction.
    pub observe: crate::perception::ObserveStats,
    /// Wall-clock `Agent::observe` time per frame, milliseconds.
    pub observe_ms: Samples,
    pub decisions: u64,
    pub fallbacks: u64,
    pub ticks: u64,
    pub zero_ticks: u64,
    pub watchdog_trips: u64,
    pub pose_jumps: u64,
    pub stopped: bool,
    /// Bumps, stalls, look-arounds and empty intuition answers (the runtime's counters; current
    /// in [`Session::report`]).
    pub runtime: RuntimeStats,
    pub errors: Vec<String>,
}

/// One control tick's result: the command, or a decision to answer before the command.
#[derive(Debug)]
pub enum Ticked {
    Cmd(Output),
    /// Answer it ([`Session::complete`] in lock-step, or elsewhere and [`Session::adopt`]),
    /// and get this tick's command from [`Session::follow`].
    Decide(Box<DecisionJob>),
}

/// A plan made off the control thread on a snapshot of the map.
#[derive(Debug)]
pub struct Planned {
    pub outcome: PlanOutcome,
    pub path: Vec<Cell>,
    /// The fused value map of the plan, ready to publish.
    pub grid: OccupancyGrid,
}

pub struct Session {
    pub rt: Runtime,
    pub ingest: Ingest,
    map_frame: String,
    started: bool,
    instruction: Option<String>,
    frames: usize,
    /// The newest frame's RGB while the look-around keeps views, and whether no tick used it yet.
    rgb: Option<(usize, usize, Vec<u8>)>,
    fresh_rgb: bool,
    /// Navigations started (the first instruction and every one after).
    resets: u64,
    /// `(stopped, resets)` when the status was last published.
    status: Option<(bool, u64)>,
    pub report: SessionReport,
}

/// At most this many distinct ingest errors are kept in the report (all are logged).
const MAX_ERRORS: usize = 50;

impl Session {
    /// `instruction` from the command line; `None` waits for the instruction topic.
    pub fn new(cfg: &AgentConfig, instruction: Option<String>) -> Result<Self, AgentError> {
        Ok(Session {
            rt: Runtime::new(Navigator::new(Agent::new(cfg)?), Motion::Continuous),
            ingest: Ingest::new(cfg),
            map_frame: cfg.ros.odom_frame.clone(),
            started: false,
            instruction,
            frames: 0,
            rgb: None,
            fresh_rgb: false,
            resets: 0,
            status: None,
            report: SessionReport::default(),
        })
    }

    /// The run's report, with the runtime's counters as they are now.
    pub fn report(&mut self) -> &SessionReport {
        self.report.runtime.clone_from(&self.rt.stats);
        &self.report
    }

    /// The navigator (the map, the agent, the decision records).
    pub fn nav(&self) -> &Navigator {
        &self.rt.nav
    }

    pub fn nav_mut(&mut self) -> &mut Navigator {
        &mut self.rt.nav
    }

    /// The intuition source: a model on the answering side shown `shown` views.
    pub fn set_intuition(&mut self, use_: IntuitionUse, shown: usize) -> Result<(), String> {
        self.rt.set_intuition(use_, shown)
    }

    pub fn instruction(&self) -> Option<&str> {
        self.instruction.as_deref()
    }

    /// One serialized message from `topic`. A bad message is logged and counted, never fatal.
    pub fn input_serialized(&mut self, topic: &str, type_name: &str, data: &[u8]) {
        let r = self.ingest.push_serialized(topic, type_name, data);
        self.after_ingest(r);
    }

    /// One decoded message from `topic`.
    pub fn input(&mut self, topic: &str, input: Input) {
        let r = self.ingest.push(topic, input);
        self.after_ingest(r);
    }

    /// End of the stream: frames held for their semantics are used.
    pub fn finish_inputs(&mut self) {
        let items = self.ingest.flush();
        self.apply(items);
    }

    fn after_ingest(&mut self, r: Result<Vec<Ingested>, IngestError>) {
        match r {
            Ok(items) => self.apply(items),
            Err(e) => {
                // Each distinct problem is logged once at warn level (a bad topic repeats).
                let s = e.to_string();
                if self.report.errors.contains(&s) {
                    tracing::debug!("{s}");
                } else {
                    tracing::warn!("{s}");
                    if self.report.errors.len() < MAX_ERRORS {
                        self.report.errors.push(s);
                    }
                }
            }
        }
        self.report.ingest = self.ingest.stats;
    }

    fn start(&mut self, pose: Pose2, now: f64) {
        let text = self.instruction.clone().unwrap_or_default();
        self.rt.reset("robot", &text, pose, now);
        self.resets += 1;
        self.started = true;
    }

    fn apply(&mut self, items: Vec<Ingested>) {
        for item in items {
            match item {
                Ingested::Instruction(text) => {
                    tracing::info!("instruction: {text:?}");
                    self.instruction = Some(text.clone());
                    // A new navigation starts at the next pose, the map centred there (the robot
                    // may have been carried elsewhere: a simulator serving its next episode).
                    self.started = false;
                }
                Ingested::Pose { pose, stamp, jump } => {
                    if !self.started {
                        self.start(pose, stamp);
                    }
                    if jump {
                        self.report.pose_jumps += 1;
                        tracing::warn!(
                            "pose jump at t = {stamp:.3} s to ({:.2}, {:.2}, {:.2}): re-planning",
                            pose.x,
                            pose.y,
                            pose.yaw
                        );
                        self.rt.nav.report(Event::PoseJump);
                    }
                    self.rt.nav.agent.update_pose(pose, stamp);
                }
                Ingested::Frame(f) => {
                    if !self.started {
                        self.start(f.pose, f.stamp);
                    }
                    let t0 = Instant::now();
                    let r = f.with_view(|frame| self.rt.nav.agent.observe(frame));
                    self.report
                        .observe_ms
                        .push(t0.elapsed().as_secs_f64() * 1e3);
                    match r {
                        Ok(_) => {
                            self.frames += 1;
                            self.report.frames_observed += 1;
                            self.report.observe = *self.rt.nav.agent.totals();
                        }
                        Err(e) => {
                            self.report.frames_rejected_by_agent += 1;
                            tracing::warn!("frame at t = {:.3} s rejected: {e}", f.stamp);
                        }
                    }
                    if let (true, Some(rgb)) = (self.rt.wants_rgb(), &f.rgb) {
                        let buf = self.rgb.get_or_insert_with(|| (0, 0, Vec::new()));
                        buf.0 = f.width;
                        buf.1 = f.height;
                        buf.2.clear();
                        buf.2.extend_from_slice(rgb);
                        self.fresh_rgb = true;
                    }
                }
            }
        }
    }

    /// One control tick at `now` (stream clock). Before the instruction and the first frame, and
    /// between an instruction and the next pose, the robot holds still (the controller still
    /// runs: smoother, watchdog).
    pub fn tick(&mut self, now: f64) -> Ticked {
        self.report.ticks += 1;
        if !self.started || self.instruction.is_none() || self.frames == 0 {
            // Held still through the smoother (a navigation that just ended brakes).
            let out = self
                .rt
                .nav
                .agent
                .control_toward(now, crate::control::Twist::ZERO);
            return Ticked::Cmd(self.command(now, Command::Velocity(out.twist)));
        }
        let rgb = match (&self.rgb, self.fresh_rgb) {
            (Some((w, h, px)), true) => Some(RgbView {
                width: *w,
                height: *h,
                rgb: px,
            }),
            _ => None,
        };
        let t = self.rt.tick(now, self.frames, rgb);
        self.fresh_rgb = false;
        match t {
            Tick::Act(c) => Ticked::Cmd(self.command(now, c)),
            Tick::Decide(job) => Ticked::Decide(job),
        }
    }

    /// This tick's command after a decision fell due (answered in lock-step, or sent away).
    pub fn follow(&mut self, now: f64) -> Output {
        let c = self.rt.follow(now);
        self.command(now, c)
    }

    fn command(&mut self, now: f64, c: Command) -> Output {
        let (v, w) = match c {
            // Every velocity came from a controller tick this tick; a stopped robot runs none.
            Command::Velocity(t) => {
                if self.rt.nav.agent.controller.watchdog_tripped() {
                    self.report.watchdog_trips += 1;
                }
                (t.v, t.w)
            }
            Command::Stop => {
                if !self.report.stopped {
                    tracing::info!("target reached at t = {now:.3} s: stopping");
                }
                self.report.stopped = true;
                (0.0, 0.0)
            }
            Command::Discrete(m) => {
                tracing::warn!("a discrete command ({m:?}) on a robot that takes velocities");
                (0.0, 0.0)
            }
        };
        if self.report.stopped && !self.rt.stopped() {
            // A new instruction started another navigation.
            self.report.stopped = false;
        }
        if v == 0.0 && w == 0.0 {
            self.report.zero_ticks += 1;
        }
        Output::CmdVel { stamp: now, v, w }
    }

    /// Completes `job` in lock-step: plans on the agent; the decision, the fused value map and the
    /// path to publish.
    pub fn complete(&mut self, job: DecisionJob, a: Answered, stamp: f64) -> Vec<Output> {
        self.rt.complete(job, a);
        let grid = value_map(
            &self.rt.nav.agent.map,
            &self.rt.nav.agent.planning.values,
            stamp,
            &self.map_frame,
        );
        self.outputs(grid, stamp)
    }

    /// Completes `job` with a plan made on a snapshot of the map (the robot's planning thread).
    /// `a` is the answer as planned (its `interpreted` after the no-path fallback).
    pub fn adopt(
        &mut self,
        pending: PendingDecision,
        a: Answered,
        p: Planned,
        stamp: f64,
    ) -> Vec<Output> {
        self.rt.adopt(pending, a, p.outcome, &p.path);
        self.outputs(p.grid, stamp)
    }

    fn outputs(&mut self, grid: OccupancyGrid, stamp: f64) -> Vec<Output> {
        let rec = self.rt.nav.records.last().expect("a decision was recorded");
        self.report.decisions += 1;
        self.report.fallbacks += rec.fallback.is_some() as u64;
        let mut v = serde_json::to_value(rec).expect("decision records serialise");
        if let Some(o) = v.as_object_mut() {
            o.remove("latency_ms");
        }
        // Published now, so only the newest is kept (the runtime reads it); a node that runs
        // for hours would otherwise hold every prompt it ever sent.
        let n = self.rt.nav.records.len();
        self.rt.nav.records.drain(..n - 1);
        vec![
            Output::Decision {
                stamp,
                json: v.to_string(),
            },
            Output::ValueMap { stamp, grid },
            Output::Path {
                stamp,
                path: path(&self.rt.nav.agent, stamp, &self.map_frame),
            },
        ]
    }

    /// The navigation state, when it changed since the last call or a navigation started:
    /// `{"state": "navigating" | "stopped", "instruction": ...}` (a simulator serving episodes over
    /// DDS ends an episode on `stopped`).
    pub fn status_change(&mut self, stamp: f64) -> Option<Output> {
        let now = (self.report.stopped, self.resets);
        if self.resets == 0 || self.status == Some(now) {
            return None;
        }
        self.status = Some(now);
        let json = serde_json::json!({
            "state": if now.0 { "stopped" } else { "navigating" },
            "instruction": self.instruction.as_deref().unwrap_or(""),
        });
        Some(Output::Status {
            stamp,
            json: json.to_string(),
        })
    }
}

/// The fused value map over the explored window as an occupancy grid: 0..=100 = value, -1 =
/// unseen. Row 0 is the window's south edge, as `nav_msgs/OccupancyGrid` has it.
pub fn value_map(map: &WorldMap, values: &ValueMaps, stamp: f64, frame_id: &str) -> OccupancyGrid {
    let spec = map.spec;
    let w = map.bounds();
    let (rows, cols) = (w.rows(), w.cols());
    let mut data = Vec::with_capacity(rows * cols);
    for r in (w.r0..w.r1).rev() {
        for c in w.c0..w.c1 {
            let i = spec.index(r, c);
            let v = if map.is_seen(i) {
                (values.fused[i].clamp(0.0, 1.0) * 100.0).round() as i8
            } else {
                -1
            };
            data.push(v as u8);
        }
    }
    let (x0, y0) = if rows > 0 && cols > 0 {
        let [cx, cy] = spec.center(w.r1 - 1, w.c0);
        (cx - spec.resolution / 2.0, cy - spec.resolution / 2.0)
    } else {
        (spec.origin[0], spec.origin[1])
    };
    OccupancyGrid {
        header: Header::new(stamp, frame_id),
        info: MapMetaData {
            map_load_time: Time::from_secs(stamp),
            resolution: spec.resolution,
            width: cols as u32,
            height: rows as u32,
            origin: Pose {
                position: Point {
                    x: x0 as f64,
                    y: y0 as f64,
                    z: 0.0,
                },
                orientation: Quaternion::default(),
            },
        },
        data,
    }
}

/// The A* path as `nav_msgs/Path`, each pose heading along the path.
pub fn path(agent: &Agent, stamp: f64, frame_id: &str) -> Path {
    let spec = agent.map.spec;
    let pts: Vec<[f32; 2]> = agent
        .path()
        .iter()
        .map(|&(r, c)| spec.center(r, c))
        .collect();
    let poses = pts
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let q = pts.get(k + 1).or(k.checked_sub(1).and_then(|j| pts.get(j)));
            let yaw = match q {
                Some(q) if k + 1 < pts.len() => (q[1] - p[1]).atan2(q[0] - p[0]),
                Some(q) => (p[1] - q[1]).atan2(p[0] - q[0]),
                None => 0.0,
            };
            PoseStamped {
                header: Header::new(stamp, frame_id),
                pose: Pose {
                    position: Point {
                        x: p[0] as f64,
                        y: p[1] as f64,
                        z: 0.0,
                    },
                    orientation: Quaternion::from_yaw(yaw as f64),
                },
            }
        })
        .collect();
    Path {
        header: Header::new(stamp, frame_id),
        poses,
    }
}
