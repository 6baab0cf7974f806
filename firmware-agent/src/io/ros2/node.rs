//! The ROS 2 node (`instructnav run`): ros2-client over RustDDS, no ROS installation.
//!
//! Runtime: three threads. The loop thread owns the [`Session`] (ingest, mapping, the runtime's
//! look-around and triggers, control): it drains the subscriptions and ticks control on an
//! absolute 20 Hz schedule, and never waits for a decision. The answer thread owns the
//! [`Answerer`] (the DCoN planner, then the intuition model given the DCoN step, and the landmark
//! alignment). The planning thread owns a second [`PlanningCore`] and plans each answer (value maps,
//! waypoint, A*) on a snapshot of the map copied when the answer arrived; the loop then adopts the
//! path, so the 10–30 ms of a decision's value maps never delay a control tick. A decision not
//! answered within `ros.decision_deadline_s` is planned as a planner failure (Explore; the
//! fallback is logged and published); its late answer is discarded and, the answer thread being
//! free again, a fresh decision is taken at once (trigger `after_late_answer`). Until the first `CameraInfo`
//! arrives (at most [`CAMERA_INFO_WAIT_S`]; then the robot file's camera) the node holds the robot
//! still with zero commands. Sensor topics are best-effort; commands and decisions reliable; the
//! instruction and label names reliable and transient-local (latched), so late joiners get them.
//!
//! Clock: the system clock (ROS time without `use_sim_time`); sensor stamps must be on it.

use super::qos::{command_qos, latched_qos, sensor_qos};
use crate::agent::PlanningCore;
use crate::config::AgentConfig;
use crate::io::mcap::bag::{BagError, BagWriter};
use crate::io::mcap::outputs::write_output;
use crate::io::ros::decode::apply_camera_info;
use crate::io::ros::msgs::*;
use crate::io::ros::topics::{Input, InputKind, TopicMap};
use crate::io::samples::Samples;
use crate::io::session::{value_map, Output, Planned, Session, SessionReport, Ticked};
use crate::map::WorldMap;
use crate::runtime::decision::{interpret, plan_interpreted};
use crate::runtime::{Answered, Answerer, DecisionJob, Event, IntuitionUse, PendingDecision};
use ros2_client::{
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile,
    Subscription,
};
use std::future::Future;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How long the node waits for `CameraInfo` before using the robot file's camera.
pub const CAMERA_INFO_WAIT_S: f64 = 5.0;

#[derive(Debug, thiserror::Error)]
pub enum RosError {
    #[error("ROS 2: cannot create {what}: {detail}")]
    Create { what: String, detail: String },
    #[error(transparent)]
    Agent(#[from] crate::AgentError),
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error("planner: {0}")]
    Planner(String),
    #[error(transparent)]
    Security(#[from] crate::io::ros::security::SecurityError),
}

fn create_err(what: impl Into<String>) -> impl FnOnce(String) -> RosError {
    let what = what.into();
    move |detail| RosError::Create { what, detail }
}

/// Builds the answerer (planner, intuition model, embedder) on the answer thread (planners need
/// not be `Send`).
pub type AnswererFactory = Box<dyn FnOnce() -> Result<Answerer, String> + Send>;

pub struct NodeOptions2 {
    pub instruction: Option<String>,
    /// Record inputs and outputs to this MCAP.
    pub record: Option<PathBuf>,
    /// Set to stop the node (Ctrl-C handler, tests).
    pub stop: Arc<AtomicBool>,
    /// Views shown to the intuition model, when the answerer has one (the look-around keeps them).
    pub intuition_views: Option<usize>,
    /// Fault injection: the planning thread sleeps this long before each plan (a slow decision).
    pub plan_delay: Duration,
}

impl NodeOptions2 {
    pub fn new(instruction: Option<String>, stop: Arc<AtomicBool>) -> Self {
        NodeOptions2 {
            instruction,
            record: None,
            stop,
            intuition_views: None,
            plan_delay: Duration::ZERO,
        }
    }
}

/// Seconds on the system clock.
pub fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// The DDS context for the robot file: domain (`ROS_DOMAIN_ID` first), loopback-only if asked,
/// secured with the enclave of `[ros.security]` / `ROS_SECURITY_*` when enabled (see
/// [`crate::io::ros::security`]).
pub fn context(cfg: &AgentConfig) -> Result<Context, RosError> {
    let domain = cfg.ros.effective_domain_id();
    let mut b = ros2_client::dds::rustdds::DomainParticipantBuilder::new(domain);
    if cfg.ros.only_loopback {
        b = b.with_only_networks([std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST)]);
    }
    let enclave = cfg.ros.security.resolve()?;
    let what = match &enclave {
        Some(e) => format!("DDS participant (domain {domain}, enclave {})", e.name),
        None => format!("DDS participant (domain {domain})"),
    };
    if let Some(e) = enclave {
        b = secured(b, e)?;
    }
    let dp = b
        .build()
        .map_err(|e| e.to_string())
        .map_err(create_err(what))?;
    Context::from_domain_participant(dp)
        .map_err(|e| e.to_string())
        .map_err(create_err("ROS 2 context"))
}

