//! One serialized message of a topic into an [`Input`]: the type check, CDR, and the camera from
//! `CameraInfo`. Every rejection is an [`IngestError`] naming the topic.

use super::topics::{same_type, Input, InputKind};
use crate::config::AgentConfig;
use crate::io::ros::cdr;
use crate::io::ros::msgs::{CameraInfo, RosMessage};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IngestError {
    #[error("topic {topic}: message type {got} is not supported here (expected {want})")]
    WrongType {
        topic: String,
        got: String,
        want: &'static str,
    },
    #[error("topic {topic}: cannot decode {type_name}: {detail}")]
    Decode {
        topic: String,
        type_name: &'static str,
        detail: String,
    },
    #[error("topic {topic}: unsupported encoding `{encoding}` (expected {expected})")]
    Encoding {
        topic: String,
        encoding: String,
        expected: &'static str,
    },
    #[error("topic {topic}: image is {got_w}x{got_h} but {what} is {want_w}x{want_h}")]
    Size {
        topic: String,
        got_w: u32,
        got_h: u32,
        what: &'static str,
        want_w: u32,
        want_h: u32,
    },
    #[error("topic {topic}: {len} data bytes do not match {width}x{height} pixels at step {step} (at most step x height)")]
    DataLength {
        topic: String,
        len: usize,
        width: u32,
        height: u32,
        step: u32,
    },
    #[error("topic {topic}: label names are not a JSON list of strings: {detail}")]
    LabelNames { topic: String, detail: String },
}

/// The robot file's camera replaced by a `CameraInfo` (size and pinhole intrinsics `K`); the
/// extrinsic and depth range stay. Errors name the topic.
pub fn apply_camera_info(
    cfg: &AgentConfig,
    topic: &str,
    info: &CameraInfo,
) -> Result<AgentConfig, String> {
    let k = info.k;
    let ok = info.width > 0
        && info.height > 0
        && k[0].is_finite()
        && k[0] > 0.0
        && k[4].is_finite()
        && k[4] > 0.0
        && k[2].is_finite()
        && k[5].is_finite();
    if !ok {
        return Err(format!(
            "topic {topic}: CameraInfo {}x{} with K = {k:?} is not a usable pinhole camera",
            info.width, info.height
        ));
    }
    let mut c = cfg.clone();
    c.camera.width = info.width as usize;
    c.camera.height = info.height as usize;
    c.camera.fx = k[0] as f32;
    c.camera.fy = k[4] as f32;
    c.camera.cx = k[2] as f32;
    c.camera.cy = k[5] as f32;
    c.validate().map_err(|e| format!("topic {topic}: {e}"))?;
    Ok(c)
}

/// Decodes a serialized message of `kind` recorded with `type_name`.
pub fn decode(
    kind: InputKind,
    topic: &str,
    type_name: &str,
    data: &[u8],
) -> Result<Input, IngestError> {
    let want = kind.type_name();
    if !same_type(type_name, want) {
        return Err(IngestError::WrongType {
            topic: topic.to_string(),
            got: type_name.to_string(),
            want,
        });
    }
    fn de<M: RosMessage>(topic: &str, data: &[u8]) -> Result<M, IngestError> {
        cdr::decode(data).map_err(|e| IngestError::Decode {
            topic: topic.to_string(),
            type_name: M::TYPE,
            detail: e.to_string(),
        })
    }
    Ok(match kind {
        InputKind::Rgb => Input::Rgb(de(topic, data)?),
        InputKind::Depth => Input::Depth(de(topic, data)?),
        InputKind::CameraInfo => Input::CameraInfo(de(topic, data)?),
        InputKind::Odom => Input::Odom(de(topic, data)?),
        InputKind::Tf => Input::Tf(de(topic, data)?),
        InputKind::TfStatic => Input::TfStatic(de(topic, data)?),
        InputKind::Detections => Input::Detections(de(topic, data)?),
        InputKind::Detections3d => Input::Detections3d(de(topic, data)?),
        InputKind::LabelInfo => Input::LabelInfo(de(topic, data)?),
        InputKind::Labels => Input::Labels(de(topic, data)?),
        InputKind::LabelNames => Input::LabelNames(de(topic, data)?),
        InputKind::Instruction => Input::Instruction(de(topic, data)?),
    })
}
