//! The access each participant needs, as the DDS Security documents that grant it: the domain
//! governance and a participant's permissions (OMG DDS Security 1.1 §9.4.1.2–9.4.1.3, in the shape
//! SROS2 writes them). Topic names are DDS names: a ROS 2 topic `/a/b` is `rt/a/b`.
//!
//! A grant allows exactly the topics a role uses and denies everything else; the governance turns
//! on access control, discovery and liveliness protection and payload encryption for every topic
//! and admits no unauthenticated participant, so a participant without credentials from the same
//! CA sees nothing and is seen by no one.

use super::config::RosConfig;
use super::topics::TopicMap;

/// The DDS name of a fully qualified ROS 2 topic (`/cmd_vel` → `rt/cmd_vel`).
pub fn dds_topic(ros_topic: &str) -> String {
    format!("rt/{}", ros_topic.trim_start_matches('/'))
}

/// What a node of ros2-client creates besides its own topics: the ROS 2 graph topic, parameter
/// events, the (unused, but always created) rosout topic and the clock.
const INFRASTRUCTURE_PUBLISH: [&str; 3] =
    ["ros_discovery_info", "rt/parameter_events", "rt/rosout"];
const INFRASTRUCTURE_SUBSCRIBE: [&str; 3] =
    ["ros_discovery_info", "rt/parameter_events", "rt/clock"];

/// Which side of the agent node a participant is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The agent node: subscribes its inputs, publishes its outputs.
    Node,
    /// The robot around it (sensor drivers, the base, an operator console): publishes the node's
    /// inputs and subscribes its outputs.
    Robot,
    /// Only what every ros2-client node needs; topics are added one by one.
    Bare,
}

/// One participant's permissions: its identity (the enclave, which is its certificate's
/// `CN`) and the DDS topics it may publish and subscribe.
#[derive(Debug, Clone, PartialEq)]
pub struct Grant {
    pub enclave: String,
    pub publish: Vec<String>,
    pub subscribe: Vec<String>,
}

/// The agent node's inputs and outputs as fully qualified ROS 2 names, for the robot file.
fn node_topics(ros: &RosConfig) -> (Vec<String>, Vec<String>) {
    let t = &ros.topics;
    let mut inputs: Vec<String> = TopicMap::from_config(ros)
        .entries()
        .iter()
        .map(|(name, _)| name.clone())
        .collect();
    // `/tf` carries the pose only with `pose_source = "tf"`, but tf2 users publish it anyway.
    inputs.push(ros.resolve(&t.tf));
    let outputs = [&t.cmd_vel, &t.value_map, &t.path, &t.decision, &t.status]
        .iter()
        .map(|n| ros.resolve(n))
        .collect();
    (inputs, outputs)
}

impl Grant {
    /// The grant for `role` in the deployment the robot file describes.
    pub fn for_role(role: Role, enclave: &str, ros: &RosConfig) -> Grant {
        let mut g = Grant {
            enclave: enclave.to_string(),
            publish: INFRASTRUCTURE_PUBLISH.map(String::from).to_vec(),
            subscribe: INFRASTRUCTURE_SUBSCRIBE.map(String::from).to_vec(),
        };
        let (inputs, outputs) = node_topics(ros);
        let (publish, subscribe) = match role {
            Role::Node => (outputs, inputs),
            Role::Robot => (inputs, outputs),
            Role::Bare => (Vec::new(), Vec::new()),
        };
        for t in publish {
            g.allow_publish(&t);
        }
        for t in subscribe {
            g.allow_subscribe(&t);
        }
        g
    }

    /// Allows publishing the fully qualified ROS 2 topic `ros_topic`.
    pub fn allow_publish(&mut self, ros_topic: &str) {
        push_unique(&mut self.publish, dds_topic(ros_topic));
    }

    /// Allows subscribing to the fully qualified ROS 2 topic `ros_topic`.
    pub fn allow_subscribe(&mut self, ros_topic: &str) {
        push_unique(&mut self.subscribe, dds_topic(ros_topic));
    }

    /// Withdraws publishing `ros_topic` (a console that may watch but not command, say).
    pub fn deny_publish(&mut self, ros_topic: &str) {
        let t = dds_topic(ros_topic);
        self.publish.retain(|p| *p != t);
    }

    /// The certificate subject this grant applies to (SROS2: `CN=<enclave>`).
    pub fn subject(&self) -> String {
        format!("CN={}", self.enclave)
    }

