//! The CPU detector (`instructnav_models::detect`, YOLOv8 on candle) as a source of
//! `vision_msgs/Detection2DArray`, for robots whose camera runs no detector: every RGB image
//! becomes a detections message with the image's stamp and frame, class ids as the model's
//! class numbers (the robot file's `[ros.labels] classes` names them, COCO for stock YOLOv8
//! checkpoints), boxes in the image's pixels. The agent then reads them with
//! `[ros] semantics = "detections"`.
//!
//! [`annotate`] adds them to a recording (`instructnav detect`): every message is copied, and
//! after each image on the RGB topic its detections are written on the detections topic at the
//! same log time, so a replay pairs them with that frame's depth.

use crate::io::mcap::bag::{Bag, BagError, BagItem, BagWriter};
use crate::io::ros::cdr;
use crate::io::ros::msgs::{Detection2D, Detection2DArray, Image};
use instructnav_models::detect::{Detection, YoloDetector};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum DetectIoError {
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error("{file}: {detail}")]
    Message { file: String, detail: String },
    #[error(transparent)]
    Detector(#[from] instructnav_models::detect::DetectError),
}

/// The RGB pixels of an `rgb8` / `bgr8` image (rows `step` apart), or why not.
pub fn rgb_pixels(img: &Image) -> Result<Vec<u8>, String> {
    let bgr = match img.encoding.as_str() {
        "rgb8" => false,
        "bgr8" => true,
        other => return Err(format!("encoding `{other}` (expected rgb8 or bgr8)")),
    };
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    if w == 0 || h == 0 || step < w * 3 || img.data.len() < step * (h - 1) + w * 3 {
        return Err(format!(
            "{} data bytes do not hold {w}x{h} pixels at step {step}",
            img.data.len()
        ));
    }
    let mut out = Vec::with_capacity(w * h * 3);
    for r in 0..h {
        for p in img.data[r * step..r * step + w * 3].chunks_exact(3) {
            if bgr {
                out.extend([p[2], p[1], p[0]]);
            } else {
                out.extend_from_slice(p);
            }
        }
    }
    Ok(out)
}

/// `dets` of `img` as the message a detector node publishes for it.
pub fn to_message(img: &Image, dets: &[Detection]) -> Detection2DArray {
    Detection2DArray {
        header: img.header.clone(),
        detections: dets
            .iter()
            .map(|d| {
                let b = d.bbox.map(|v| v as f64);
                Detection2D::from_box(img.header.clone(), d.class.to_string(), d.score as f64, b)
            })
            .collect(),
    }
}

/// What [`annotate`] did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct AnnotateSummary {
    pub messages: u64,
    pub images: u64,
    /// Images that could not be read (encoding, size), each logged with its reason.
    pub images_skipped: u64,
    pub detections: u64,
    /// Median detector time per image, milliseconds.
    pub ms_per_image_median: f64,
}

/// Copies `input` to `output` with the detections of every image on `rgb_topic` added on
/// `detections_topic`; `progress` is called after each image with (images done, messages read).
pub fn annotate(
    input: &Path,
    output: &Path,
    rgb_topic: &str,
    detections_topic: &str,
    det: &YoloDetector,
    mut progress: impl FnMut(u64, u64),
) -> Result<AnnotateSummary, DetectIoError> {
    let bag = Bag::open(input)?;
    let mut w = BagWriter::create(output)?;
    let mut s = AnnotateSummary::default();
    let mut times = Vec::new();
    for item in bag.reader() {
        let BagItem::Message(m) = item else {
            continue;
        };
        s.messages += 1;
        w.write_message(&m)?;
        if m.topic() != rgb_topic {
            continue;
        }
        let img: Image = match cdr::decode(&m.data) {
            Ok(i) => i,
            Err(e) => {
                s.images_skipped += 1;
                tracing::warn!(
                    "{}: {rgb_topic}: cannot decode an image: {e}",
                    input.display()
                );
                continue;
            }
        };
        let rgb = match rgb_pixels(&img) {
            Ok(p) => p,
            Err(e) => {
                s.images_skipped += 1;
                tracing::warn!("{}: {rgb_topic}: {e}", input.display());
                continue;
            }
        };
        let t0 = std::time::Instant::now();
        let dets = det.detect(&rgb, img.width as usize, img.height as usize)?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        s.images += 1;
        s.detections += dets.len() as u64;
        w.write(detections_topic, m.log_time, &to_message(&img, &dets))?;
        progress(s.images, s.messages);
    }
    w.finish()?;
    times.sort_by(f64::total_cmp);
    s.ms_per_image_median = times.get(times.len() / 2).copied().unwrap_or(0.0);
    if s.images == 0 {
        return Err(DetectIoError::Message {
            file: input.display().to_string(),
            detail: format!("no image on {rgb_topic} (the robot file's rgb topic)"),
        });
    }
    Ok(s)
}
