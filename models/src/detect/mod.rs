//! Object detection on the CPU for robots without an on-camera detector: a YOLOv8-family network
//! on candle (`yolo`), letterbox preprocessing (`letterbox`), and the box decode and NMS
//! (`decode`).
//!
//! [`YoloDetector::detect`] takes an RGB image of any size and returns boxes in its pixels with a
//! class index and a score; class names come from the caller's class table (the agent's
//! `[ros.labels] classes`: COCO's 80 for the stock YOLOv8 checkpoints).

pub mod decode;
pub mod letterbox;
pub mod yolo;

pub use decode::{nms, Detection};
pub use yolo::{YoloConfig, YoloDetector};

/// A detector could not be loaded or run; each names the file or the tensor involved.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    #[error("detector weights {file}: {detail}")]
    Weights { file: String, detail: String },
    #[error("detector: {0}")]
    Run(String),
    #[error("detector input: {0}")]
    Input(String),
}

impl From<candle_core::Error> for DetectError {
    fn from(e: candle_core::Error) -> Self {
        DetectError::Run(e.to_string())
    }
}
