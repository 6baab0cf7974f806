//! `instructnav sim serve`: the simulator as a ROS 2 robot. Each episode's sensor streams go out
//! on the robot file's topics at their rates — odometry and TF at the control rate, camera info,
//! depth (`16UC1`), RGB and the label image at the camera rate, the instruction and label names
//! latched — stamped on the system clock, while the continuous robot is stepped in real time by
//! the `cmd_vel` it receives. A ROS 2 navigation node (the unmodified `instructnav run`) drives it;
//! the episode ends when the node's status topic says `stopped` for this episode's instruction
//! (the simulator's Stop) or at the episode's time limit, and is scored as in process.
//!
//! Between episodes the node is handed the next instruction; each episode starts once the node
//! reports `navigating` for it (a handshake: the robot stands still meanwhile, and that time
//! counts toward the episode's limit). DDS discovery multicasts: run it inside a loopback-only
//! network namespace (`scripts/dds-tests`).

use crate::config::RosConfig;
use crate::io::ros::msgs::{RosMessage, StringMsg, Twist};
use crate::io::ros2::{
    advertise, command_qos, latched_qos, now_s, sensor_qos, subscribe, RosError,
};
use crate::io::sim::export::MessageSink;
use instructnav_sim::policy::{Command, Policy, StepContext};
use instructnav_sim::{Episode, House};
use ros2_client::{Node, Publisher, Subscription};
use std::any::Any;
use std::collections::HashMap;
use std::time::Duration;

/// How long an episode waits for the node to take up its instruction.
pub const HANDSHAKE_TIMEOUT_S: f64 = 30.0;

/// Publishers by topic, created on first use with the QoS of the topic's kind.
pub struct DdsSink {
    node: Node,
    ros: RosConfig,
    publishers: HashMap<String, Box<dyn Any>>,
}

impl DdsSink {
    pub fn new(node: Node, ros: &RosConfig) -> Self {
        DdsSink {
            node,
            ros: ros.clone(),
            publishers: HashMap::new(),
        }
    }

    pub fn node_mut(&mut self) -> &mut Node {
        &mut self.node
    }

    fn latched(&self, topic: &str) -> bool {
        let t = &self.ros.topics;
        [&t.instruction, &t.label_names, &t.label_info, &t.tf_static]
            .iter()
            .any(|n| self.ros.resolve(n) == topic)
    }
}

impl MessageSink for DdsSink {
    type Error = RosError;
    fn put<M: RosMessage + Clone + 'static>(
        &mut self,
        topic: &str,
        _log_time_ns: u64,
        m: &M,
    ) -> Result<(), RosError> {
        if !self.publishers.contains_key(topic) {
            let qos = if self.latched(topic) {
                latched_qos()
            } else {
                sensor_qos()
            };
            let p = advertise::<M>(&mut self.node, topic, qos)?;
            self.publishers.insert(topic.to_string(), Box::new(p));
        }
        let p = self.publishers[topic]
            .downcast_ref::<Publisher<M>>()
            .ok_or_else(|| RosError::Create {
                what: format!("publisher on {topic}"),
                detail: format!("{topic} already carries another type than {}", M::TYPE),
            })?;
        p.publish(m.clone()).map_err(|e| RosError::Create {
            what: format!("message on {topic}"),
            detail: e.to_string(),
        })
    }
}

impl<S: MessageSink> MessageSink for &mut S {
    type Error = S::Error;
    fn put<M: RosMessage + Clone + 'static>(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        m: &M,
    ) -> Result<(), S::Error> {
        (**self).put(topic, log_time_ns, m)
    }
}

/// The node's navigation state, as its status topic says.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
struct Status {
    state: String,
    instruction: String,
}

/// The robot the ROS 2 node drives: the last `cmd_vel` received, paced in real time.
pub struct DdsDriven {
    cmd: Subscription<Twist>,
    status: Subscription<StringMsg>,
    /// Wall-clock seconds at simulated time 0 of the episode (the sensor stamps' base too).
    wall0: f64,
    /// The node has taken up this episode's instruction.
    handshake: bool,
    instruction: String,
    last: (f32, f32),
    /// Episodes whose handshake timed out.
    pub handshake_failures: usize,
}

impl DdsDriven {
    pub fn new(node: &mut Node, ros: &RosConfig) -> Result<Self, RosError> {
        Ok(DdsDriven {
            cmd: subscribe(node, &ros.resolve(&ros.topics.cmd_vel), command_qos())?,
            status: subscribe(node, &ros.resolve(&ros.topics.status), latched_qos())?,
            wall0: 0.0,
            handshake: false,
            instruction: String::new(),
            last: (0.0, 0.0),
            handshake_failures: 0,
        })
    }

    /// The states the node reported for this episode's instruction since the last call.
    fn states(&mut self) -> Vec<String> {
        let mut out = Vec::new();
        while let Ok(Some((m, _))) = self.status.take() {
            match serde_json::from_str::<Status>(&m.data) {
                Ok(s) if s.instruction == self.instruction => out.push(s.state),
                Ok(_) => {}
                Err(e) => tracing::warn!("status {:?}: {e}", m.data),
            }
        }
        out
    }
}

impl Policy for DdsDriven {
    fn name(&self) -> String {
        "ros2-node (over DDS)".into()
    }
    fn privileged(&self) -> bool {
        false
    }
    fn wants_frames(&self) -> bool {
        true
    }
    fn reset(&mut self, ep: &Episode, _house: &House) {
        // What the node said about the last episode is stale now.
        while let Ok(Some(_)) = self.status.take() {}
        while let Ok(Some(_)) = self.cmd.take() {}
        self.instruction = ep.instruction.clone();
        self.wall0 = now_s();
        self.handshake = false;
        self.last = (0.0, 0.0);
    }
    fn act(&mut self, ctx: &StepContext) -> Command {
        let t = ctx.time as f64;
        let wait = self.wall0 + t - now_s();
        if wait > 0.0 {
            std::thread::sleep(Duration::from_secs_f64(wait));
        }
        if !self.handshake {
            // Stand still (the sensors keep flowing at real time) until the node has taken up
            // this instruction.
            if self.states().iter().any(|s| s == "navigating") {
                self.handshake = true;
            } else if t > HANDSHAKE_TIMEOUT_S {
                tracing::error!(
                    "{}: the node did not take up the instruction within {HANDSHAKE_TIMEOUT_S} s",
                    ctx.episode.id
                );
                self.handshake_failures += 1;
                return Command::Stop;
            }
            return Command::Velocity { v: 0.0, w: 0.0 };
        }
        while let Ok(Some((m, _))) = self.cmd.take() {
            self.last = (m.linear.x as f32, m.angular.z as f32);
        }
        if self.states().iter().any(|s| s == "stopped") {
            return Command::Stop;
        }
        Command::Velocity {
            v: self.last.0,
            w: self.last.1,
        }
    }
}
