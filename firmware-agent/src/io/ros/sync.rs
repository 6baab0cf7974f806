//! From ROS 2 messages to agent inputs: the one place that knows topics, encodings and timing,
//! shared by the ROS 2 node and MCAP replay.
//!
//! - Depth (`16UC1`/`mono16` mm or `32FC1` m) is the frame clock. A depth image is paired with the
//!   semantics (label image or detections) of the same stamp (±1 ms); it waits at most
//!   `ros.sync_tolerance_s` (on the stream's clock) for them and is then used without them.
//! - The pose at a frame's stamp is interpolated from odometry (or `odom → base_link` TF); a frame
//!   with no pose within 0.1 s is dropped.
//! - A frame or pose stamped at or before the last one used (out of order, duplicate) is dropped.
//! - A pose that jumps farther than the robot could move is kept (localisation said so) but
//!   reported, so the caller can re-plan.
//!
//! - Detections (`Detection2DArray`, or `Detection3DArray` with the object's measured depth) have
//!   their class ids resolved through the detector's `LabelInfo` or the robot file's class table
//!   ([`super::classes`]); boxes are scaled from `ros.detections_image` to the depth image and
//!   clipped. A box wholly outside the image, a NaN score or box, a score under the threshold, an
//!   unknown class id: that detection is dropped and counted; a NaN or non-positive measured depth
//!   is left out (the box's own depth statistic is used) and counted. Semantics that no depth
//!   frame claims (stamped far from every one) are dropped and counted.
//!
//! - An instruction longer than [`MAX_INSTRUCTION_BYTES`] is cut to it; label names past what a
//!   `mono16` image can address are dropped, over-long names cut; both counted.
//!
//! Every drop is counted in [`IngestStats`] (and the first of each kind logged with its topic);
//! every rejection is an [`IngestError`] naming the topic.

use super::classes::{ClassTable, Resolved};
use super::decode::{decode, IngestError};
use super::topics::{Input, TopicMap};
use crate::config::{AgentConfig, Box3d, SemanticsSource};
use crate::frame::{DepthView, Detection, Frame, Semantics};
use crate::geom::Pose2;
use crate::io::ros::msgs::{
    Detection2DArray, Detection3DArray, Image, LabelInfo, ObjectHypothesisWithPose,
};
use std::collections::{HashMap, VecDeque};

/// Every pixel of `img` (rows `step` bytes apart, `N` bytes per pixel) through `f`.
fn pixels<T, const N: usize>(img: &Image, step: usize, f: impl Fn(&[u8; N]) -> T) -> Vec<T> {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut out = Vec::with_capacity(w * h);
    for r in 0..h {
        let row = &img.data[r * step..r * step + w * N];
        out.extend(
            row.chunks_exact(N)
                .map(|b| f(b.try_into().expect("chunks of N bytes"))),
        );
    }
    out
}

/// Depth pixels, owned.
#[derive(Debug, Clone, PartialEq)]
pub enum DepthBuf {
    Metres(Vec<f32>),
    Millimetres(Vec<u16>),
}

pub use crate::perception::boxes::OwnedDetection;

#[derive(Debug, Clone, PartialEq)]
enum SemBuf {
    Labels(Vec<u16>),
    Detections(Vec<OwnedDetection>),
}

/// A synchronised frame with its own buffers; [`OwnedFrame::with_view`] lends it to the agent.
#[derive(Debug, Clone, PartialEq)]
pub struct OwnedFrame {
    pub stamp: f64,
    pub pose: Pose2,
    pub width: usize,
    pub height: usize,
    pub depth: DepthBuf,
    pub rgb: Option<Vec<u8>>,
    pub labels: Option<Vec<u16>>,
    pub label_names: Vec<String>,
    pub detections: Vec<OwnedDetection>,
}

impl OwnedFrame {
    /// Calls `f` with a borrowed [`Frame`] over this frame's buffers.
    pub fn with_view<R>(&self, f: impl FnOnce(&Frame) -> R) -> R {
        let names: Vec<&str> = self.label_names.iter().map(String::as_str).collect();
        let dets: Vec<Detection> = self.detections.iter().map(OwnedDetection::view).collect();
        let semantics = match (&self.labels, dets.is_empty()) {
            (Some(ids), _) => Semantics::LabelImage {
                ids,
                labels: &names,
            },
            (None, false) => Semantics::Masks(&dets),
            (None, true) => Semantics::None,
        };
        let frame = Frame {
            stamp: self.stamp,
            pose: self.pose,
            width: self.width,
            height: self.height,
            depth: match &self.depth {
                DepthBuf::Metres(d) => DepthView::Metres(d),
                DepthBuf::Millimetres(d) => DepthView::Millimetres(d),
            },
            rgb: self.rgb.as_deref(),
            semantics,
        };
        f(&frame)
    }
}

/// What one input produced.
#[derive(Debug, Clone, PartialEq)]
pub enum Ingested {
    Pose {
        pose: Pose2,
        stamp: f64,
        /// Farther than the robot could have moved since the previous pose.
        jump: bool,
    },
    Frame(Box<OwnedFrame>),
    Instruction(String),
}

