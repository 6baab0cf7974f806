//! The ROS 2 interface's parameters (`[ros]` in the robot file): node name, namespace, domain,
//! where pose and semantics come from, frames, deadlines and topic names.

use serde::Deserialize;

/// Where the robot pose comes from.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PoseSource {
    /// `nav_msgs/Odometry` on `topics.odom`.
    Odom,
    /// `odom -> base_link` from `tf2_msgs/TFMessage` on `topics.tf`.
    Tf,
}

/// Where per-pixel semantics come from.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum SemanticsSource {
    /// A `mono16` label image on `topics.labels` (pixel k > 0 = entry k-1 of the JSON list on
    /// `topics.label_names`), registered to depth.
    Labels,
    /// `vision_msgs/Detection2DArray` on `topics.detections`: each box marks the depth pixels
    /// near the object's depth (see `[perception] box_depth_*`).
    Detections,
    /// `vision_msgs/Detection3DArray` on `topics.detections` (depthai-ros spatial detections by
    /// default, see [`Box3d`]): the box as above, the object's depth from its 3D position.
    #[serde(rename = "detections_3d")]
    Detections3d,
    /// No semantics: the map still grows, every decision explores.
    None,
}

/// How a `Detection3D`'s box is given.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum Box3d {
    /// depthai-ros (`SpatialDetectionConverter::toRosVisionMsg`): `bbox.center.position.{x,y}`
    /// and `bbox.size.{x,y}` are the box in image pixels; the best hypothesis's
    /// `pose.pose.position` is the object in the camera frame, metres, `z` along the optical axis.
    #[default]
    ImagePixels,
    /// A metric box in the camera optical frame (`header.frame_id` ending in `optical_frame`):
    /// centre and size in metres, projected through the camera intrinsics to its image box.
    OpticalMetres,
}

/// The ROS 2 interface (`[ros]` in the robot file). Sensor topics are subscribed best-effort and
/// commands published reliable; `ROS_DOMAIN_ID` in the environment overrides `domain_id`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RosConfig {
    pub node_name: String,
    /// Prefix for every relative topic name (e.g. `/robot1` for a namespaced TurtleBot 4).
    pub namespace: String,
    pub domain_id: u16,
    /// Publish `geometry_msgs/TwistStamped` instead of `Twist` on `topics.cmd_vel`.
    pub twist_stamped: bool,
    pub pose_source: PoseSource,
    pub semantics: SemanticsSource,
    pub odom_frame: String,
    pub base_frame: String,
    /// Restrict DDS to the loopback interface (tests, single-machine setups).
    pub only_loopback: bool,
    /// A decision not answered within this many seconds falls back to Explore.
    pub decision_deadline_s: f32,
    /// A depth frame waits at most this long for its semantics (same stamp) before it is used
    /// without them.
    pub sync_tolerance_s: f32,
    /// How `detections_3d` boxes are given.
    pub detections_3d_box: Box3d,
    /// The `[width, height]` of the image the detections' pixel boxes refer to, when it is not
    /// the depth image's (they are scaled to it); unset: the same.
    pub detections_image: Option<[u32; 2]>,
    pub labels: super::classes::LabelsConfig,
    pub topics: TopicsConfig,
    /// DDS Security (`[ros.security]`; the `ROS_SECURITY_*` variables override it).
    pub security: super::security::SecurityConfig,
}

impl Default for RosConfig {
    fn default() -> Self {
        RosConfig {
            node_name: "instructnav".into(),
            namespace: String::new(),
            domain_id: 0,
            twist_stamped: false,
            pose_source: PoseSource::Odom,
            semantics: SemanticsSource::Labels,
            odom_frame: "odom".into(),
            base_frame: "base_link".into(),
            only_loopback: false,
            decision_deadline_s: 10.0,
            sync_tolerance_s: 0.1,
            detections_3d_box: Box3d::default(),
            detections_image: None,
            labels: Default::default(),
            topics: TopicsConfig::default(),
            security: Default::default(),
        }
    }
}

/// Topic names (`[ros.topics]`); a name without a leading `/` is put under `namespace`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TopicsConfig {
    pub rgb: String,
    pub depth: String,
    pub camera_info: String,
    pub odom: String,
    pub tf: String,
    pub tf_static: String,
    pub detections: String,
    pub labels: String,
    pub label_names: String,
    /// The detector's class table (`vision_msgs/LabelInfo`, latched), for numbered class ids.
    pub label_info: String,
    pub instruction: String,
    pub cmd_vel: String,
    pub value_map: String,
    pub path: String,
    pub decision: String,
    /// The navigation state (`std_msgs/String`, JSON `{"state": "navigating" | "stopped",
    /// "instruction": ...}`, latched), published whenever it changes or an instruction starts.
    pub status: String,
}

impl Default for TopicsConfig {
    fn default() -> Self {
        TopicsConfig {
            rgb: "oakd/rgb/preview/image_raw".into(),
            depth: "oakd/stereo/image_raw".into(),
            camera_info: "oakd/rgb/preview/camera_info".into(),
            odom: "odom".into(),
            tf: "/tf".into(),
            tf_static: "/tf_static".into(),
            detections: "instructnav/detections".into(),
            labels: "instructnav/semantic/image".into(),
            label_names: "instructnav/semantic/labels".into(),
            label_info: "instructnav/label_info".into(),
            instruction: "instructnav/instruction".into(),
            cmd_vel: "cmd_vel".into(),
            value_map: "instructnav/value_map".into(),
            path: "instructnav/path".into(),
            decision: "instructnav/decision".into(),
            status: "instructnav/status".into(),
        }
    }
}

impl RosConfig {
    /// The fully qualified name of a configured topic.
    pub fn resolve(&self, topic: &str) -> String {
        if topic.starts_with('/') {
            return topic.to_string();
        }
        let ns = self.namespace.trim_end_matches('/');
        if ns.is_empty() {
            format!("/{topic}")
        } else if ns.starts_with('/') {
            format!("{ns}/{topic}")
        } else {
            format!("/{ns}/{topic}")
        }
    }

    /// The domain id to use: `ROS_DOMAIN_ID` when set and valid (0..=232), else the config's.
    pub fn effective_domain_id(&self) -> u16 {
        self.domain_id_with(std::env::var("ROS_DOMAIN_ID").ok().as_deref())
    }

    /// [`Self::effective_domain_id`] for a given `ROS_DOMAIN_ID` value.
    pub fn domain_id_with(&self, env: Option<&str>) -> u16 {
        env.and_then(|v| v.trim().parse::<u16>().ok())
            .filter(|&d| d <= 232)
            .unwrap_or(self.domain_id)
    }
}

impl crate::params::Params for RosConfig {
    fn validate(&self) -> Result<(), crate::params::ParamError> {
        use crate::params::{count_in_range, in_range};
        count_in_range("domain_id", self.domain_id as usize, 0, 232)?;
        in_range("decision_deadline_s", self.decision_deadline_s, 0.1, 600.0)?;
        in_range("sync_tolerance_s", self.sync_tolerance_s, 0.0, 2.0)?;
        if let Some([w, h]) = self.detections_image {
            count_in_range("detections_image[0]", w as usize, 1, 16_384)?;
            count_in_range("detections_image[1]", h as usize, 1, 16_384)?;
        }
        crate::params::nested("labels", &self.labels)?;
        crate::params::nested("security", &self.security)
    }
}
