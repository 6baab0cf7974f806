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
//! Every drop is counted in [`IngestStats`]; every rejection is an [`IngestError`] naming the topic.

use super::decode::{decode, IngestError};
use super::topics::{Input, TopicMap};
use crate::config::{AgentConfig, SemanticsSource};
use crate::frame::{DepthView, Detection, Frame, Semantics};
use crate::geom::Pose2;
use crate::io::ros::msgs::{Detection2DArray, Image};
use std::collections::VecDeque;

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
}

/// Pose samples kept for interpolation.
const POSE_HISTORY: usize = 256;
/// A frame needs a pose sample within this time of its stamp.
const POSE_TOLERANCE_S: f64 = 0.1;
/// Semantics match a depth frame when their stamps differ by at most this.
const STAMP_MATCH_S: f64 = 1e-3;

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
            Input::Instruction(s) => out.push(Ingested::Instruction(s.data)),
            Input::LabelNames(s) => {
                self.label_names =
                    serde_json::from_str(&s.data).map_err(|e| IngestError::LabelNames {
                        topic: topic.to_string(),
                        detail: e.to_string(),
                    })?;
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
                let dets = self.detections(&d);
                self.semantic(t, SemBuf::Detections(dets), out);
            }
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
        if self.sem.len() >= 4 {
            self.sem.pop_front();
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
        if step < row || img.data.len() < step * (img.height as usize - 1) + row {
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

    /// Each detection's box (pixels, centre and size) becomes a full-box mask.
    fn detections(&self, d: &Detection2DArray) -> Vec<OwnedDetection> {
        d.detections
            .iter()
            .filter_map(|det| {
                let best = det
                    .results
                    .iter()
                    .max_by(|a, b| a.hypothesis.score.total_cmp(&b.hypothesis.score))?;
                let b = &det.bbox;
                OwnedDetection::from_box(
                    &best.hypothesis.class_id,
                    best.hypothesis.score as f32,
                    [b.center.position.x, b.center.position.y],
                    [b.size_x, b.size_y],
                    self.width as usize,
                    self.height as usize,
                )
            })
            .collect()
    }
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
}