/// Counted events (none is an error; all are logged by the caller's summary).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct IngestStats {
    pub frames: u64,
    pub frames_without_semantics: u64,
    pub frames_without_pose: u64,
    pub frames_out_of_order: u64,
    pub frames_duplicate: u64,
    pub poses: u64,
    pub poses_out_of_order: u64,
    pub poses_duplicate: u64,
    pub pose_jumps: u64,
    pub rejected: u64,
    /// Detections kept (after every check below).
    pub detections: u64,
    /// Box wholly outside the image, or a NaN / infinite box or score.
    pub detections_bad: u64,
    /// Score under `ros.labels.min_score` or the LabelInfo's threshold.
    pub detections_low_score: u64,
    /// A numbered class id that neither the LabelInfo nor the class table holds.
    pub detections_unknown_class: u64,
    /// A class the table ignores (a network's background) or an empty name.
    pub detections_ignored: u64,
    /// More detections in one message than the map's object arena holds.
    pub detections_over_capacity: u64,
    /// A metric 3D box not in an optical frame, or wholly behind the camera.
    pub detections_wrong_frame: u64,
    /// A measured depth that is NaN or not positive (left out; the box's depth statistic is used).
    pub detection_depths_invalid: u64,
    /// Semantics that no depth frame of their stamp claimed.
    pub semantics_unmatched: u64,
    /// LabelInfo messages that changed the class table.
    pub label_info_updates: u64,
    /// Instructions cut to [`MAX_INSTRUCTION_BYTES`].
    pub instructions_truncated: u64,
    /// Label names past the 65 535 a `mono16` label image can address.
    pub label_names_dropped: u64,
}

/// Pose samples kept for interpolation.
const POSE_HISTORY: usize = 256;
/// A frame needs a pose sample within this time of its stamp.
const POSE_TOLERANCE_S: f64 = 0.1;
/// Semantics match a depth frame when their stamps differ by at most this.
const STAMP_MATCH_S: f64 = 1e-3;
/// Semantics messages held while waiting for their depth frame.
const SEM_QUEUE: usize = 4;
/// Longest instruction kept (bytes; cut at a character boundary): an instruction is a sentence or
/// a few, and the whole of it goes into every prompt.
pub const MAX_INSTRUCTION_BYTES: usize = 4096;

/// The camera's pinhole intrinsics (CameraInfo's `K` once one arrives).
#[derive(Debug, Clone, Copy)]
struct Pinhole {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
}

/// The detector's class table from a `LabelInfo`: id → name, and its score threshold.
#[derive(Debug, Clone, PartialEq)]
struct LabelInfoTable {
    names: HashMap<u16, String>,
    threshold: f32,
}

pub struct Ingest {
    width: u32,
    height: u32,
    semantics: SemanticsSource,
    sync_tolerance_s: f64,
    /// Fastest plausible motion, for pose-jump detection.
    max_v: f64,
    max_w: f64,
    topics: TopicMap,
    camera_info: Option<(u32, u32)>,
    poses: VecDeque<(f64, Pose2)>,
    pending: Option<(f64, DepthBuf)>,
    rgb: Option<(f64, Vec<u8>)>,
    sem: VecDeque<(f64, SemBuf)>,
    label_names: Vec<String>,
    last_frame: f64,
    classes: ClassTable,
    min_score: f32,
    label_info: Option<LabelInfoTable>,
    box3d: Box3d,
    /// Detection pixel coordinates → depth pixels.
    det_scale: [f64; 2],
    pinhole: Pinhole,
    max_detections: usize,
    /// Kinds of drop already logged (bit per kind), so each is logged once with its topic.
    warned: u32,
    pub stats: IngestStats,
}

impl Ingest {
    pub fn new(cfg: &AgentConfig) -> Self {
        Ingest {
            width: cfg.camera.width as u32,
            height: cfg.camera.height as u32,
            semantics: cfg.ros.semantics,
            sync_tolerance_s: cfg.ros.sync_tolerance_s as f64,
            max_v: cfg.robot.max_linear_mps as f64 * 1.5 + 0.05,
            max_w: cfg.robot.max_angular_rps as f64 * 1.5 + 0.2,
            topics: TopicMap::from_config(&cfg.ros),
            camera_info: None,
            poses: VecDeque::with_capacity(POSE_HISTORY),
            pending: None,
            rgb: None,
            sem: VecDeque::new(),
            label_names: Vec::new(),
            last_frame: f64::NEG_INFINITY,
            classes: cfg.ros.labels.table.clone(),
            min_score: cfg.ros.labels.min_score,
            label_info: None,
            box3d: cfg.ros.detections_3d_box,
            det_scale: match cfg.ros.detections_image {
                Some([w, h]) => [
                    cfg.camera.width as f64 / w as f64,
                    cfg.camera.height as f64 / h as f64,
                ],
                None => [1.0, 1.0],
            },
            pinhole: Pinhole {
                fx: cfg.camera.fx as f64,
                fy: cfg.camera.fy as f64,
                cx: cfg.camera.cx as f64,
                cy: cfg.camera.cy as f64,
            },
            max_detections: cfg.arena.max_objects,
            warned: 0,
            stats: IngestStats::default(),
        }
    }

    pub fn topics(&self) -> &TopicMap {
        &self.topics
    }

    /// Decodes and handles one serialized message; topics not in the map yield nothing.
    pub fn push_serialized(
        &mut self,
        topic: &str,
        type_name: &str,
        data: &[u8],
    ) -> Result<Vec<Ingested>, IngestError> {
        let Some(kind) = self.topics.kind(topic) else {
            return Ok(Vec::new());
        };
        let input = decode(kind, topic, type_name, data).inspect_err(|_| {
            self.stats.rejected += 1;
        })?;
        self.push(topic, input)
    }

    /// Handles one decoded message from `topic`.
    pub fn push(&mut self, topic: &str, input: Input) -> Result<Vec<Ingested>, IngestError> {
        let mut out = Vec::new();
        let r = self.handle(topic, input, &mut out);
        if r.is_err() {
            self.stats.rejected += 1;
        }
        r.map(|_| out)
    }