/// `b` with RustDDS's builtin security plugins on the enclave's files (SROS2's names; its key is
/// not password-protected, as SROS2 writes it).
#[cfg(feature = "security")]
fn secured(
    b: ros2_client::dds::rustdds::DomainParticipantBuilder,
    e: crate::io::ros::security::Enclave,
) -> Result<ros2_client::dds::rustdds::DomainParticipantBuilder, RosError> {
    use ros2_client::dds::rustdds::DomainParticipantSecurityConfigFiles as Files;
    tracing::info!("DDS Security on: enclave {} ({})", e.name, e.dir.display());
    let governance = e.dir.join("governance.p7s");
    if let Some(why) = std::fs::read(&governance)
        .ok()
        .and_then(|g| crate::io::ros::security::governance_problem(&g))
    {
        tracing::warn!("{}: {why}", governance.display());
    }
    Ok(b.builtin_security(Files::with_ros_default_names(&e.dir, String::new())))
}

#[cfg(not(feature = "security"))]
fn secured(
    _b: ros2_client::dds::rustdds::DomainParticipantBuilder,
    e: crate::io::ros::security::Enclave,
) -> Result<ros2_client::dds::rustdds::DomainParticipantBuilder, RosError> {
    Err(crate::io::ros::security::SecurityError::NotBuilt { enclave: e.name }.into())
}

/// A node named `name` under the robot file's namespace, with its spinner on its own thread.
pub fn node(ctx: &Context, namespace: &str, name: &str) -> Result<Node, RosError> {
    let ns = if namespace.is_empty() { "/" } else { namespace };
    let nn = NodeName::new(ns, name)
        .map_err(|e| e.to_string())
        .map_err(create_err(format!("node name {ns}/{name}")))?;
    let mut node = ctx
        // No parameter services: the node has no ROS parameters (its settings are the robot
        // file), and each service is two more topics a secured deployment would have to grant.
        .new_node(
            nn,
            NodeOptions::new()
                .enable_rosout(false)
                .start_parameter_services(false),
        )
        .map_err(|e| e.to_string())
        .map_err(create_err(format!("node {name}")))?;
    let spinner = node
        .spinner()
        .map_err(|e| e.to_string())
        .map_err(create_err("node spinner"))?;
    // The spinner's first poll creates its two readers (ros_discovery_info, the clock); the
    // caller creates its topics only after that. With DDS Security, RustDDS 0.15.1 deadlocks
    // when one participant creates entities from two threads at once (a lock-order inversion
    // between the participant and its security plugins, seen in `ros2_security.rs`).
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    // Ends when the node is dropped (its stop channel closes).
    std::thread::spawn(move || {
        let spin = spinner.spin();
        futures::pin_mut!(spin);
        let waker = futures::task::noop_waker();
        let first = spin
            .as_mut()
            .poll(&mut std::task::Context::from_waker(&waker));
        let _ = ready_tx.send(());
        if first.is_pending() {
            let _ = futures::executor::block_on(spin);
        }
    });
    let _ = ready_rx.recv_timeout(std::time::Duration::from_secs(10));
    Ok(node)
}

