//! Simulated episodes exported as the MCAP a TurtleBot 4 would record (`sim run --record`), on the
//! topics of the robot file: the instruction, `CameraInfo`, RGB (`rgb8`), depth (`16UC1` mm, as the
//! OAK-D publishes it), the instance label image (`mono16`) with its label list, odometry, TF
//! (`odom → base_link` and the static camera mount), and the policy's `cmd_vel`.
//!
//! Frames are written on the simulator's camera ticks (`[camera] rate_hz` on the continuous
//! robot, every action on the discrete one); odometry and TF every step.
//! Stamps start at [`CLOCK_BASE_S`] so no message has the "unset" time 0.
//!
//! The messages go to a [`MessageSink`]: an MCAP file, or DDS publishers (`sim serve`, where the
//! simulator is the robot a ROS 2 node drives).

use crate::config::{AgentConfig, RosConfig};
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
    labels: String,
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
        let labels = serde_json::to_string(&instructnav_sim::render::instance_labels(house))
            .expect("labels serialise");
        SimRecorder {
            sink,
            ros: agent.ros.clone(),
            agent: agent.clone(),
            sim,
            labels,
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
        self.sink.put(
            &self.topic(&topics.label_names),
            ns,
            &StringMsg {
                data: self.labels.clone(),
            },
        )?;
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
        let labels: Vec<u8> = f.instance.iter().flat_map(|k| k.to_le_bytes()).collect();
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
        self.sink
            .put(&self.topic(&topics.labels), n, &image("mono16", 2, labels))?;
        self.sink
            .put(&self.topic(&topics.depth), n, &image("16UC1", 2, depth))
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