    /// Frames still waiting for semantics, used without them (end of a stream).
    pub fn flush(&mut self) -> Vec<Ingested> {
        let mut out = Vec::new();
        if let Some((t, d)) = self.pending.take() {
            self.emit(t, d, None, &mut out);
        }
        out
    }

    fn handle(
        &mut self,
        topic: &str,
        input: Input,
        out: &mut Vec<Ingested>,
    ) -> Result<(), IngestError> {
        match input {
            Input::CameraInfo(ci) => {
                self.check_size(topic, ci.width, ci.height, "the configured camera")?;
                self.camera_info = Some((ci.width, ci.height));
                let k = ci.k;
                if [k[0], k[4], k[2], k[5]].iter().all(|v| v.is_finite())
                    && k[0] > 0.0
                    && k[4] > 0.0
                {
                    self.pinhole = Pinhole {
                        fx: k[0],
                        fy: k[4],
                        cx: k[2],
                        cy: k[5],
                    };
                }
            }
            Input::Odom(o) => {
                let p = &o.pose.pose;
                self.pose(
                    o.header.stamp.secs(),
                    p.position.x,
                    p.position.y,
                    p.orientation.yaw(),
                    p.orientation.is_finite(),
                    out,
                );
            }
            Input::Tf(tf) => {
                for t in &tf.transforms {
                    let tr = &t.transform;
                    // odom -> base_link only; other transforms (camera mounts) are static.
                    if t.child_frame_id
                        .trim_start_matches('/')
                        .ends_with("base_link")
                        || t.child_frame_id.ends_with("base_footprint")
                    {
                        self.pose(
                            t.header.stamp.secs(),
                            tr.translation.x,
                            tr.translation.y,
                            tr.rotation.yaw(),
                            tr.rotation.is_finite(),
                            out,
                        );
                    }
                }
            }
            // The camera mount comes from the robot file's extrinsic (documented in
            // docs/deploy-turtlebot4.md); static TF is accepted and not needed.
            Input::TfStatic(_) => {}
            Input::Instruction(s) => {
                let mut text = s.data;
                if text.len() > MAX_INSTRUCTION_BYTES {
                    let mut end = MAX_INSTRUCTION_BYTES;
                    while !text.is_char_boundary(end) {
                        end -= 1;
                    }
                    text.truncate(end);
                    self.stats.instructions_truncated += 1;
                    self.warn_once(5, topic, "an instruction longer than 4 KiB, cut to 4 KiB");
                }
                out.push(Ingested::Instruction(text));
            }
            Input::LabelNames(s) => {
                let mut names: Vec<String> =
                    serde_json::from_str(&s.data).map_err(|e| IngestError::LabelNames {
                        topic: topic.to_string(),
                        detail: e.to_string(),
                    })?;
                // A label image's values are u16: more names than that can never be used.
                if names.len() > u16::MAX as usize {
                    self.stats.label_names_dropped += (names.len() - u16::MAX as usize) as u64;
                    names.truncate(u16::MAX as usize);
                }
                for n in &mut names {
                    if n.len() > super::classes::MAX_NAME_BYTES {
                        *n = super::classes::normalise(n);
                    }
                }
                self.label_names = names;
            }
            Input::Rgb(img) => {
                let t = img.header.stamp.secs();
                let rgb = self.rgb8(topic, &img)?;
                self.rgb = Some((t, rgb));
                self.flush_stale(t, out);
            }
            Input::Depth(img) => {
                let t = img.header.stamp.secs();
                let depth = self.depth(topic, &img)?;
                self.flush_stale(t, out);
                if let Some((pt, pd)) = self.pending.take() {
                    self.emit(pt, pd, None, out);
                }
                if self.semantics == SemanticsSource::None {
                    self.emit(t, depth, None, out);
                } else if let Some(i) = self.sem_index(t) {
                    let s = self.sem.remove(i).map(|(_, s)| s);
                    self.emit(t, depth, s, out);
                } else {
                    self.pending = Some((t, depth));
                }
            }
            Input::Labels(img) => {
                let t = img.header.stamp.secs();
                let ids = self.mono16(topic, &img)?;
                self.semantic(t, SemBuf::Labels(ids), out);
            }
            Input::Detections(d) => {
                let t = d.header.stamp.secs();
                let dets = self.detections_2d(topic, &d);
                self.semantic(t, SemBuf::Detections(dets), out);
            }
            Input::Detections3d(d) => {
                let t = d.header.stamp.secs();
                let dets = self.detections_3d(topic, &d);
                self.semantic(t, SemBuf::Detections(dets), out);
            }
            Input::LabelInfo(info) => self.label_info(topic, &info),
        }
        Ok(())
    }

    fn sem_index(&self, t: f64) -> Option<usize> {
        self.sem
            .iter()
            .position(|(ts, _)| (ts - t).abs() <= STAMP_MATCH_S)
    }

    fn semantic(&mut self, t: f64, s: SemBuf, out: &mut Vec<Ingested>) {
        if let Some((pt, _)) = &self.pending {
            if (pt - t).abs() <= STAMP_MATCH_S {
                let (pt, pd) = self.pending.take().expect("checked");
                self.emit(pt, pd, Some(s), out);
                return;
            }
        }
        // Semantics ahead of their depth frame wait (a few, newest kept).
        if self.sem.len() >= SEM_QUEUE {
            self.sem.pop_front();
            self.stats.semantics_unmatched += 1;
        }
        self.sem.push_back((t, s));
        self.flush_stale(t, out);
    }

    fn flush_stale(&mut self, now: f64, out: &mut Vec<Ingested>) {
        if let Some((pt, _)) = &self.pending {
            if now - pt > self.sync_tolerance_s {
                let (pt, pd) = self.pending.take().expect("checked");
                self.emit(pt, pd, None, out);
            }
        }
    }