/// `pkg/msg/Type` → ros2-client's type name.
fn type_name<M: RosMessage>() -> MessageTypeName {
    let mut it = M::TYPE.split('/');
    let pkg = it.next().unwrap_or("");
    let name = it.next_back().unwrap_or("");
    MessageTypeName::new(pkg, name)
}

fn topic_name(full: &str) -> Result<Name, RosError> {
    Name::parse(full)
        .map_err(|e| e.to_string())
        .map_err(create_err(format!("topic name {full}")))
}

pub fn subscribe<M: RosMessage + 'static>(
    node: &mut Node,
    topic: &str,
    qos: QosProfile,
) -> Result<Subscription<M>, RosError> {
    let t = node
        .create_topic(&topic_name(topic)?, type_name::<M>(), &qos)
        .map_err(|e| e.to_string())
        .map_err(create_err(format!("topic {topic}")))?;
    node.create_subscription::<M>(&t, Some(qos))
        .map_err(|e| e.to_string())
        .map_err(create_err(format!("subscription to {topic}")))
}

pub fn advertise<M: RosMessage>(
    node: &mut Node,
    topic: &str,
    qos: QosProfile,
) -> Result<Publisher<M>, RosError> {
    let t = node
        .create_topic(&topic_name(topic)?, type_name::<M>(), &qos)
        .map_err(|e| e.to_string())
        .map_err(create_err(format!("topic {topic}")))?;
    node.create_publisher::<M>(&t, Some(qos))
        .map_err(|e| e.to_string())
        .map_err(create_err(format!("publisher on {topic}")))
}

/// A subscription with the kind and topic it feeds.
enum Sub {
    Image(InputKind, String, Subscription<Image>),
    Info(String, Subscription<CameraInfo>),
    Odom(String, Subscription<Odometry>),
    Tf(InputKind, String, Subscription<TfMessage>),
    Dets(String, Subscription<Detection2DArray>),
    Dets3d(String, Subscription<Detection3DArray>),
    Classes(String, Subscription<LabelInfo>),
    Text(InputKind, String, Subscription<StringMsg>),
}

impl Sub {
    fn create(node: &mut Node, kind: InputKind, topic: &str) -> Result<Sub, RosError> {
        let t = topic.to_string();
        Ok(match kind {
            InputKind::Rgb | InputKind::Depth | InputKind::Labels => {
                Sub::Image(kind, t, subscribe(node, topic, sensor_qos())?)
            }
            InputKind::CameraInfo => Sub::Info(t, subscribe(node, topic, sensor_qos())?),
            InputKind::Odom => Sub::Odom(t, subscribe(node, topic, sensor_qos())?),
            InputKind::Tf => Sub::Tf(kind, t, subscribe(node, topic, sensor_qos())?),
            InputKind::TfStatic => Sub::Tf(kind, t, subscribe(node, topic, latched_qos())?),
            InputKind::Detections => Sub::Dets(t, subscribe(node, topic, sensor_qos())?),
            InputKind::Detections3d => Sub::Dets3d(t, subscribe(node, topic, sensor_qos())?),
            InputKind::LabelInfo => Sub::Classes(t, subscribe(node, topic, latched_qos())?),
            InputKind::LabelNames | InputKind::Instruction => {
                Sub::Text(kind, t, subscribe(node, topic, latched_qos())?)
            }
        })
    }

    /// Every message waiting, as (topic, input); read errors are logged and skipped.
    fn drain(&self, out: &mut Vec<(String, Input)>) {
        fn take<M: RosMessage + 'static>(
            s: &Subscription<M>,
            topic: &str,
            out: &mut Vec<(String, Input)>,
            f: impl Fn(M) -> Input,
        ) {
            loop {
                match s.take() {
                    Ok(Some((m, _))) => out.push((topic.to_string(), f(m))),
                    Ok(None) => break,
                    Err(e) => {
                        tracing::warn!("topic {topic}: cannot read a message: {e:?}");
                        break;
                    }
                }
            }
        }
        match self {
            Sub::Image(k, t, s) => take(s, t, out, |m| match k {
                InputKind::Rgb => Input::Rgb(m),
                InputKind::Depth => Input::Depth(m),
                _ => Input::Labels(m),
            }),
            Sub::Info(t, s) => take(s, t, out, Input::CameraInfo),
            Sub::Odom(t, s) => take(s, t, out, Input::Odom),
            Sub::Tf(k, t, s) => take(s, t, out, |m| match k {
                InputKind::Tf => Input::Tf(m),
                _ => Input::TfStatic(m),
            }),
            Sub::Dets(t, s) => take(s, t, out, Input::Detections),
            Sub::Dets3d(t, s) => take(s, t, out, Input::Detections3d),
            Sub::Classes(t, s) => take(s, t, out, Input::LabelInfo),
            Sub::Text(k, t, s) => take(s, t, out, |m| match k {
                InputKind::Instruction => Input::Instruction(m),
                _ => Input::LabelNames(m),
            }),
        }
    }
}

