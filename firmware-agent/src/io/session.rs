//! One robot run over ROS 2 inputs, shared by MCAP replay and the ROS 2 node: ingested frames are
//! observed, poses update the agent, an instruction (from its topic or the command line) starts the
//! navigation; decisions are due by the navigator's triggers; control ticks produce `cmd_vel`.
//!
//! Who answers a decision and when is the caller's: replay answers in lock-step on the recorded
//! clock, the node on a worker thread with a deadline. Outputs carry the stream's clock, so a
//! replay's outputs are a pure function of its input file and the planner's answers.

use crate::config::AgentConfig;
use crate::io::ingest::{Ingest, IngestError, IngestStats, Ingested, Input};
use crate::io::msgs::{
    Header, MapMetaData, OccupancyGrid, Path, Point, Pose, PoseStamped, Quaternion, Time,
};
use crate::navigator::{Navigator, PendingDecision};
use crate::values::Pose2;
use crate::{Agent, AgentError};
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
    pub observe_ms: Vec<f64>,
    pub decisions: u64,
    pub fallbacks: u64,
    pub ticks: u64,
    pub zero_ticks: u64,
    pub watchdog_trips: u64,
    pub pose_jumps: u64,
    pub stopped: bool,
    pub errors: Vec<String>,
}

impl SessionReport {
    /// (median, p99, max) of the per-frame observe time, ms.
    pub fn observe_quantiles(&self) -> (f64, f64, f64) {
        let mut v = self.observe_ms.clone();
        v.sort_by(f64::total_cmp);
        let q = |p: f64| {
            if v.is_empty() {
                0.0
            } else {
                v[((v.len() - 1) as f64 * p).round() as usize]
            }
        };
        (q(0.5), q(0.99), v.last().copied().unwrap_or(0.0))
    }
}

pub struct Session {
    pub nav: Navigator,
    pub ingest: Ingest,
    map_frame: String,
    started: bool,
    instruction: Option<String>,
    frames: usize,
    awaiting: bool,
    last_cmd: crate::control::Twist,
    pub report: SessionReport,
}

/// At most this many distinct ingest errors are kept in the report (all are logged).
const MAX_ERRORS: usize = 50;

