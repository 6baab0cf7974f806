//! Helpers for the tests over real DDS (feature `ros2`; run inside a loopback-only network
//! namespace by `scripts/dds-tests`): the namespace check, a player that publishes a recorded
//! fixture live (stamps moved onto the system clock, as a live robot's would be), a listener for
//! the agent node's outputs, and the node run on its own thread.

use crate::read_all;
use instructnav_agent::config::AgentConfig;
use instructnav_agent::io::ros::decode::decode;
use instructnav_agent::io::ros::msgs::*;
use instructnav_agent::io::ros::topics::{Input, TopicMap};
use instructnav_agent::io::ros2::{
    advertise, command_qos, context, latched_qos, node, now_s, run_node, sensor_qos, subscribe,
    AnswererFactory, NodeOptions2, NodeTimings, RosError,
};
use instructnav_agent::io::session::SessionReport;
use ros2_client::{Node, Publisher, Subscription};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Interfaces other than `lo` in this network namespace.
fn other_interfaces() -> Vec<String> {
    std::fs::read_dir("/sys/class/net")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n != "lo")
                .collect()
        })
        .unwrap_or_default()
}

/// Refuses to go on outside a network namespace that has only `lo` (DDS discovery multicasts).
pub fn require_loopback_namespace() {
    let others = other_interfaces();
    assert!(
        others.is_empty(),
        "refusing to run DDS discovery outside a loopback-only network namespace (found {others:?}); use scripts/dds-tests"
    );
    // RUST_LOG=rustdds=debug (say) shows the DDS stack's own log, security handshakes included.
    if let Ok(filter) = tracing_subscriber::EnvFilter::try_from_default_env() {
        let _ = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_test_writer()
            .try_init();
    }
}

/// The agent config for playing `input` into a node on DDS domain `domain` (loopback only) with
/// decisions due within `deadline_s`.
pub fn fixture_node_config(input: &Path, domain: u16, deadline_s: f32) -> AgentConfig {
    let mut cfg: AgentConfig = crate::config_for(input);
    cfg.ros.domain_id = domain;
    cfg.ros.only_loopback = true;
    cfg.ros.decision_deadline_s = deadline_s;
    cfg
}

/// Publishes a recorded fixture's sensor topics and instruction as the robot would.
pub struct Player {
    topics: TopicMap,
    images: Vec<(String, Publisher<Image>)>,
    info: Publisher<CameraInfo>,
    odom: Publisher<Odometry>,
    text: Vec<(String, Publisher<StringMsg>)>,
}

impl Player {
    /// Advertises the robot file's depth, labels, rgb, camera info, odometry, instruction and
    /// label-names topics on `n`.
    pub fn new(n: &mut Node, cfg: &AgentConfig) -> Result<Player, RosError> {
        let r = &cfg.ros;
        let mut images = Vec::new();
        for t in [&r.topics.depth, &r.topics.labels, &r.topics.rgb] {
            let t = r.resolve(t);
            images.push((t.clone(), advertise::<Image>(n, &t, sensor_qos())?));
        }
        let mut text = Vec::new();
        for t in [&r.topics.instruction, &r.topics.label_names] {
            let t = r.resolve(t);
            text.push((t.clone(), advertise::<StringMsg>(n, &t, latched_qos())?));
        }
        Ok(Player {
            topics: TopicMap::from_config(r),
            images,
            info: advertise(n, &r.resolve(&r.topics.camera_info), sensor_qos())?,
            odom: advertise(n, &r.resolve(&r.topics.odom), sensor_qos())?,
            text,
        })
    }

    /// Plays the first `seconds` of `input` at 1x, its first message at wall time `t_play0` (and
    /// every stamp moved with it), calling `idle` while it waits for the next message's time.
    pub fn play(&self, input: &Path, seconds: f64, t_play0: f64, mut idle: impl FnMut()) {
        let (msgs, _) = read_all(input);
        let t_rec0 = msgs[0].log_time as f64 * 1e-9;
        let dt = t_play0 - t_rec0;
        for m in msgs
            .iter()
            .filter(|m| (m.log_time as f64 * 1e-9) < t_rec0 + seconds)
        {
            let Some(kind) = self.topics.kind(m.topic()) else {
                continue;
            };
            let due = m.log_time as f64 * 1e-9 + dt;
            while now_s() < due {
                idle();
                std::thread::sleep(Duration::from_millis(1));
            }
            let topic = m.topic();
            match decode(kind, topic, m.type_name(), &m.data).unwrap() {
                Input::Depth(mut i) | Input::Labels(mut i) | Input::Rgb(mut i) => {
                    i.header.shift(dt);
                    let p = &self.images.iter().find(|(t, _)| t == topic).unwrap().1;
                    p.publish(i).unwrap();
                }
                Input::CameraInfo(mut i) => {
                    i.header.shift(dt);
                    self.info.publish(i).unwrap();
                }
                Input::Odom(mut o) => {
                    o.header.shift(dt);
                    self.odom.publish(o).unwrap();
                }
                Input::Instruction(s) | Input::LabelNames(s) => {
                    let p = &self.text.iter().find(|(t, _)| t == topic).unwrap().1;
                    p.publish(s).unwrap();
                }
                _ => {}
            }
        }
    }
}

/// Subscribes to the agent node's `cmd_vel` and decisions and keeps what arrives.
pub struct Listener {
    cmd: Subscription<Twist>,
    dec: Subscription<StringMsg>,
    /// `cmd_vel` received (wall time, message).
    pub cmds: Vec<(f64, Twist)>,
    pub decisions: Vec<String>,
}