/// Writes an input to the recording, on its topic.
fn record_input(w: &mut BagWriter, topic: &str, input: &Input, t: f64) -> Result<(), BagError> {
    let ns = (t * 1e9).round() as u64;
    match input {
        Input::Rgb(m) | Input::Depth(m) | Input::Labels(m) => w.write(topic, ns, m),
        Input::CameraInfo(m) => w.write(topic, ns, m),
        Input::Odom(m) => w.write(topic, ns, m),
        Input::Tf(m) | Input::TfStatic(m) => w.write(topic, ns, m),
        Input::Detections(m) => w.write(topic, ns, m),
        Input::Detections3d(m) => w.write(topic, ns, m),
        Input::LabelInfo(m) => w.write(topic, ns, m),
        Input::LabelNames(m) | Input::Instruction(m) => w.write(topic, ns, m),
    }
}

struct Outputs {
    twist: Option<Publisher<Twist>>,
    stamped: Option<Publisher<TwistStamped>>,
    map: Publisher<OccupancyGrid>,
    path: Publisher<Path>,
    decision: Publisher<StringMsg>,
    status: Publisher<StringMsg>,
    base_frame: String,
}

impl Outputs {
    fn new(node: &mut Node, cfg: &AgentConfig) -> Result<Self, RosError> {
        let r = &cfg.ros;
        let cmd = r.resolve(&r.topics.cmd_vel);
        let (twist, stamped) = if r.twist_stamped {
            (None, Some(advertise(node, &cmd, command_qos())?))
        } else {
            (Some(advertise(node, &cmd, command_qos())?), None)
        };
        Ok(Outputs {
            twist,
            stamped,
            map: advertise(node, &r.resolve(&r.topics.value_map), latched_qos())?,
            path: advertise(node, &r.resolve(&r.topics.path), command_qos())?,
            decision: advertise(node, &r.resolve(&r.topics.decision), command_qos())?,
            status: advertise(node, &r.resolve(&r.topics.status), latched_qos())?,
            base_frame: r.base_frame.clone(),
        })
    }

    fn publish(&self, o: &Output) {
        let r = match o {
            Output::CmdVel { stamp, v, w } => {
                let twist = Twist::planar(*v as f64, *w as f64);
                match (&self.twist, &self.stamped) {
                    (Some(p), _) => p.publish(twist).map_err(|e| format!("{e:?}")),
                    (_, Some(p)) => p
                        .publish(TwistStamped {
                            header: Header::new(*stamp, &self.base_frame),
                            twist,
                        })
                        .map_err(|e| format!("{e:?}")),
                    _ => Ok(()),
                }
            }
            Output::Decision { json, .. } => self
                .decision
                .publish(StringMsg { data: json.clone() })
                .map_err(|e| format!("{e:?}")),
            Output::ValueMap { grid, .. } => {
                self.map.publish(grid.clone()).map_err(|e| format!("{e:?}"))
            }
            Output::Path { path, .. } => self
                .path
                .publish(path.clone())
                .map_err(|e| format!("{e:?}")),
            Output::Status { json, .. } => self
                .status
                .publish(StringMsg { data: json.clone() })
                .map_err(|e| format!("{e:?}")),
        };
        if let Err(e) = r {
            tracing::warn!("publish failed: {e}");
        }
    }
}

/// The answer thread: answers jobs in order.
struct Worker {
    tx: mpsc::Sender<(u64, Box<DecisionJob>)>,
    rx: mpsc::Receiver<(u64, Answered)>,
    name: String,
}