impl Session {
    /// `instruction` from the command line; `None` waits for the instruction topic.
    pub fn new(cfg: &AgentConfig, instruction: Option<String>) -> Result<Self, AgentError> {
        Ok(Session {
            nav: Navigator::new(Agent::new(cfg)?),
            ingest: Ingest::new(cfg),
            map_frame: cfg.ros.odom_frame.clone(),
            started: false,
            instruction,
            frames: 0,
            awaiting: false,
            last_cmd: crate::control::Twist::default(),
            report: SessionReport::default(),
        })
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

    fn start(&mut self, pose: Pose2) {
        let text = self.instruction.clone().unwrap_or_default();
        self.nav.reset("robot", &text, pose);
        self.started = true;
    }

    fn apply(&mut self, items: Vec<Ingested>) {
        for item in items {
            match item {
                Ingested::Instruction(text) => {
                    tracing::info!("instruction: {text:?}");
                    self.instruction = Some(text.clone());
                    if self.started {
                        let pose = self.nav.agent.pose();
                        self.nav.reset("robot", &text, pose);
                        self.report.stopped = false;
                    }
                }
                Ingested::Pose { pose, stamp, jump } => {
                    if !self.started {
                        self.start(pose);
                    }
                    if jump {
                        self.report.pose_jumps += 1;
                        tracing::warn!(
                            "pose jump at t = {stamp:.3} s to ({:.2}, {:.2}, {:.2}): re-planning",
                            pose.x,
                            pose.y,
                            pose.yaw
                        );
                        self.nav.replan = Some("pose_jump");
                    }
                    self.nav.agent.update_pose(pose, stamp);
                }
                Ingested::Frame(f) => {
                    if !self.started {
                        self.start(f.pose);
                    }
                    let t0 = Instant::now();
                    let r = f.with_view(|frame| self.nav.agent.observe(frame));
                    self.report
                        .observe_ms
                        .push(t0.elapsed().as_secs_f64() * 1e3);
                    match r {
                        Ok(_) => {
                            self.frames += 1;
                            self.report.frames_observed += 1;
                            self.report.observe = *self.nav.agent.totals();
                        }
                        Err(e) => {
                            self.report.frames_rejected_by_agent += 1;
                            tracing::warn!("frame at t = {:.3} s rejected: {e}", f.stamp);
                        }
                    }
                }
            }
        }
    }

    /// A decision due now (instruction known, a frame observed, none pending, a trigger fired).
    /// The caller answers it and calls [`Session::complete`].
    pub fn due(&mut self, now: f64) -> Option<PendingDecision> {
        if self.awaiting || self.report.stopped || self.frames == 0 {
            return None;
        }
        self.instruction.as_ref()?;
        let trigger = self.nav.trigger()?;
        self.awaiting = true;
        Some(self.nav.request(trigger, self.frames, now as f32))
    }

    /// Applies an answer; returns the decision, the fused value map and the path to publish.
    pub fn complete(
        &mut self,
        p: PendingDecision,
        answer: Result<String, String>,
        latency_ms: f64,
        who: (String, bool),
        stamp: f64,
    ) -> Vec<Output> {
        self.awaiting = false;
        let rec = self.nav.complete(p, answer, latency_ms, who, None);
        self.report.decisions += 1;
        self.report.fallbacks += rec.fallback.is_some() as u64;
        let mut v = serde_json::to_value(rec).expect("decision records serialise");
        if let Some(o) = v.as_object_mut() {
            o.remove("latency_ms");
        }
        vec![
            Output::Decision {
                stamp,
                json: v.to_string(),
            },
            Output::ValueMap {
                stamp,
                grid: value_map(&self.nav.agent, stamp, &self.map_frame),
            },
            Output::Path {
                stamp,
                path: path(&self.nav.agent, stamp, &self.map_frame),
            },
        ]
    }

    /// One control tick at `now` (stream clock). Once the flagged target is reached the robot
    /// brakes within its acceleration limits and then holds still.
    pub fn tick(&mut self, now: f64) -> Output {
        self.report.ticks += 1;
        if self.started {
            self.nav.check_progress(now as f32);
        }
        let out = self.nav.agent.control(now);
        if out.watchdog.is_some() {
            self.report.watchdog_trips += 1;
        }
        let cmd = if self.report.stopped || (self.started && self.nav.done()) {
            if !self.report.stopped {
                tracing::info!("target reached at t = {now:.3} s: stopping");
            }
            self.report.stopped = true;
            self.nav.agent.controller.limits().decelerate(self.last_cmd)
        } else {
            out.twist
        };
        self.last_cmd = cmd;
        if cmd.v == 0.0 && cmd.w == 0.0 {
            self.report.zero_ticks += 1;
        }
        Output::CmdVel {
            stamp: now,
            v: cmd.v,
            w: cmd.w,
        }
    }
}

/// The fused value map over the explored window as an occupancy grid: 0..=100 = value, -1 =
/// unseen. Row 0 is the window's south edge, as `nav_msgs/OccupancyGrid` has it.
pub fn value_map(agent: &Agent, stamp: f64, frame_id: &str) -> OccupancyGrid {
    let spec = agent.map.spec;
    let w = agent.map.bounds();
    let (rows, cols) = (w.rows(), w.cols());
    let mut data = Vec::with_capacity(rows * cols);
    for r in (w.r0..w.r1).rev() {
        for c in w.c0..w.c1 {
            let i = spec.index(r, c);
            let v = if agent.map.is_seen(i) {
                (agent.values.fused[i].clamp(0.0, 1.0) * 100.0).round() as i8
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
