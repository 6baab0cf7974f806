//! Bytes from recordings and from DDS: an MCAP file, and CDR messages of every subscribed type.

use instructnav_agent::config::{AgentConfig, EMBEDDED_AGENT_TOML};
use instructnav_agent::io::mcap::bag::{BagItem, BagReader};
use instructnav_agent::io::ros::sync::Ingest;
use instructnav_agent::io::ros::topics::InputKind;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The robot files whose `[ros]` sections pick the semantics sources: label images (the
/// TurtleBot 4 default), `Detection3DArray` from an OAK-D, and the simulator's robot.
const ROBOTS: [&str; 3] = ["turtlebot4", "turtlebot4-oakd-detections", "sim"];

fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config")
}

/// The agent config with robot file `k` of [`ROBOTS`], parsed once.
pub fn robot_config(k: usize) -> &'static AgentConfig {
    static CONFIGS: OnceLock<Vec<AgentConfig>> = OnceLock::new();
    let all = CONFIGS.get_or_init(|| {
        ROBOTS
            .iter()
            .map(|name| {
                let robot = config_dir().join(format!("robots/{name}.toml"));
                let text = std::fs::read_to_string(&robot)
                    .unwrap_or_else(|e| panic!("{}: {e}", robot.display()));
                AgentConfig::from_strs(
                    EMBEDDED_AGENT_TOML,
                    &config_dir().join("agent.toml"),
                    &text,
                    &robot,
                )
                .unwrap_or_else(|e| panic!("{e}"))
            })
            .collect()
    });
    &all[k % all.len()]
}

/// An MCAP file read to the end by the tolerant reader, every message pushed through the ingest
/// of the default robot (decoded by the topic's type, synchronised into frames).
pub fn mcap(data: &[u8]) {
    let mut ingest = Ingest::new(robot_config(0));
    for item in BagReader::new(data) {
        if let BagItem::Message(m) = item {
            let _ = ingest.push_serialized(m.topic(), m.type_name(), &m.data);
        }
    }
    let _ = ingest.flush();
}

/// Every kind of subscribed input, in the order the `cdr` input's kind bytes index.
pub const KINDS: [InputKind; 12] = [
    InputKind::Rgb,
    InputKind::Depth,
    InputKind::CameraInfo,
    InputKind::Odom,
    InputKind::Tf,
    InputKind::TfStatic,
    InputKind::Detections,
    InputKind::Detections3d,
    InputKind::LabelInfo,
    InputKind::Labels,
    InputKind::LabelNames,
    InputKind::Instruction,
];

/// A run of CDR messages into the ingest of robot `data[0]`: each message is a kind byte (into
/// [`KINDS`]), a little-endian u32 length and that many bytes, published on the topic the robot
/// maps that kind to with its type (a kind the robot does not subscribe to is decoded alone).
pub fn cdr(data: &[u8]) {
    let Some((robot, mut rest)) = super::split_selector(data, ROBOTS.len() as u8) else {
        return;
    };
    let cfg = robot_config(robot as usize);
    let mut ingest = Ingest::new(cfg);
    while let Some((message, tail)) = next_message(rest) {
        rest = tail;
        let (kind, bytes) = message;
        match ingest.topics().topic(kind).map(str::to_owned) {
            Some(topic) => {
                let _ = ingest.push_serialized(&topic, kind.type_name(), bytes);
            }
            None => {
                let _ = instructnav_agent::io::ros::decode::decode(
                    kind,
                    "/fuzz",
                    kind.type_name(),
                    bytes,
                );
            }
        }
    }
    let _ = ingest.flush();
}

/// One message of a `cdr` input: its kind and its CDR bytes.
type Message<'a> = (InputKind, &'a [u8]);

/// One `[kind][u32 length][bytes]` message off the front of `data`; a length past the end takes
/// what is there.
fn next_message(data: &[u8]) -> Option<(Message<'_>, &[u8])> {
    let (&k, rest) = data.split_first()?;
    let len_bytes: [u8; 4] = rest.get(..4)?.try_into().ok()?;
    let rest = &rest[4..];
    let len = (u32::from_le_bytes(len_bytes) as usize).min(rest.len());
    let kind = KINDS[k as usize % KINDS.len()];
    Some(((kind, &rest[..len]), &rest[len..]))
}

/// The `cdr` input that carries `messages` to robot `robot` (for seeds).
pub fn cdr_input(robot: u8, messages: &[(InputKind, &[u8])]) -> Vec<u8> {
    let mut out = vec![robot];
    for (kind, bytes) in messages {
        let k = KINDS.iter().position(|x| x == kind).expect("a known kind") as u8;
        out.push(k);
        out.extend((bytes.len() as u32).to_le_bytes());
        out.extend_from_slice(bytes);
    }
    out
}
