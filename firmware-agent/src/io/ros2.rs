//! The ROS 2 node (`instructnav run`): ros2-client over RustDDS, no ROS installation.
//!
//! Runtime: one loop thread owns the [`Session`] (mapping, applying decisions, control) and a
//! worker thread owns the planner. The loop drains the subscriptions, ticks control on an absolute
//! 20 Hz schedule, and hands a due decision to the worker; it never waits for an answer. A decision
//! not answered within `ros.decision_deadline_s` is completed as a planner failure (Explore; the
//! fallback is logged and published); its late answer is discarded and, the worker being free
//! again, a fresh decision is taken at once (trigger `after_late_answer`). Until the first `CameraInfo`
//! arrives (at most [`CAMERA_INFO_WAIT_S`]; then the robot file's camera) the node holds the robot
//! still with zero commands. Sensor topics are best-effort; commands and decisions reliable; the
//! instruction and label names reliable and transient-local (latched), so late joiners get them.
//!
//! Clock: the system clock (ROS time without `use_sim_time`); sensor stamps must be on it.

use crate::config::AgentConfig;
use crate::dcon::planner::Planner;
use crate::io::bag::{BagError, BagWriter};
use crate::io::ingest::{apply_camera_info, Input, InputKind, TopicMap};
use crate::io::msgs::*;
use crate::io::replay::write_output;
use crate::io::session::{Output, Session, SessionReport};
use crate::navigator::PendingDecision;
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile,
    Subscription,
};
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
}

fn create_err(what: impl Into<String>) -> impl FnOnce(String) -> RosError {
    let what = what.into();
    move |detail| RosError::Create { what, detail }
}

/// Builds the planner on the worker thread (planners need not be `Send`).
pub type PlannerFactory = Box<dyn FnOnce() -> Result<Box<dyn Planner>, String> + Send>;

pub struct NodeOptions2 {
    pub instruction: Option<String>,
    /// Record inputs and outputs to this MCAP.
    pub record: Option<PathBuf>,
    /// Set to stop the node (Ctrl-C handler, tests).
    pub stop: Arc<AtomicBool>,
}

/// Seconds on the system clock.
pub fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// The DDS context for the robot file: domain (`ROS_DOMAIN_ID` first), loopback-only if asked.
pub fn context(cfg: &AgentConfig) -> Result<Context, RosError> {
    let domain = cfg.ros.effective_domain_id();
    let mut b = ros2_client::dds::rustdds::DomainParticipantBuilder::new(domain);
    if cfg.ros.only_loopback {
        b = b.with_only_networks([std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST)]);
    }
    let dp = b
        .build()
        .map_err(|e| e.to_string())
        .map_err(create_err(format!("DDS participant (domain {domain})")))?;
    Context::from_domain_participant(dp)
        .map_err(|e| e.to_string())
        .map_err(create_err("ROS 2 context"))
}

/// A node named `name` under the robot file's namespace, with its spinner on its own thread.
pub fn node(ctx: &Context, namespace: &str, name: &str) -> Result<Node, RosError> {
    let ns = if namespace.is_empty() { "/" } else { namespace };
    let nn = NodeName::new(ns, name)
        .map_err(|e| e.to_string())
        .map_err(create_err(format!("node name {ns}/{name}")))?;
    let mut node = ctx
        .new_node(nn, NodeOptions::new().enable_rosout(false))
        .map_err(|e| e.to_string())
        .map_err(create_err(format!("node {name}")))?;
    let spinner = node
        .spinner()
        .map_err(|e| e.to_string())
        .map_err(create_err("node spinner"))?;
    // Ends when the node is dropped (its stop channel closes).
    std::thread::spawn(move || futures::executor::block_on(spinner.spin()));
    Ok(node)
}

/// QoS for a kind of topic.
pub fn sensor_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability_best_effort()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 5 })
}

pub fn command_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

pub fn latched_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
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
        Input::LabelNames(m) | Input::Instruction(m) => w.write(topic, ns, m),
    }
}

