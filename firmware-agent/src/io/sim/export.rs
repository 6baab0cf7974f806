//! Simulated episodes exported as the MCAP a TurtleBot 4 would record (`sim run --record`), on the
//! topics of the robot file: the instruction, `CameraInfo`, RGB (`rgb8`), depth (`16UC1` mm, as the
//! OAK-D publishes it), the semantics the robot file's `[ros] semantics` names, odometry, TF
//! (`odom → base_link` and the static camera mount), and the policy's `cmd_vel`.
//!
//! Semantics: `labels` writes the instance label image (`mono16`) with its label list;
//! `detections` a `Detection2DArray` with class names; `detections_3d` a `Detection3DArray` laid out
//! as depthai-ros's spatial detections (the OAK-D's on-camera YOLO): class ids through the robot
//! file's class table (`[ros.labels] classes`, COCO by default; an object no class of the table is
//! goes unseen, as on the robot), pixel boxes, and the object's position in the optical frame
//! from the mean depth of the box's central half (depthai's `bbox_scale_factor` 0.5). Boxes come
//! from the simulator's detector when the run uses it, else from the true instances.
//!
//! Frames are written on the simulator's camera ticks (`[camera] rate_hz` on the continuous
//! robot, every action on the discrete one); odometry and TF every step.
//! Stamps start at [`CLOCK_BASE_S`] so no message has the "unset" time 0.
//!
//! The messages go to a [`MessageSink`]: an MCAP file, or DDS publishers (`sim serve`, where the
//! simulator is the robot a ROS 2 node drives).

use crate::config::{AgentConfig, RosConfig, SemanticsSource};
use crate::io::mcap::bag::{BagError, BagWriter};
use crate::io::ros::msgs::*;
use instructnav_sim::policy::Command;
use instructnav_sim::render::Frame as SimFrame;
use instructnav_sim::robot::RobotState;
use instructnav_sim::runner::StepObserver;
use instructnav_sim::{Episode, House, SimConfig};

/// Recording clock at the first step, seconds (2025-12-06T05:46:40Z): a plausible ROS time.
pub const CLOCK_BASE_S: f64 = 1_765_000_000.0;

/// Where exported messages go.
pub trait MessageSink {
    type Error: std::fmt::Display;
    fn put<M: RosMessage + Clone + 'static>(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        m: &M,
    ) -> Result<(), Self::Error>;
}

impl MessageSink for BagWriter {
    type Error = BagError;
    fn put<M: RosMessage + Clone + 'static>(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        m: &M,
    ) -> Result<(), BagError> {
        self.write(topic, log_time_ns, m)
    }
}

pub struct SimRecorder<'a, S: MessageSink = BagWriter> {
    sink: S,
    ros: RosConfig,
    agent: AgentConfig,
    sim: &'a SimConfig,
    /// The label image's label list, as JSON and as names.
    labels: String,
    label_list: Vec<String>,
    pub rgb: bool,
    /// Also write the policy's commands on `cmd_vel` (a recording; not when serving over DDS,
    /// where the commands come from the node).
    pub commands: bool,
    step: usize,
    last: Option<(f64, RobotState)>,
    /// The first write error; recording stops there and the run reports it.
    pub error: Option<S::Error>,
    /// Stamps are `base_s` + simulated time ([`CLOCK_BASE_S`] unless set).
    pub base_s: f64,
}

impl SimRecorder<'_, BagWriter> {
    pub fn finish(self) -> Result<(), BagError> {
        if let Some(e) = self.error {
            return Err(e);
        }
        self.sink.finish()
    }
}

impl<'a, S: MessageSink> SimRecorder<'a, S> {
    pub fn new(sink: S, agent: &AgentConfig, sim: &'a SimConfig, house: &House) -> Self {
        let label_list: Vec<String> = instructnav_sim::render::instance_labels(house)
            .iter()
            .map(|l| l.to_string())
            .collect();
        let labels = serde_json::to_string(&label_list).expect("labels serialise");
        SimRecorder {
            sink,
            ros: agent.ros.clone(),
            agent: agent.clone(),
            sim,
            labels,
            label_list,
            rgb: true,
            commands: true,
            step: 0,
            last: None,
            error: None,
            base_s: CLOCK_BASE_S,
        }
    }