impl Listener {
    pub fn new(n: &mut Node, cfg: &AgentConfig) -> Result<Listener, RosError> {
        let r = &cfg.ros;
        Ok(Listener {
            cmd: subscribe(n, &r.resolve(&r.topics.cmd_vel), command_qos())?,
            dec: subscribe(n, &r.resolve(&r.topics.decision), command_qos())?,
            cmds: Vec::new(),
            decisions: Vec::new(),
        })
    }

    /// Takes everything received so far.
    pub fn drain(&mut self) {
        while let Ok(Some((m, _))) = self.cmd.take() {
            self.cmds.push((now_s(), m));
        }
        while let Ok(Some((m, _))) = self.dec.take() {
            self.decisions.push(m.data);
        }
    }

    /// Drains for `seconds`.
    pub fn listen(&mut self, seconds: f64) {
        let t_end = now_s() + seconds;
        while now_s() < t_end {
            self.drain();
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

/// The agent node run with `answerer` and `opts` on its own thread until `stop` is set.
pub type NodeThread = std::thread::JoinHandle<Result<(SessionReport, NodeTimings), RosError>>;

pub fn spawn_node(
    cfg: &AgentConfig,
    answerer: AnswererFactory,
    opts: impl FnOnce(Arc<AtomicBool>) -> NodeOptions2,
) -> (NodeThread, Arc<AtomicBool>) {
    let stop = Arc::new(AtomicBool::new(false));
    let cfg = cfg.clone();
    let opts = opts(stop.clone());
    (
        std::thread::spawn(move || run_node(&cfg, answerer, opts)),
        stop,
    )
}

/// What the agent node did while a fixture was played into it.
pub struct Played {
    /// `cmd_vel` received (wall time, message) before, while and after playing.
    pub cmds: Vec<(f64, Twist)>,
    /// The index of the first command received after playing started.
    pub n_before: usize,
    pub t_play0: f64,
    pub t_end: f64,
    /// Decision records published.
    pub decisions: Vec<String>,
    pub report: SessionReport,
    pub timings: NodeTimings,
}

impl Played {
    /// The commands received while the fixture played, each checked against the robot's limits.
    pub fn during(&self, cfg: &AgentConfig) -> Vec<&(f64, Twist)> {
        let during: Vec<_> = self.cmds[self.n_before..]
            .iter()
            .filter(|(t, _)| *t >= self.t_play0 && *t <= self.t_end)
            .collect();
        let lim = &cfg.robot;
        for (_, c) in &during {
            assert!(c.linear.x.abs() <= lim.max_linear_mps as f64 + 1e-6);
            assert!(c.angular.z.abs() <= lim.max_angular_rps as f64 + 1e-6);
        }
        during
    }

    /// The decision records published, parsed.
    pub fn decision_records(&self) -> Vec<serde_json::Value> {
        self.decisions
            .iter()
            .map(|s| serde_json::from_str(s).unwrap())
            .collect()
    }
}

/// The longest gap between consecutive received commands (s).
pub fn longest_gap(cmds: &[&(f64, Twist)]) -> f64 {
    cmds.windows(2)
        .map(|w| w[1].0 - w[0].0)
        .fold(0.0f64, f64::max)
}

/// Plays the first `seconds` of `input` at 1x into an agent node run with `answerer` and `opts`
/// (config `cfg`) on its own thread and DDS participant, from a participant configured by `peer`
/// (the same file but for its enclave, when secured), listens to the node's `cmd_vel` and
/// decisions until 2 s after the stream stops, then stops the node.
pub fn play_fixture_into_node(
    cfg: &AgentConfig,
    peer: &AgentConfig,
    input: &Path,
    seconds: f64,
    answerer: AnswererFactory,
    opts: impl FnOnce(Arc<AtomicBool>) -> NodeOptions2,
) -> Played {
    let (agent, stop) = spawn_node(cfg, answerer, opts);
    // The test's participant: a player for the fixture and a listener for the agent's outputs.
    let ctx = context(peer).unwrap();
    let mut n = node(&ctx, "/", "fixture_player").unwrap();
    let mut listener = Listener::new(&mut n, peer).unwrap();
    let player = Player::new(&mut n, peer).unwrap();

    // Wait for the agent node: it publishes zero commands while it waits for CameraInfo. (Up to
    // 40 s: a secured domain's handshakes take seconds on two busy cores.)
    let t_wait = now_s();
    while listener.cmds.is_empty() && now_s() - t_wait < 40.0 {
        listener.drain();
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        !listener.cmds.is_empty(),
        "no cmd_vel from the agent node within 40 s"
    );
    assert!(listener
        .cmds
        .iter()
        .all(|(_, c)| c.linear.x == 0.0 && c.angular.z == 0.0));
    let n_before = listener.cmds.len();
    let t_play0 = now_s() + 0.2;
    player.play(input, seconds, t_play0, || listener.drain());
    let t_end = now_s();
    // The stream stops: the watchdog zeroes the commands 0.5 s after the last frame (exactly
    // checked on the recorded clock by the replay tests); here, on live time, allow 0.5 s more
    // for delivery and scheduling.
    listener.listen(2.0);
    stop.store(true, Ordering::SeqCst);
    let (report, timings) = agent.join().unwrap().unwrap();
    Played {
        cmds: listener.cmds,
        n_before,
        t_play0,
        t_end,
        decisions: listener.decisions,
        report,
        timings,
    }
}