    /// The permissions document (unsigned XML), valid from `not_before` to `not_after`
    /// (`YYYY-MM-DDThh:mm:ss`, UTC), on every ROS 2 domain.
    pub fn permissions_xml(&self, not_before: &str, not_after: &str) -> String {
        let topics = |ts: &[String]| -> String {
            ts.iter()
                .map(|t| format!("            <topic>{}</topic>\n", xml_escape(t)))
                .collect()
        };
        format!(
            r#"<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-Security/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="{name}">
      <subject_name>{subject}</subject_name>
      <validity>
        <not_before>{not_before}</not_before>
        <not_after>{not_after}</not_after>
      </validity>
      <allow_rule>
        <domains>
          <id_range><min>0</min><max>232</max></id_range>
        </domains>
        <publish>
          <topics>
{publish}          </topics>
        </publish>
        <subscribe>
          <topics>
{subscribe}          </topics>
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
"#,
            name = xml_escape(&self.enclave),
            subject = xml_escape(&self.subject()),
            publish = topics(&self.publish),
            subscribe = topics(&self.subscribe),
        )
    }
}

fn push_unique(v: &mut Vec<String>, t: String) {
    if !v.contains(&t) {
        v.push(t);
    }
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The domain governance (unsigned XML) for every ROS 2 domain: only authenticated participants
/// join, discovery and liveliness are encrypted, every RTPS message is signed, and every topic's
/// reads and writes are access-controlled and its submessages encrypted (AES-GCM).
///
/// SROS2's default governance differs in one field: it also sets `data_protection_kind` to
/// ENCRYPT, a second, end-to-end encryption of the serialized payload inside the (already
/// encrypted) submessage, which only matters where a relay or persistence service forwards data
/// it must not read. We set it to NONE because RustDDS 0.15.1 mis-keys protected payloads: with it
/// on, samples that a reliable writer resends (every latched topic, and reliable topics in one of
/// the two directions) fail AES-GCM authentication at the reader, in one process or two
/// (`hil-tests/tests/ros2_security.rs` shows the rest works; docs/deploy-turtlebot4.md). On the
/// wire nothing changes for an eavesdropper: `metadata_protection_kind` ENCRYPT encrypts the whole
/// DATA submessage, payload included.
pub fn governance_xml() -> String {
    r#"<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>
        <id_range><min>0</min><max>232</max></id_range>
      </domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>NONE</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
"#
    .to_string()
}

/// `YYYY-MM-DDThh:mm:ss` (UTC) for seconds since the Unix epoch (the chat templates' calendar,
/// proleptic Gregorian).
pub fn utc_timestamp(unix_s: i64) -> String {
    instructnav_models::local::template::strftime("%Y-%m-%dT%H:%M:%S", unix_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_node_and_the_robot_mirror_each_other() {
        let mut ros = RosConfig {
            namespace: "/robot1".into(),
            ..Default::default()
        };
        ros.semantics = crate::config::SemanticsSource::Detections;
        let node = Grant::for_role(Role::Node, "/instructnav", &ros);
        let robot = Grant::for_role(Role::Robot, "/robot", &ros);
        for t in [
            "rt/robot1/cmd_vel",
            "rt/robot1/instructnav/decision",
            "rt/robot1/instructnav/status",
        ] {
            assert!(node.publish.iter().any(|p| p == t), "{t}");
            assert!(robot.subscribe.iter().any(|p| p == t), "{t}");
            assert!(!robot.publish.iter().any(|p| p == t), "{t}");
        }
        for t in [
            "rt/robot1/instructnav/instruction",
            "rt/robot1/instructnav/detections",
            "rt/robot1/odom",
            "rt/tf",
            "rt/tf_static",
            "rt/robot1/oakd/stereo/image_raw",
        ] {
            assert!(node.subscribe.iter().any(|p| p == t), "{t}");
            assert!(robot.publish.iter().any(|p| p == t), "{t}");
            assert!(!node.publish.iter().any(|p| p == t), "{t}");
        }
        let mut console = robot.clone();
        console.deny_publish("/robot1/instructnav/instruction");
        assert_eq!(console.publish.len(), robot.publish.len() - 1);
        let xml = node.permissions_xml("2026-01-01T00:00:00", "2036-01-01T00:00:00");
        assert!(xml.contains("<subject_name>CN=/instructnav</subject_name>"));
        assert!(xml.contains("<topic>rt/robot1/cmd_vel</topic>"));
        assert!(xml.contains("<default>DENY</default>"));
    }

    #[test]
    fn timestamps_are_civil_utc() {
        assert_eq!(utc_timestamp(0), "1970-01-01T00:00:00");
        assert_eq!(utc_timestamp(951_782_400), "2000-02-29T00:00:00");
        assert_eq!(utc_timestamp(1_797_638_400 + 3723), "2026-12-19T01:02:03");
        assert_eq!(utc_timestamp(-86_400), "1969-12-31T00:00:00");
    }
}