    fn topic(&self, t: &str) -> String {
        self.ros.resolve(t)
    }

    fn write_start(&mut self, ep: &Episode, t: f64) -> Result<(), S::Error> {
        let ns = ns(t);
        let topics = self.ros.topics.clone();
        self.sink.put(
            &self.topic(&topics.instruction),
            ns,
            &StringMsg {
                data: ep.instruction.clone(),
            },
        )?;
        if self.ros.semantics == SemanticsSource::Labels {
            self.sink.put(
                &self.topic(&topics.label_names),
                ns,
                &StringMsg {
                    data: self.labels.clone(),
                },
            )?;
        }
        let e = &self.agent.camera.extrinsic;
        let mount = TransformStamped {
            header: Header::new(t, &self.ros.base_frame),
            child_frame_id: "oakd_rgb_camera_optical_frame".into(),
            transform: Transform {
                translation: Vector3 {
                    x: e.xyz[0] as f64,
                    y: e.xyz[1] as f64,
                    z: e.xyz[2] as f64,
                },
                // camera_link (x forward) -> optical (z forward, x right, y down), REP-103.
                rotation: Quaternion::from_rpy(
                    e.rpy[0] as f64 - std::f64::consts::FRAC_PI_2,
                    e.rpy[1] as f64,
                    e.rpy[2] as f64 - std::f64::consts::FRAC_PI_2,
                ),
            },
        };
        self.sink.put(
            &self.topic(&topics.tf_static),
            ns,
            &TfMessage {
                transforms: vec![mount],
            },
        )
    }

    fn write_pose(&mut self, s: &RobotState, t: f64) -> Result<(), S::Error> {
        let (vx, wz) = match self.last {
            Some((lt, l)) if t > lt => {
                let dt = (t - lt) as f32;
                let d = (s.x - l.x).hypot(s.y - l.y);
                (
                    (d / dt) as f64,
                    (instructnav_sim::wrap_angle(s.yaw - l.yaw) / dt) as f64,
                )
            }
            _ => (0.0, 0.0),
        };
        let pose = Pose {
            position: Point {
                x: s.x as f64,
                y: s.y as f64,
                z: 0.0,
            },
            orientation: Quaternion::from_yaw(s.yaw as f64),
        };
        let odom = Odometry {
            header: Header::new(t, &self.ros.odom_frame),
            child_frame_id: self.ros.base_frame.clone(),
            pose: PoseWithCovariance {
                pose,
                covariance: Fixed::default(),
            },
            twist: TwistWithCovariance {
                twist: Twist::planar(vx, wz),
                covariance: Fixed::default(),
            },
        };
        let topics = self.ros.topics.clone();
        self.sink.put(&self.topic(&topics.odom), ns(t), &odom)?;
        let tf = TfMessage {
            transforms: vec![TransformStamped {
                header: Header::new(t, &self.ros.odom_frame),
                child_frame_id: self.ros.base_frame.clone(),
                transform: Transform {
                    translation: Vector3 {
                        x: pose.position.x,
                        y: pose.position.y,
                        z: 0.0,
                    },
                    rotation: pose.orientation,
                },
            }],
        };
        self.sink.put(&self.topic(&topics.tf), ns(t), &tf)
    }

    /// The frame's boxes: the detector's, else each visible instance's bounding box (score 1).
    fn boxes(f: &SimFrame, labels: &[&str]) -> Vec<(String, f32, [u32; 4])> {
        if let Some(d) = &f.detections {
            return d
                .iter()
                .map(|b| (b.label.to_string(), b.score, b.bbox))
                .collect();
        }
        let mut bb: Vec<Option<[u32; 4]>> = vec![None; labels.len() + 1];
        for (i, &k) in f.instance.iter().enumerate() {
            let (u, v) = ((i % f.width) as u32, (i / f.width) as u32);
            if let Some(b) = bb.get_mut(k as usize).filter(|_| k > 0) {
                *b = Some(match *b {
                    None => [u, v, u + 1, v + 1],
                    Some(b) => [b[0].min(u), b[1].min(v), b[2].max(u + 1), b[3].max(v + 1)],
                });
            }
        }
        bb.iter()
            .enumerate()
            .filter_map(|(k, b)| Some((labels[k.checked_sub(1)?].to_string(), 1.0, (*b)?)))
            .collect()
    }