    fn pose(&mut self, t: f64, x: f64, y: f64, yaw: f64, finite: bool, out: &mut Vec<Ingested>) {
        if !(t.is_finite() && x.is_finite() && y.is_finite() && yaw.is_finite() && finite) {
            self.stats.rejected += 1;
            return;
        }
        let pose = Pose2 {
            x: x as f32,
            y: y as f32,
            yaw: yaw as f32,
        };
        let mut jump = false;
        if let Some(&(lt, lp)) = self.poses.back() {
            if t < lt {
                self.stats.poses_out_of_order += 1;
                return;
            }
            if t == lt {
                self.stats.poses_duplicate += 1;
                return;
            }
            let dt = t - lt;
            let d = ((pose.x - lp.x) as f64).hypot((pose.y - lp.y) as f64);
            let dyaw = crate::geom::wrap_angle(pose.yaw - lp.yaw).abs() as f64;
            jump = d > 0.25 + self.max_v * dt || dyaw > 0.5 + self.max_w * dt;
            if jump {
                self.stats.pose_jumps += 1;
            }
        }
        if self.poses.len() == POSE_HISTORY {
            self.poses.pop_front();
        }
        self.poses.push_back((t, pose));
        self.stats.poses += 1;
        out.push(Ingested::Pose {
            pose,
            stamp: t,
            jump,
        });
    }

    /// The pose at `t`: interpolated between the samples around it, or the nearest within
    /// [`POSE_TOLERANCE_S`].
    fn pose_at(&self, t: f64) -> Option<Pose2> {
        let i = self.poses.partition_point(|(pt, _)| *pt < t);
        let after = self.poses.get(i);
        let before = i.checked_sub(1).and_then(|j| self.poses.get(j));
        match (before, after) {
            (Some(&(t0, p0)), Some(&(t1, p1))) if t1 - t0 <= 2.0 * POSE_TOLERANCE_S && t1 > t0 => {
                let a = ((t - t0) / (t1 - t0)) as f32;
                Some(Pose2 {
                    x: p0.x + a * (p1.x - p0.x),
                    y: p0.y + a * (p1.y - p0.y),
                    yaw: p0.yaw + a * crate::geom::wrap_angle(p1.yaw - p0.yaw),
                })
            }
            _ => [before, after]
                .into_iter()
                .flatten()
                .filter(|(pt, _)| (pt - t).abs() <= POSE_TOLERANCE_S)
                .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
                .map(|&(_, p)| p),
        }
    }

    fn emit(&mut self, t: f64, depth: DepthBuf, sem: Option<SemBuf>, out: &mut Vec<Ingested>) {
        if t < self.last_frame {
            self.stats.frames_out_of_order += 1;
            return;
        }
        if t == self.last_frame {
            self.stats.frames_duplicate += 1;
            return;
        }
        let Some(pose) = self.pose_at(t) else {
            self.stats.frames_without_pose += 1;
            return;
        };
        if sem.is_none() && self.semantics != SemanticsSource::None {
            self.stats.frames_without_semantics += 1;
        }
        self.last_frame = t;
        self.stats.frames += 1;
        let rgb = match &self.rgb {
            Some((rt, px)) if (rt - t).abs() <= self.sync_tolerance_s.max(STAMP_MATCH_S) => {
                Some(px.clone())
            }
            _ => None,
        };
        let (labels, detections) = match sem {
            Some(SemBuf::Labels(ids)) => (Some(ids), Vec::new()),
            Some(SemBuf::Detections(d)) => (None, d),
            None => (None, Vec::new()),
        };
        out.push(Ingested::Frame(Box::new(OwnedFrame {
            stamp: t,
            pose,
            width: self.width as usize,
            height: self.height as usize,
            depth,
            rgb,
            label_names: if labels.is_some() {
                self.label_names.clone()
            } else {
                Vec::new()
            },
            labels,
            detections,
        })));
    }

    fn check_size(
        &self,
        topic: &str,
        w: u32,
        h: u32,
        what: &'static str,
    ) -> Result<(), IngestError> {
        if (w, h) != (self.width, self.height) {
            return Err(IngestError::Size {
                topic: topic.to_string(),
                got_w: w,
                got_h: h,
                what,
                want_w: self.width,
                want_h: self.height,
            });
        }
        Ok(())
    }

    /// Checks an image's size (against CameraInfo when one has arrived, and the configured camera)
    /// and its data length; returns the row stride.
    fn geometry(&self, topic: &str, img: &Image, bpp: u32) -> Result<usize, IngestError> {
        if let Some((w, h)) = self.camera_info {
            if (img.width, img.height) != (w, h) {
                return Err(IngestError::Size {
                    topic: topic.to_string(),
                    got_w: img.width,
                    got_h: img.height,
                    what: "CameraInfo",
                    want_w: w,
                    want_h: h,
                });
            }
        }
        self.check_size(topic, img.width, img.height, "the configured camera")?;
        let step = img.step as usize;
        let row = img.width as usize * bpp as usize;
        // At most step × height bytes (sensor_msgs/Image's own size): an image cannot carry an
        // oversized buffer past the camera's dimensions.
        if step < row
            || img.data.len() < step * (img.height as usize - 1) + row
            || img.data.len() > step * img.height as usize
        {
            return Err(IngestError::DataLength {
                topic: topic.to_string(),
                len: img.data.len(),
                width: img.width,
                height: img.height,
                step: img.step,
            });
        }
        Ok(step)
    }