struct Outputs {
    twist: Option<Publisher<Twist>>,
    stamped: Option<Publisher<TwistStamped>>,
    map: Publisher<OccupancyGrid>,
    path: Publisher<Path>,
    decision: Publisher<StringMsg>,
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
        };
        if let Err(e) = r {
            tracing::warn!("publish failed: {e}");
        }
    }
}

/// The decision worker: answers requests in order on its own thread.
struct Worker {
    tx: mpsc::Sender<(u64, PendingDecision)>,
    rx: mpsc::Receiver<(u64, Result<String, String>, f64)>,
    name: String,
}

impl Worker {
    fn start(factory: PlannerFactory) -> Result<Worker, RosError> {
        let (tx, jobs) = mpsc::channel::<(u64, PendingDecision)>();
        let (answers, rx) = mpsc::channel();
        let (ready_tx, ready) = mpsc::channel();
        std::thread::spawn(move || {
            let mut planner = match factory() {
                Ok(p) => {
                    let _ = ready_tx.send(Ok(p.name()));
                    p
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            let mut instruction = None;
            for (id, p) in jobs {
                if instruction.as_ref() != Some(&p.request.instruction) {
                    planner.reset(&p.request.instruction);
                    instruction = Some(p.request.instruction.clone());
                }
                let t0 = Instant::now();
                let a = planner
                    .answer(&p.request, &p.prompt)
                    .map_err(|e| e.to_string());
                if answers
                    .send((id, a, t0.elapsed().as_secs_f64() * 1e3))
                    .is_err()
                {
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

/// Runs the agent node until `opts.stop` is set; returns the run's report.
pub fn run_node(
    cfg: &AgentConfig,
    planner: PlannerFactory,
    opts: NodeOptions2,
) -> Result<SessionReport, RosError> {
    let ctx = context(cfg)?;
    let mut node = node(&ctx, &cfg.ros.namespace, &cfg.ros.node_name)?;
    let topics = TopicMap::from_config(&cfg.ros);
    let mut subs = Vec::new();
    for (topic, kind) in topics.entries() {
        subs.push(Sub::create(&mut node, *kind, topic)?);
    }
    let outputs = Outputs::new(&mut node, cfg)?;
    let worker = Worker::start(planner)?;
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
    let deadline = cfg.ros.decision_deadline_s as f64;
    let mut inflight: Option<(u64, PendingDecision, f64)> = None;
    let mut next_id = 0u64;
    let mut worker_busy = false;
    let mut inbox: Vec<(String, Input)> = early;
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
        let mut out = Vec::new();
        if now >= next_tick {
            out.push(session.tick(now));
            next_tick += period;
            if next_tick < now {
                // Missed ticks are skipped, not bunched (the watchdog reports the overrun).
                next_tick = now + period;
            }
        }
        // Answers: the one awaited completes its decision; a late one (its decision already fell
        // back at the deadline) frees the worker, and a fresh decision is taken at once.
        while let Ok((aid, a, ms)) = worker.rx.try_recv() {
            worker_busy = false;
            match inflight.take() {
                Some((id, p, _)) if id == aid => {
                    let who = (worker.name.clone(), false);
                    out.extend(session.complete(p, a, ms, who, now));
                }
                other => {
                    inflight = other;
                    tracing::info!("late answer ({ms:.0} ms) discarded; deciding again");
                    session.nav.replan = Some("after_late_answer");
                }
            }
        }
        if let Some((_, _, sent)) = &inflight {
            if now - sent > deadline {
                let (_, p, sent) = inflight.take().expect("in flight");
                let e = format!("no answer within the {deadline} s deadline");
                tracing::warn!("decision fell back to Explore: {e}");
                let who = (worker.name.clone(), false);
                out.extend(session.complete(p, Err(e), (now - sent) * 1e3, who, now));
            }
        }
        if inflight.is_none() && !worker_busy {
            if let Some(p) = session.due(now) {
                next_id += 1;
                if worker.tx.send((next_id, p.clone())).is_err() {
                    return Err(RosError::Planner("the planner thread ended".into()));
                }
                worker_busy = true;
                inflight = Some((next_id, p, now));
            }
        }
        for o in &out {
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
    let mut report = session.report.clone();
    report.observe_ms.clear();
    Ok(report)
}