    fn write_semantics(&mut self, f: &SimFrame, t: f64, frame_id: &str) -> Result<(), S::Error> {
        let topics = self.ros.topics.clone();
        let n = ns(t);
        let labels: Vec<&str> = self.label_list.iter().map(String::as_str).collect();
        match self.ros.semantics {
            SemanticsSource::None => Ok(()),
            SemanticsSource::Labels => {
                let data: Vec<u8> = f.instance.iter().flat_map(|k| k.to_le_bytes()).collect();
                let img = Image {
                    header: Header::new(t, frame_id),
                    height: f.height as u32,
                    width: f.width as u32,
                    encoding: "mono16".into(),
                    is_bigendian: 0,
                    step: f.width as u32 * 2,
                    data,
                };
                self.sink.put(&self.topic(&topics.labels), n, &img)
            }
            SemanticsSource::Detections => {
                let detections = Self::boxes(f, &labels)
                    .into_iter()
                    .map(|(label, score, b)| {
                        let b = b.map(|v| v as f64);
                        Detection2D::from_box(Header::new(t, frame_id), label, score as f64, b)
                    })
                    .collect();
                let m = Detection2DArray {
                    header: Header::new(t, frame_id),
                    detections,
                };
                self.sink.put(&self.topic(&topics.detections), n, &m)
            }
            SemanticsSource::Detections3d => {
                let cam = &self.sim.camera;
                let fl = cam.focal() as f64;
                let (cx, cy) = (f.width as f64 / 2.0, f.height as f64 / 2.0);
                let table = &self.ros.labels.table;
                // Boxes in the detector's own image (`[ros] detections_image`: the NN input).
                let [sx, sy] = match self.ros.detections_image {
                    Some([dw, dh]) => [dw as f64 / f.width as f64, dh as f64 / f.height as f64],
                    None => [1.0, 1.0],
                };
                let mut detections = Vec::new();
                for (label, score, b) in Self::boxes(f, &labels) {
                    let Some(id) = table.id_of(&label) else {
                        continue;
                    };
                    let [u0, v0, u1, v1] = b.map(|x| x as f64);
                    let (uc, vc) = ((u0 + u1) / 2.0, (v0 + v1) / 2.0);
                    let z = central_depth(f, b);
                    let position = Point {
                        x: (uc - cx) * z / fl,
                        y: (vc - cy) * z / fl,
                        z,
                    };
                    let (uc, vc, u0, v0, u1, v1) =
                        (uc * sx, vc * sy, u0 * sx, v0 * sy, u1 * sx, v1 * sy);
                    detections.push(Detection3D {
                        header: Header::new(t, frame_id),
                        results: vec![ObjectHypothesisWithPose::new(
                            id.to_string(),
                            score as f64,
                            position,
                        )],
                        bbox: BoundingBox3D {
                            center: Pose {
                                position: Point {
                                    x: uc,
                                    y: vc,
                                    z: 0.0,
                                },
                                orientation: Quaternion::default(),
                            },
                            size: Vector3 {
                                x: u1 - u0,
                                y: v1 - v0,
                                z: 0.01,
                            },
                        },
                        id: String::new(),
                    });
                }
                let m = Detection3DArray {
                    header: Header::new(t, frame_id),
                    detections,
                };
                self.sink.put(&self.topic(&topics.detections), n, &m)
            }
        }
    }