    fn depth(&self, topic: &str, img: &Image) -> Result<DepthBuf, IngestError> {
        match img.encoding.as_str() {
            "16UC1" | "mono16" => Ok(DepthBuf::Millimetres(self.mono16(topic, img)?)),
            "32FC1" => {
                let step = self.geometry(topic, img, 4)?;
                Ok(DepthBuf::Metres(pixels(img, step, |b: &[u8; 4]| {
                    if img.is_bigendian != 0 {
                        f32::from_be_bytes(*b)
                    } else {
                        f32::from_le_bytes(*b)
                    }
                })))
            }
            other => Err(IngestError::Encoding {
                topic: topic.to_string(),
                encoding: other.to_string(),
                expected: "16UC1 (mm), mono16 (mm) or 32FC1 (m)",
            }),
        }
    }

    fn mono16(&self, topic: &str, img: &Image) -> Result<Vec<u16>, IngestError> {
        if !matches!(img.encoding.as_str(), "16UC1" | "mono16") {
            return Err(IngestError::Encoding {
                topic: topic.to_string(),
                encoding: img.encoding.clone(),
                expected: "16UC1 or mono16",
            });
        }
        let step = self.geometry(topic, img, 2)?;
        Ok(pixels(img, step, |b: &[u8; 2]| {
            if img.is_bigendian != 0 {
                u16::from_be_bytes(*b)
            } else {
                u16::from_le_bytes(*b)
            }
        }))
    }

    fn rgb8(&self, topic: &str, img: &Image) -> Result<Vec<u8>, IngestError> {
        let bgr = match img.encoding.as_str() {
            "rgb8" => false,
            "bgr8" => true,
            other => {
                return Err(IngestError::Encoding {
                    topic: topic.to_string(),
                    encoding: other.to_string(),
                    expected: "rgb8 or bgr8",
                })
            }
        };
        let step = self.geometry(topic, img, 3)?;
        let px = pixels(
            img,
            step,
            |c: &[u8; 3]| {
                if bgr {
                    [c[2], c[1], c[0]]
                } else {
                    *c
                }
            },
        );
        Ok(px.into_iter().flatten().collect())
    }

    /// Logs the first drop of kind `bit` (one line per kind and run, naming the topic).
    fn warn_once(&mut self, bit: u32, topic: &str, what: &str) {
        if self.warned & (1 << bit) == 0 {
            self.warned |= 1 << bit;
            tracing::warn!("topic {topic}: {what} (counted in the ingest summary; logged once)");
        }
    }

    /// A new class table from the detector; one with no usable entry is ignored.
    fn label_info(&mut self, topic: &str, info: &LabelInfo) {
        let names: HashMap<u16, String> = info
            .class_map
            .iter()
            .take(super::classes::MAX_CLASSES)
            .map(|c| (c.class_id, super::classes::normalise(&c.class_name)))
            .collect();
        let threshold = if info.threshold.is_finite() {
            info.threshold.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let table = LabelInfoTable { names, threshold };
        if self.label_info.as_ref() == Some(&table) {
            return;
        }
        if self.label_info.is_some() {
            tracing::info!(
                "topic {topic}: the detector's class table changed ({} classes, threshold {})",
                table.names.len(),
                table.threshold
            );
        }
        self.stats.label_info_updates += 1;
        self.label_info = Some(table);
    }

    /// The label of the best finite-scored hypothesis, or `None` (counted) when there is none,
    /// it scores under the threshold or its class is unknown or ignored.
    fn hypothesis<'r>(
        &mut self,
        topic: &str,
        results: &'r [ObjectHypothesisWithPose],
    ) -> Option<(String, f32, &'r ObjectHypothesisWithPose)> {
        let Some(best) = results
            .iter()
            .filter(|r| r.hypothesis.score.is_finite())
            .max_by(|a, b| a.hypothesis.score.total_cmp(&b.hypothesis.score))
        else {
            self.stats.detections_bad += 1;
            self.warn_once(0, topic, "a detection with no finite-scored hypothesis");
            return None;
        };
        let score = best.hypothesis.score as f32;
        let threshold = self
            .label_info
            .as_ref()
            .map_or(self.min_score, |i| i.threshold.max(self.min_score));
        if score < threshold {
            self.stats.detections_low_score += 1;
            return None;
        }
        let mut scratch = String::new();
        let label = match self.classes.resolve(
            &best.hypothesis.class_id,
            self.label_info.as_ref().map(|i| &i.names),
            &mut scratch,
        ) {
            Resolved::Label(l) => l.to_string(),
            Resolved::UnknownId => {
                self.stats.detections_unknown_class += 1;
                let what = format!(
                    "class id {:?} is in no class table (LabelInfo or ros.labels.classes)",
                    best.hypothesis
                        .class_id
                        .chars()
                        .take(32)
                        .collect::<String>()
                );
                self.warn_once(1, topic, &what);
                return None;
            }
            Resolved::Ignored => {
                self.stats.detections_ignored += 1;
                return None;
            }
        };
        Some((label, score, best))
    }

    /// A pixel box (detection image coordinates) on the depth image; counted when unusable.
    fn image_box(
        &mut self,
        topic: &str,
        label: &str,
        score: f32,
        center: [f64; 2],
        size: [f64; 2],
    ) -> Option<OwnedDetection> {
        let [sx, sy] = self.det_scale;
        let d = OwnedDetection::from_box(
            label,
            score,
            [center[0] * sx, center[1] * sy],
            [size[0] * sx, size[1] * sy],
            self.width as usize,
            self.height as usize,
        );
        if d.is_none() {
            self.stats.detections_bad += 1;
            self.warn_once(2, topic, "a detection box outside the image or not finite");
        }
        d
    }