impl Worker {
    /// The answer thread; its planner gets `deadline` for each answer, so a stalled endpoint
    /// frees the thread when the decision falls back rather than minutes later.
    fn start(factory: AnswererFactory, deadline: Duration) -> Result<Worker, RosError> {
        let (tx, jobs) = mpsc::channel::<(u64, Box<DecisionJob>)>();
        let (answers, rx) = mpsc::channel();
        let (ready_tx, ready) = mpsc::channel();
        std::thread::spawn(move || {
            let mut answerer = match factory() {
                Ok(mut a) => {
                    a.planner.set_deadline(deadline);
                    let _ = ready_tx.send(Ok(a.planner.name()));
                    a
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            for (id, job) in jobs {
                let a = answerer.answer(&job);
                if answers.send((id, a)).is_err() {
                    break;
                }
            }
        });
        let name = ready
            .recv()
            .map_err(|_| RosError::Planner("the planner thread ended".into()))?
            .map_err(RosError::Planner)?;
        Ok(Worker { tx, rx, name })
    }
}

/// A plan to make on the planning thread: the answer, the map snapshot (returned with the plan, so
/// its buffers are reused) and the pose to plan from.
struct PlanJob {
    pending: PendingDecision,
    answered: Answered,
    map: Box<WorldMap>,
    pose: crate::geom::Pose2,
    stamp: f64,
}

struct PlanDone {
    pending: PendingDecision,
    answered: Answered,
    planned: Planned,
    map: Box<WorldMap>,
    plan_ms: f64,
}

/// The planning thread: a planning core of its own (the config's weights, as the node's agent),
/// plans on snapshots.
fn start_planning(
    cfg: &AgentConfig,
    spec: crate::map::GridSpec,
    delay: Duration,
) -> (mpsc::Sender<PlanJob>, mpsc::Receiver<PlanDone>) {
    let (tx, jobs) = mpsc::channel::<PlanJob>();
    let (done_tx, done) = mpsc::channel();
    let mut core = PlanningCore::new(cfg, spec);
    let frame = cfg.ros.odom_frame.clone();
    std::thread::spawn(move || {
        for mut p in jobs {
            if !delay.is_zero() {
                std::thread::sleep(delay);
            }
            let t0 = Instant::now();
            let yaw = p.answered.intuition_yaw;
            let outcome = plan_interpreted(&mut p.answered.interpreted, yaw, |d| {
                core.plan(&p.map, p.pose, d)
            });
            let planned = Planned {
                outcome,
                path: core.path().to_vec(),
                grid: value_map(&p.map, &core.values, p.stamp, &frame),
            };
            let plan_ms = t0.elapsed().as_secs_f64() * 1e3;
            let d = PlanDone {
                pending: p.pending,
                answered: p.answered,
                planned,
                map: p.map,
                plan_ms,
            };
            if done_tx.send(d).is_err() {
                break;
            }
        }
    });
    (tx, done)
}

/// Wall-clock figures of the node's loop (reported at the end of the run; each a fixed ring).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct NodeTimings {
    /// Per control tick: the loop's work for it (tick and any adoption), ms.
    pub tick_ms: Samples,
    /// Gaps between consecutive published `cmd_vel`, ms.
    pub cmd_gap_ms: Samples,
    /// Per decision: the map snapshot copy on the loop thread, ms.
    pub snapshot_ms: Samples,
    /// Per decision: value maps and A* on the planning thread, ms.
    pub plan_ms: Samples,
    /// Per decision: dispatch to adoption, ms.
    pub decision_ms: Samples,
    /// Per frame: `Agent::observe` on the loop thread, ms.
    pub observe_ms: Samples,
    /// Control ticks skipped because the loop fell a period or more behind.
    pub missed_ticks: u64,
}

/// Where the decision that is out stands.
enum Out {
    None,
    /// Sent to the answer thread at `sent`; `pending` is kept for a fallback at the deadline.
    Asked {
        id: u64,
        sent: f64,
        pending: PendingDecision,
    },
    /// Answered (or fallen back) and on the planning thread.
    Planning {
        sent: f64,
    },
}

/// Runs the agent node until `opts.stop` is set; returns the run's report and loop timings.
pub fn run_node(
    cfg: &AgentConfig,
    answerer: AnswererFactory,
    opts: NodeOptions2,
) -> Result<(SessionReport, NodeTimings), RosError> {
    let ctx = context(cfg)?;
    let mut node = node(&ctx, &cfg.ros.namespace, &cfg.ros.node_name)?;
    let topics = TopicMap::from_config(&cfg.ros);
    let mut subs = Vec::new();
    for (topic, kind) in topics.entries() {
        subs.push(Sub::create(&mut node, *kind, topic)?);
    }
    let outputs = Outputs::new(&mut node, cfg)?;
    let worker = Worker::start(
        answerer,
        Duration::from_secs_f64(cfg.ros.decision_deadline_s as f64),
    )?;
    let mut recorder = match &opts.record {
        Some(f) => Some(BagWriter::create(f)?),
        None => None,
    };
    tracing::info!(
        "node {} on domain {} ({} subscriptions), planner {}",
        cfg.ros.node_name,
        cfg.ros.effective_domain_id(),
        subs.len(),
        worker.name
    );
    let period = 1.0 / cfg.robot.control_rate_hz as f64;
    let mut inbox = Vec::new();
    let mut early = Vec::new();
    let zero = |t| Output::CmdVel {
        stamp: t,
        v: 0.0,
        w: 0.0,
    };
    // Hold still until the camera is known.
    let info_topic = topics
        .topic(InputKind::CameraInfo)
        .unwrap_or("")
        .to_string();
    let t_start = now_s();
    let mut next_tick = t_start;
    let mut camera = None;
    while camera.is_none() && !opts.stop.load(Ordering::SeqCst) {
        for s in &subs {
            s.drain(&mut inbox);
        }
        for (topic, input) in inbox.drain(..) {
            if let Input::CameraInfo(info) = &input {
                match apply_camera_info(cfg, &topic, info) {
                    Ok(c) => camera = Some(c),
                    Err(e) => tracing::warn!("{e}"),
                }
            }
            early.push((topic, input));
        }
        let now = now_s();
        if now - t_start > CAMERA_INFO_WAIT_S && camera.is_none() {
            tracing::warn!("no CameraInfo on {info_topic} within {CAMERA_INFO_WAIT_S} s: using the robot file's camera");
            camera = Some(cfg.clone());
        }
        if now >= next_tick {
            outputs.publish(&zero(now));
            next_tick += period;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let cfg = camera.unwrap_or_else(|| cfg.clone());
    let mut session = Session::new(&cfg, opts.instruction.clone())?;
    if let Some(n) = opts.intuition_views {
        session
            .set_intuition(IntuitionUse::Model, n)
            .map_err(RosError::Planner)?;
    }
    let (plan_tx, plan_rx) = start_planning(&cfg, session.nav().agent.map.spec, opts.plan_delay);
    // The snapshot the planning thread plans on; it travels there and back.
    let mut spare: Option<Box<WorldMap>> = Some(Box::new(session.nav().agent.map.clone()));
    let deadline = cfg.ros.decision_deadline_s as f64;
    let mut state = Out::None;
    let mut next_id = 0u64;
    // The answer thread may still chew on a late answer after its decision fell back.
    let mut worker_busy = false;
    let mut timings = NodeTimings::default();
    let mut last_cmd_wall: Option<Instant> = None;
    let mut inbox: Vec<(String, Input)> = early;
    let mut out = Vec::new();
    while !opts.stop.load(Ordering::SeqCst) {
        for s in &subs {
            s.drain(&mut inbox);
        }
        let now = now_s();
        for (topic, input) in inbox.drain(..) {
            if let Some(w) = recorder.as_mut() {
                if let Err(e) = record_input(w, &topic, &input, now) {
                    tracing::error!("recording stopped: {e}");
                    recorder = None;
                }
            }
            session.input(&topic, input);
        }
        out.clear();
        // The answer awaited goes to the planning thread with a fresh snapshot; a late one (its
        // decision already fell back at the deadline) frees the worker, and a fresh decision is
        // taken at once.
        let mut to_plan: Option<(PendingDecision, Answered, f64)> = None;
        while let Ok((aid, a)) = worker.rx.try_recv() {
            worker_busy = false;
            match std::mem::replace(&mut state, Out::None) {
                Out::Asked { id, sent, pending } if id == aid => to_plan = Some((pending, a, sent)),
                other => {
                    state = other;
                    tracing::info!(
                        "late answer ({:.0} ms) discarded; deciding again",
                        a.latency_ms
                    );
                    session.nav_mut().report(Event::LateAnswer);
                }
            }
        }
        if matches!(state, Out::Asked { sent, .. } if now - sent > deadline) {
            if let Out::Asked { sent, pending, .. } = std::mem::replace(&mut state, Out::None) {
                let e = format!("no answer within the {deadline} s deadline");
                tracing::warn!("decision fell back to Explore: {e}");
                let err = crate::dcon::planner::PlannerError::Failed {
                    name: worker.name.clone(),
                    message: e,
                };
                let answered = Answered {
                    interpreted: interpret(Err(err), &pending.request.observed, None),
                    latency_ms: (now - sent) * 1e3,
                    who: (worker.name.clone(), false),
                    intuition: None,
                    intuition_yaw: None,
                    prompt: None,
                };
                to_plan = Some((pending, answered, sent));
            }
        }
        if let Some((pending, answered, sent)) = to_plan {
            state = Out::Planning { sent };
            let mut map = spare
                .take()
                .expect("the snapshot is home while nothing is planned");
            let t0 = Instant::now();
            (*map).clone_from(&session.nav().agent.map);
            timings.snapshot_ms.push(t0.elapsed().as_secs_f64() * 1e3);
            let pose = session.nav().agent.pose();
            if plan_tx
                .send(PlanJob {
                    pending,
                    answered,
                    map,
                    pose,
                    stamp: now,
                })
                .is_err()
            {
                return Err(RosError::Planner("the planning thread ended".into()));
            }
        }
        let t_work = Instant::now();
        let mut ticked = false;
        if now >= next_tick {
            ticked = true;
            session.rt.hold_decisions(worker_busy);
            let cmd = match session.tick(now) {
                Ticked::Cmd(o) => o,
                Ticked::Decide(job) => {
                    next_id += 1;
                    let pending = job.pending.clone();
                    if worker.tx.send((next_id, job)).is_err() {
                        return Err(RosError::Planner("the planner thread ended".into()));
                    }
                    worker_busy = true;
                    state = Out::Asked {
                        id: next_id,
                        sent: now,
                        pending,
                    };
                    session.follow(now)
                }
            };
            out.push(cmd);
            next_tick += period;
            if next_tick < now {
                // Missed ticks are skipped, not bunched (the watchdog reports the overrun).
                timings.missed_ticks += ((now - next_tick) / period) as u64 + 1;
                next_tick = now + period;
            }
        }
        while let Ok(d) = plan_rx.try_recv() {
            if let Out::Planning { sent } = std::mem::replace(&mut state, Out::None) {
                timings.decision_ms.push((now_s() - sent) * 1e3);
            }
            timings.plan_ms.push(d.plan_ms);
            spare = Some(d.map);
            out.extend(session.adopt(d.pending, d.answered, d.planned, now));
        }
        out.extend(session.status_change(now));
        if ticked {
            timings.tick_ms.push(t_work.elapsed().as_secs_f64() * 1e3);
        }
        for o in &out {
            if matches!(o, Output::CmdVel { .. }) {
                let t = Instant::now();
                if let Some(p) = last_cmd_wall.replace(t) {
                    timings.cmd_gap_ms.push((t - p).as_secs_f64() * 1e3);
                }
            }
            outputs.publish(o);
            if let Some(w) = recorder.as_mut() {
                if let Err(e) = write_output(w, &cfg.ros, o) {
                    tracing::error!("recording stopped: {e}");
                    recorder = None;
                }
            }
        }
        let sleep = (next_tick - now_s()).clamp(0.0, 0.002);
        std::thread::sleep(Duration::from_secs_f64(sleep));
    }
    // Stop the robot before leaving.
    for _ in 0..3 {
        outputs.publish(&zero(now_s()));
    }
    if let Some(w) = recorder {
        w.finish()?;
    }
    let mut report = session.report().clone();
    timings.observe_ms = std::mem::take(&mut report.observe_ms);
    Ok((report, timings))
}