    fn write_frame(&mut self, f: &SimFrame, t: f64) -> Result<(), S::Error> {
        let (w, h) = (f.width as u32, f.height as u32);
        let frame_id = "oakd_rgb_camera_optical_frame";
        let image = |encoding: &str, bpp: u32, data: Vec<u8>| Image {
            header: Header::new(t, frame_id),
            height: h,
            width: w,
            encoding: encoding.into(),
            is_bigendian: 0,
            step: w * bpp,
            data,
        };
        let depth: Vec<u8> = f
            .depth
            .iter()
            .flat_map(|&d| {
                let mm = if d.is_finite() && d > 0.0 {
                    (d * 1000.0).round().min(65535.0) as u16
                } else {
                    0
                };
                mm.to_le_bytes()
            })
            .collect();
        let rgb = self.rgb.then(|| f.rgb.clone());
        let cam = &self.sim.camera;
        let fl = cam.focal() as f64;
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        let info = CameraInfo {
            header: Header::new(t, frame_id),
            height: h,
            width: w,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [fl, 0.0, cx, 0.0, fl, cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [fl, 0.0, cx, 0.0, 0.0, fl, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            ..Default::default()
        };
        let topics = self.ros.topics.clone();
        let n = ns(t);
        self.sink.put(&self.topic(&topics.camera_info), n, &info)?;
        if let Some(rgb) = rgb {
            self.sink
                .put(&self.topic(&topics.rgb), n, &image("rgb8", 3, rgb))?;
        }
        self.write_semantics(f, t, frame_id)?;
        self.sink
            .put(&self.topic(&topics.depth), n, &image("16UC1", 2, depth))
    }
}

/// The mean valid depth (metres) of the central half of box `b` (depthai's spatial location
/// ROI); 0 when it has none, as depthai reports it.
fn central_depth(f: &SimFrame, b: [u32; 4]) -> f64 {
    let (w, h) = (b[2] - b[0], b[3] - b[1]);
    let (u0, v0) = (b[0] + w / 4, b[1] + h / 4);
    let (u1, v1) = (
        (u0 + w.div_ceil(2)).min(f.width as u32),
        (v0 + h.div_ceil(2)).min(f.height as u32),
    );
    let (mut sum, mut n) = (0.0f64, 0u32);
    for v in v0..v1 {
        for u in u0..u1 {
            let z = f.depth[v as usize * f.width + u as usize];
            if z.is_finite() && z > 0.0 {
                sum += z as f64;
                n += 1;
            }
        }
    }
    if n == 0 {
        0.0
    } else {
        sum / n as f64
    }
}

fn ns(t: f64) -> u64 {
    (t * 1e9).round() as u64
}

impl<S: MessageSink> StepObserver for SimRecorder<'_, S> {
    fn wants_frames(&self) -> bool {
        true
    }
    fn step(&mut self, ep: &Episode, state: &RobotState, frame: Option<&SimFrame>, t: f32) {
        if self.error.is_some() {
            return;
        }
        let t = self.base_s + t as f64;
        let mut r = Ok(());
        if self.step == 0 {
            r = self.write_start(ep, t);
        }
        r = r.and_then(|_| self.write_pose(state, t));
        if let Some(f) = frame {
            r = r.and_then(|_| self.write_frame(f, t));
        }
        self.last = Some((t, *state));
        self.step += 1;
        if let Err(e) = r {
            tracing::error!("recording stopped: {e}");
            self.error = Some(e);
        }
    }

    fn command(&mut self, cmd: &Command, t: f32) {
        if self.error.is_some() || !self.commands {
            return;
        }
        let (v, w) = match *cmd {
            Command::Velocity { v, w } => (v, w),
            Command::Stop => (0.0, 0.0),
            // Discrete actions have no velocity; nothing a TurtleBot would publish.
            Command::Discrete(_) => return,
        };
        let twist = Twist::planar(v as f64, w as f64);
        let topic = self.topic(&self.ros.topics.cmd_vel.clone());
        if let Err(e) = self.sink.put(&topic, ns(self.base_s + t as f64), &twist) {
            tracing::error!("recording stopped: {e}");
            self.error = Some(e);
        }
    }
}