    /// Keeps at most the object arena's worth of detections (the first ones), counting the rest.
    fn capacity<T>(&mut self, topic: &str, all: &[T]) -> usize {
        if all.len() > self.max_detections {
            self.stats.detections_over_capacity += (all.len() - self.max_detections) as u64;
            self.warn_once(
                3,
                topic,
                "more detections in one message than arena.max_objects",
            );
        }
        all.len().min(self.max_detections)
    }

    fn kept(&mut self, dets: Vec<OwnedDetection>) -> Vec<OwnedDetection> {
        self.stats.detections += dets.len() as u64;
        dets
    }

    /// `vision_msgs/Detection2DArray`: each detection's box (pixels, centre and size).
    fn detections_2d(&mut self, topic: &str, d: &Detection2DArray) -> Vec<OwnedDetection> {
        let n = self.capacity(topic, &d.detections);
        let mut out = Vec::with_capacity(n);
        for det in &d.detections[..n] {
            let Some((label, score, _)) = self.hypothesis(topic, &det.results) else {
                continue;
            };
            let b = &det.bbox;
            let center = [b.center.position.x, b.center.position.y];
            out.extend(self.image_box(topic, &label, score, center, [b.size_x, b.size_y]));
        }
        self.kept(out)
    }

    /// `vision_msgs/Detection3DArray`, its boxes as [`Box3d`] says, with the measured depth.
    fn detections_3d(&mut self, topic: &str, d: &Detection3DArray) -> Vec<OwnedDetection> {
        let n = self.capacity(topic, &d.detections);
        let mut out = Vec::with_capacity(n);
        let optical = d.header.frame_id.ends_with("optical_frame");
        for det in &d.detections[..n] {
            let Some((label, score, best)) = self.hypothesis(topic, &det.results) else {
                continue;
            };
            let (center, size, z) = match self.box3d {
                Box3d::ImagePixels => {
                    let b = &det.bbox;
                    let p = best.pose.pose.position;
                    (
                        [b.center.position.x, b.center.position.y],
                        [b.size.x, b.size.y],
                        p.z,
                    )
                }
                Box3d::OpticalMetres => {
                    let projected = optical.then(|| project_box(&self.pinhole, det)).flatten();
                    let Some((center, size)) = projected else {
                        self.stats.detections_wrong_frame += 1;
                        let what = format!(
                            "a metric 3D box in frame {:?} (not an optical frame) or behind the camera",
                            d.header.frame_id.chars().take(64).collect::<String>()
                        );
                        self.warn_once(4, topic, &what);
                        continue;
                    };
                    (center, size, det.bbox.center.position.z)
                }
            };
            let Some(b) = self.image_box(topic, &label, score, center, size) else {
                continue;
            };
            let b = b.with_depth(z);
            if b.depth_m.is_none() {
                self.stats.detection_depths_invalid += 1;
            }
            out.push(b);
        }
        self.kept(out)
    }
}

