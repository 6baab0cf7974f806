//! The topics the agent subscribes to, by kind, and the decoded input of each.

use crate::config::{RosConfig, SemanticsSource};
use crate::io::ros::msgs::{
    CameraInfo, Detection2DArray, Detection3DArray, Image, LabelInfo, Odometry, RosMessage,
    StringMsg, TfMessage,
};

/// What a subscribed topic carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum InputKind {
    Rgb,
    Depth,
    CameraInfo,
    Odom,
    Tf,
    TfStatic,
    Detections,
    Detections3d,
    LabelInfo,
    Labels,
    LabelNames,
    Instruction,
}

impl InputKind {
    /// The ROS 2 type the topic must carry.
    pub fn type_name(self) -> &'static str {
        match self {
            InputKind::Rgb | InputKind::Depth | InputKind::Labels => Image::TYPE,
            InputKind::CameraInfo => CameraInfo::TYPE,
            InputKind::Odom => Odometry::TYPE,
            InputKind::Tf | InputKind::TfStatic => TfMessage::TYPE,
            InputKind::Detections => Detection2DArray::TYPE,
            InputKind::Detections3d => Detection3DArray::TYPE,
            InputKind::LabelInfo => LabelInfo::TYPE,
            InputKind::LabelNames | InputKind::Instruction => StringMsg::TYPE,
        }
    }
}

/// Whether a recorded type name means `want` (`pkg/msg/Type`); also accepts `pkg/Type` and the
/// DDS spelling `pkg::msg::dds_::Type_`, as other tools write them.
pub fn same_type(recorded: &str, want: &str) -> bool {
    let norm = |s: &str| {
        s.replace("::msg::dds_::", "/msg/")
            .trim_end_matches('_')
            .replacen("/msg/", "/", 1)
    };
    norm(recorded) == norm(want)
}

/// Topic → kind, from the robot file's `[ros.topics]`.
#[derive(Debug, Clone)]
pub struct TopicMap {
    entries: Vec<(String, InputKind)>,
}

impl TopicMap {
    pub fn from_config(ros: &RosConfig) -> Self {
        let t = &ros.topics;
        let mut entries = vec![
            (ros.resolve(&t.rgb), InputKind::Rgb),
            (ros.resolve(&t.depth), InputKind::Depth),
            (ros.resolve(&t.camera_info), InputKind::CameraInfo),
            (ros.resolve(&t.instruction), InputKind::Instruction),
        ];
        match ros.pose_source {
            crate::config::PoseSource::Odom => {
                entries.push((ros.resolve(&t.odom), InputKind::Odom))
            }
            crate::config::PoseSource::Tf => entries.push((ros.resolve(&t.tf), InputKind::Tf)),
        }
        entries.push((ros.resolve(&t.tf_static), InputKind::TfStatic));
        match ros.semantics {
            SemanticsSource::Labels => {
                entries.push((ros.resolve(&t.labels), InputKind::Labels));
                entries.push((ros.resolve(&t.label_names), InputKind::LabelNames));
            }
            SemanticsSource::Detections => {
                entries.push((ros.resolve(&t.detections), InputKind::Detections));
                entries.push((ros.resolve(&t.label_info), InputKind::LabelInfo));
            }
            SemanticsSource::Detections3d => {
                entries.push((ros.resolve(&t.detections), InputKind::Detections3d));
                entries.push((ros.resolve(&t.label_info), InputKind::LabelInfo));
            }
            SemanticsSource::None => {}
        }
        TopicMap { entries }
    }

    pub fn kind(&self, topic: &str) -> Option<InputKind> {
        self.entries
            .iter()
            .find(|(t, _)| t == topic)
            .map(|(_, k)| *k)
    }

    pub fn topic(&self, kind: InputKind) -> Option<&str> {
        self.entries
            .iter()
            .find(|(_, k)| *k == kind)
            .map(|(t, _)| t.as_str())
    }

    pub fn entries(&self) -> &[(String, InputKind)] {
        &self.entries
    }
}

/// A decoded input message. (Odometry's two 36-entry covariances make that variant large; an
/// input is moved once from decoder to ingest, so boxing would only add an allocation.)
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Input {
    Rgb(Image),
    Depth(Image),
    CameraInfo(CameraInfo),
    Odom(Odometry),
    Tf(TfMessage),
    TfStatic(TfMessage),
    Detections(Detection2DArray),
    Detections3d(Detection3DArray),
    LabelInfo(LabelInfo),
    Labels(Image),
    LabelNames(StringMsg),
    Instruction(StringMsg),
}

impl Input {
    /// Moves every stamp the message carries by `dt` seconds (its header's, and those of the
    /// transforms or detections inside it), as a recording played again later must.
    pub fn shift_stamps(&mut self, dt: f64) {
        match self {
            Input::Rgb(m) | Input::Depth(m) | Input::Labels(m) => m.header.shift(dt),
            Input::CameraInfo(m) => m.header.shift(dt),
            Input::Odom(m) => m.header.shift(dt),
            Input::Tf(m) | Input::TfStatic(m) => {
                m.transforms.iter_mut().for_each(|t| t.header.shift(dt))
            }
            Input::Detections(m) => {
                m.header.shift(dt);
                m.detections.iter_mut().for_each(|d| d.header.shift(dt));
            }
            Input::Detections3d(m) => {
                m.header.shift(dt);
                m.detections.iter_mut().for_each(|d| d.header.shift(dt));
            }
            Input::LabelInfo(m) => m.header.shift(dt),
            Input::LabelNames(_) | Input::Instruction(_) => {}
        }
    }
}