/// The image box (centre, size; pixels) of a metric box in the optical frame: the bounds of its
/// corners' projections, the corners in front of the camera (z ≥ 5 cm) only; `None` when none
/// is, or a value is not finite.
fn project_box(
    k: &Pinhole,
    det: &crate::io::ros::msgs::Detection3D,
) -> Option<([f64; 2], [f64; 2])> {
    let b = &det.bbox;
    let (c, s) = (b.center.position, b.size);
    let q = b.center.orientation;
    if ![c.x, c.y, c.z, s.x, s.y, s.z].iter().all(|v| v.is_finite()) || !q.is_finite() {
        return None;
    }
    // Rotation of the quaternion (normalised; zero quaternion: identity).
    let n = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    let (x, y, z, w) = if n > 0.0 {
        (q.x / n, q.y / n, q.z / n, q.w / n)
    } else {
        (0.0, 0.0, 0.0, 1.0)
    };
    let rot = |v: [f64; 3]| {
        [
            (1.0 - 2.0 * (y * y + z * z)) * v[0]
                + 2.0 * (x * y - z * w) * v[1]
                + 2.0 * (x * z + y * w) * v[2],
            2.0 * (x * y + z * w) * v[0]
                + (1.0 - 2.0 * (x * x + z * z)) * v[1]
                + 2.0 * (y * z - x * w) * v[2],
            2.0 * (x * z - y * w) * v[0]
                + 2.0 * (y * z + x * w) * v[1]
                + (1.0 - 2.0 * (x * x + y * y)) * v[2],
        ]
    };
    let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for corner in 0..8 {
        let sign = |bit: usize| if corner & bit != 0 { 0.5 } else { -0.5 };
        let r = rot([s.x * sign(1), s.y * sign(2), s.z * sign(4)]);
        let p = [c.x + r[0], c.y + r[1], c.z + r[2]];
        if p[2] < 0.05 {
            continue;
        }
        let (u, v) = (k.fx * p[0] / p[2] + k.cx, k.fy * p[1] / p[2] + k.cy);
        (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
    }
    (u1 >= u0).then(|| ([(u0 + u1) / 2.0, (v0 + v1) / 2.0], [u1 - u0, v1 - v0]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SemanticsSource;
    use crate::io::ros::msgs::{Header, Image, Odometry, StringMsg};

    fn cfg(semantics: SemanticsSource) -> AgentConfig {
        let mut c = AgentConfig::embedded();
        c.camera.width = 4;
        c.camera.height = 3;
        c.ros.semantics = semantics;
        c
    }

    fn topic(c: &AgentConfig, t: &str) -> String {
        c.ros.resolve(t)
    }

    /// A 4 x 3 `16UC1` depth image of 1 m, or a `mono16` label image of label 1.
    fn image(t: f64, encoding: &str, value: u16) -> Image {
        Image {
            header: Header::new(t, "oakd"),
            height: 3,
            width: 4,
            encoding: encoding.into(),
            is_bigendian: 0,
            step: 8,
            data: value.to_le_bytes().repeat(12),
        }
    }

    fn odom(t: f64, x: f64) -> Odometry {
        let mut o = Odometry {
            header: Header::new(t, "odom"),
            child_frame_id: "base_link".into(),
            ..Default::default()
        };
        o.pose.pose.position.x = x;
        o
    }

    fn frames(items: Vec<Ingested>) -> Vec<OwnedFrame> {
        items
            .into_iter()
            .filter_map(|i| match i {
                Ingested::Frame(f) => Some(*f),
                _ => None,
            })
            .collect()
    }

    /// The pose at a frame's stamp is interpolated between the odometry samples around it; a
    /// frame with no pose within 0.1 s is dropped and counted.
    #[test]
    fn the_pose_of_a_frame_is_interpolated_from_odometry() {
        let c = cfg(SemanticsSource::None);
        let (d, o) = (
            topic(&c, &c.ros.topics.depth),
            topic(&c, &c.ros.topics.odom),
        );
        let mut ing = Ingest::new(&c);
        ing.push(&o, Input::Odom(odom(10.0, 0.0))).unwrap();
        ing.push(&o, Input::Odom(odom(10.1, 0.05))).unwrap();
        let got = frames(
            ing.push(&d, Input::Depth(image(10.06, "16UC1", 1000)))
                .unwrap(),
        );
        assert_eq!(got.len(), 1);
        assert!((got[0].pose.x - 0.03).abs() < 1e-4, "{:?}", got[0].pose);
        // 0.5 s after the last pose: no pose for it.
        let late = frames(
            ing.push(&d, Input::Depth(image(10.6, "16UC1", 1000)))
                .unwrap(),
        );
        assert!(late.is_empty());
        assert_eq!(ing.stats.frames_without_pose, 1);
    }

    /// Depth is paired with the label image of its stamp (±1 ms), whichever comes first; a depth
    /// image whose semantics never come is used without them once the stream is past the sync
    /// tolerance, and counted.
    #[test]
    fn depth_pairs_with_the_semantics_of_its_stamp() {
        let c = cfg(SemanticsSource::Labels);
        let t = |name: &str| topic(&c, name);
        let (d, l, n, o) = (
            t(&c.ros.topics.depth),
            t(&c.ros.topics.labels),
            t(&c.ros.topics.label_names),
            t(&c.ros.topics.odom),
        );
        let mut ing = Ingest::new(&c);
        let names = StringMsg {
            data: "[\"sofa\"]".into(),
        };
        ing.push(&n, Input::LabelNames(names)).unwrap();
        for k in 0..=20 {
            ing.push(&o, Input::Odom(odom(20.0 + k as f64 * 0.1, 0.0)))
                .unwrap();
        }
        // Labels first, depth 0.5 ms later: one frame, with the labels.
        assert!(frames(
            ing.push(&l, Input::Labels(image(20.2, "mono16", 1)))
                .unwrap()
        )
        .is_empty());
        let got = frames(
            ing.push(&d, Input::Depth(image(20.2005, "16UC1", 1000)))
                .unwrap(),
        );
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].labels.as_deref(), Some(&[1u16; 12][..]));
        assert_eq!(got[0].label_names, ["sofa"]);
        // Depth whose labels never come: held, then used without them when the stream moves on.
        assert!(frames(
            ing.push(&d, Input::Depth(image(20.5, "16UC1", 1000)))
                .unwrap()
        )
        .is_empty());
        let later = 20.5 + c.ros.sync_tolerance_s as f64 + 0.05;
        let got = frames(
            ing.push(&d, Input::Depth(image(later, "16UC1", 1000)))
                .unwrap(),
        );
        assert_eq!(got.len(), 1, "the held frame is released");
        assert!(got[0].labels.is_none());
        assert_eq!(ing.stats.frames_without_semantics, 1);
    }

    fn hyp(class_id: &str, score: f64, z: f64) -> ObjectHypothesisWithPose {
        let mut h = ObjectHypothesisWithPose::default();
        h.hypothesis.class_id = class_id.into();
        h.hypothesis.score = score;
        h.pose.pose.position.z = z;
        h
    }

    /// A 100 x 80 camera (fx = fy = 50, centre (50, 40)) with detections on `semantics`.
    fn det_cfg(semantics: SemanticsSource) -> AgentConfig {
        let mut c = AgentConfig::embedded();
        (c.camera.width, c.camera.height) = (100, 80);
        (c.camera.fx, c.camera.fy, c.camera.cx, c.camera.cy) = (50.0, 50.0, 50.0, 40.0);
        c.ros.semantics = semantics;
        c
    }

    /// depthai-ros boxes are in the NN input's pixels (scaled to the depth image) with the
    /// object's depth from the hypothesis; a metric box in the optical frame is projected.
    #[test]
    fn detection_3d_boxes_in_pixels_or_metres() {
        use crate::io::ros::msgs::{Detection3D, Detection3DArray};
        let mut c = det_cfg(SemanticsSource::Detections3d);
        c.ros.detections_image = Some([200, 200]);
        let mut ing = Ingest::new(&c);
        let mut d = Detection3D::default();
        d.results.push(hyp("56", 0.8, 2.5));
        d.bbox.center.position.x = 100.0;
        d.bbox.center.position.y = 100.0;
        d.bbox.size.x = 40.0;
        d.bbox.size.y = 20.0;
        let a = Detection3DArray {
            header: Header::new(1.0, "oakd_rgb_camera_optical_frame"),
            detections: vec![d.clone()],
        };
        let got = ing.detections_3d("/det", &a);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].label, "chair");
        // x by 100/200, y by 80/200: centre (50, 40), size 20 x 8.
        assert_eq!(got[0].bbox, [40, 36, 60, 44]);
        assert_eq!(got[0].depth_m, Some(2.5));

        c.ros.detections_3d_box = Box3d::OpticalMetres;
        c.ros.detections_image = None;
        let mut ing = Ingest::new(&c);
        let mut m = Detection3D::default();
        m.results.push(hyp("couch", 0.9, 0.0));
        // A 1 m cube 2 m ahead, centred: its near face spans ±0.5 m at 1.5 m → ±16.7 px.
        m.bbox.center.position.z = 2.0;
        m.bbox.size.x = 1.0;
        m.bbox.size.y = 1.0;
        m.bbox.size.z = 1.0;
        let mut a = Detection3DArray {
            header: Header::new(1.0, "camera_optical_frame"),
            detections: vec![m],
        };
        let got = ing.detections_3d("/det", &a);
        assert_eq!(got[0].label, "sofa");
        assert_eq!(got[0].bbox, [33, 23, 67, 57]);
        assert_eq!(got[0].depth_m, Some(2.0));
        // Not an optical frame, or behind the camera: dropped and counted.
        a.header.frame_id = "base_link".into();
        assert!(ing.detections_3d("/det", &a).is_empty());
        a.header.frame_id = "camera_optical_frame".into();
        a.detections[0].bbox.center.position.z = -3.0;
        assert!(ing.detections_3d("/det", &a).is_empty());
        assert_eq!(ing.stats.detections_wrong_frame, 2);
    }

    /// Semantics no depth frame claims are counted when they leave the queue; a threshold drops
    /// low scores; a message with more boxes than the object arena keeps the arena's worth.
    #[test]
    fn unmatched_low_scored_and_excess_detections_are_counted() {
        use crate::io::ros::msgs::{Detection2D, Detection2DArray};
        let mut c = det_cfg(SemanticsSource::Detections);
        c.ros.labels.min_score = 0.5;
        c.arena.max_objects = 3;
        let topic = c.ros.resolve(&c.ros.topics.detections);
        let mut ing = Ingest::new(&c);
        let box_of = |score: f64| {
            let mut d = Detection2D::default();
            d.results.push(hyp("chair", score, 0.0));
            d.bbox.center.position.x = 10.0;
            d.bbox.center.position.y = 10.0;
            (d.bbox.size_x, d.bbox.size_y) = (4.0, 4.0);
            d
        };
        for k in 0..(SEM_QUEUE + 2) {
            let a = Detection2DArray {
                header: Header::new(1.0 + k as f64, "cam"),
                detections: vec![
                    box_of(0.9),
                    box_of(0.2),
                    box_of(0.9),
                    box_of(0.9),
                    box_of(0.9),
                ],
            };
            ing.push(&topic, Input::Detections(a)).unwrap();
        }
        assert_eq!(ing.stats.semantics_unmatched, 2);
        // 5 boxes, 3 looked at (arena), 1 of them under the threshold.
        assert_eq!(
            ing.stats.detections_over_capacity,
            2 * (SEM_QUEUE as u64 + 2)
        );
        assert_eq!(ing.stats.detections_low_score, SEM_QUEUE as u64 + 2);
        assert_eq!(ing.stats.detections, 2 * (SEM_QUEUE as u64 + 2));
    }

    /// An image's buffer must fit its dimensions both ways: one too short or longer than
    /// step × height is refused, naming the topic.
    #[test]
    fn image_buffers_that_do_not_match_their_dimensions_are_refused() {
        let c = cfg(SemanticsSource::Labels);
        let mut ing = Ingest::new(&c);
        let t = topic(&c, &c.ros.topics.depth);
        for len in [23, 25, 1 << 20] {
            let mut img = image(0.0, "16UC1", 1000);
            img.data.resize(len, 0);
            let e = ing.push(&t, Input::Depth(img)).unwrap_err().to_string();
            assert!(
                e.contains(&t) && e.contains(&format!("{len} data bytes")),
                "{e}"
            );
        }
        assert!(ing
            .push(&t, Input::Depth(image(0.0, "16UC1", 1000)))
            .is_ok());
    }

    /// A huge instruction is cut (at a character boundary) and counted, a huge label list capped.
    #[test]
    fn oversized_instructions_and_label_lists_are_capped() {
        let c = cfg(SemanticsSource::Labels);
        let mut ing = Ingest::new(&c);
        let t = c.ros.resolve(&c.ros.topics.instruction);
        let long = "é".repeat(MAX_INSTRUCTION_BYTES); // 2 bytes each
        let got = ing
            .push(&t, Input::Instruction(StringMsg { data: long }))
            .unwrap();
        let Ingested::Instruction(text) = &got[0] else {
            panic!("{got:?}")
        };
        assert!(text.len() <= MAX_INSTRUCTION_BYTES && text.chars().all(|ch| ch == 'é'));
        assert_eq!(ing.stats.instructions_truncated, 1);
        let short = ing
            .push(
                &t,
                Input::Instruction(StringMsg {
                    data: "find the sofa".into(),
                }),
            )
            .unwrap();
        assert_eq!(short, [Ingested::Instruction("find the sofa".into())]);
        let n = c.ros.resolve(&c.ros.topics.label_names);
        let names: Vec<String> = (0..70_000).map(|k| format!("x{k}")).collect();
        let data = serde_json::to_string(&names).unwrap();
        ing.push(&n, Input::LabelNames(StringMsg { data })).unwrap();
        assert_eq!(ing.label_names.len(), u16::MAX as usize);
        assert_eq!(ing.stats.label_names_dropped, 70_000 - u16::MAX as u64);
    }
}
