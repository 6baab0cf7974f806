//! Agent configuration: TOML files, validated on load.
//!
//! Two files make one [`AgentConfig`]: the agent file (`config/agent.toml`: map, height bands,
//! perception, arenas, value maps, planner) and the robot file it names (`config/robots/*.toml`:
//! footprint, limits, camera). Unknown keys are rejected by serde (`deny_unknown_fields`) and every
//! numeric value is range-checked by [`AgentConfig::validate`]; both errors name the file and the
//! dotted key. The shipped files are also compiled in, so the binary runs with no files at all.

use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The shipped agent file, compiled in.
pub const EMBEDDED_AGENT_TOML: &str = include_str!("../../config/agent.toml");
/// The shipped TurtleBot 4 robot file, compiled in.
pub const EMBEDDED_ROBOT_TOML: &str = include_str!("../../config/robots/turtlebot4.toml");

/// A configuration problem, always naming the file (and the key where there is one).
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {file}: {reason}")]
    Io {
        file: PathBuf,
        reason: std::io::Error,
    },
    #[error("invalid config file {file}: {message}")]
    Parse { file: PathBuf, message: String },
    #[error("{file}: key `{key}` = {value} is out of range: {expected}")]
    OutOfRange {
        file: PathBuf,
        key: &'static str,
        value: String,
        expected: String,
    },
}

/// The whole agent configuration: agent file plus robot file.
#[derive(Debug, Clone)]
pub struct AgentConfig {
    pub map: MapConfig,
    pub bands: BandsConfig,
    pub perception: PerceptionConfig,
    pub arena: ArenaConfig,
    pub values: ValuesConfig,
    pub plan: PlanConfig,
    pub control: ControlConfig,
    pub robot: RobotConfig,
    pub camera: CameraConfig,
    pub robot_name: String,
    /// ROS 2 interface: topics, frames, domain (robot file, `[ros]`; defaults when absent).
    pub ros: RosConfig,
    /// Where each part came from, for error messages and the run log.
    pub agent_file: PathBuf,
    pub robot_file: PathBuf,
    /// The DCoN and intuition prompt templates: the shipped `prompts/` compiled in, or a
    /// directory's (`--prompts DIR`, [`crate::dcon::prompt::Templates::load`]).
    pub prompts: crate::dcon::prompt::Templates,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct AgentFile {
    robot_file: Option<PathBuf>,
    map: MapConfig,
    bands: BandsConfig,
    perception: PerceptionConfig,
    arena: ArenaConfig,
    values: ValuesConfig,
    plan: PlanConfig,
    control: ControlConfig,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotFile {
    name: String,
    robot: RobotConfig,
    camera: CameraConfig,
    #[serde(default)]
    ros: RosConfig,
}

/// Map grid geometry. The grid is centred on the start pose.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MapConfig {
    pub resolution_m: f32,
    pub rows: usize,
    pub cols: usize,
}

/// Height bands in the map frame (z up, floor at z = 0).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BandsConfig {
    pub floor_min_m: f32,
    pub floor_max_m: f32,
    pub ceiling_m: f32,
}

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PerceptionConfig {
    pub pixel_stride: usize,
    pub object_min_cells: usize,
    pub association_overlap: f32,
    /// A detection box marks only its points within `[z_q − band[0], z_q + band[1]]` of the
    /// box's depth quantile `z_q` (the object, not the wall behind it). Label images and masks
    /// narrower than their box are unaffected.
    #[serde(default = "default_box_depth_quantile")]
    pub box_depth_quantile: f32,
    #[serde(default = "default_box_depth_band")]
    pub box_depth_band_m: [f32; 2],
    /// Distinct frames an object instance needs before it counts as observed (1: at once).
    #[serde(default = "default_object_min_frames")]
    pub object_min_frames: u32,
}

fn default_object_min_frames() -> u32 {
    3
}

fn default_box_depth_quantile() -> f32 {
    0.25
}

fn default_box_depth_band() -> [f32; 2] {
    [0.3, 0.8]
}

/// Capacities of every arena allocated in `Agent::new`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ArenaConfig {
    pub max_points_per_frame: usize,
    pub max_objects: usize,
    pub max_labels: usize,
    pub max_trajectory: usize,
    pub astar_open_capacity: usize,
    pub max_path_cells: usize,
}

/// Which formulation of the value maps to use.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ValueProfile {
    /// Eq. 1-4 of the paper, fused with the configured weights.
    #[default]
    Paper,
    /// The authors' released code: weights 0.25, semantic cut-off 1.5 m, fused map clipped to [0.1, 1],
    /// cells within 0.25 m of an obstacle zeroed.
    ReferenceCode,
}

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ValuesConfig {
    #[serde(default)]
    pub profile: ValueProfile,
    pub w_semantic: f32,
    pub w_action: f32,
    pub w_trajectory: f32,
    pub w_intuition: f32,
    /// Approach waypoints are chosen among the reachable cells this close to the landmark when
    /// there are any (0: the argmax over the whole map, as the paper).
    pub approach_radius_m: f32,
}

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlanConfig {
    pub value_cost: f32,
    pub inflation_margin_m: f32,
    pub inflation_cost: f32,
}

/// Which velocity smoother runs after the tracker.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum SmootherKind {
    /// The receding-horizon QP (clarabel).
    Qp,
    /// Per-axis clamping, like the Nav2 velocity smoother.
    Clamp,
}

/// Tracker, smoother, safety layer and watchdog (see `control/`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    pub tracker: crate::control::tracker::TrackerMode,
    pub smoother: SmootherKind,
    pub horizon: usize,
    pub lookahead_m: f32,
    pub goal_tolerance_m: f32,
    pub heading_tolerance_rad: f32,
    /// Pure pursuit turns in place while the look-ahead point is more than this off the heading.
    pub rotate_to_heading_rad: f32,
    pub slow_radius_m: f32,
    /// Pure pursuit slows on turns tighter than this radius, in proportion to the radius.
    pub turn_min_radius_m: f32,
    pub w_track_v: f32,
    pub w_track_w: f32,
    pub w_smooth_v: f32,
    pub w_smooth_w: f32,
    pub deadband_v: f32,
    pub deadband_w: f32,
    pub watchdog_timeout_s: f32,
    pub overrun_factor: f32,
    pub safety_margin_m: f32,
    /// Forward motion held by the safety layer this long starts a recovery (backing up).
    pub recovery_after_s: f32,
    /// How far the recovery backs up, metres; 0 disables it.
    pub recovery_backup_m: f32,
}

/// The mobile base: footprint and limits.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    pub radius_m: f32,
    pub max_linear_mps: f32,
    pub max_angular_rps: f32,
    pub max_linear_accel: f32,
    pub max_angular_accel: f32,
    pub control_rate_hz: f32,
}

/// Pinhole intrinsics, depth range and the base_link -> camera_link extrinsic.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    pub width: usize,
    pub height: usize,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub depth_min_m: f32,
    pub depth_max_m: f32,
    pub extrinsic: ExtrinsicConfig,
}

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ExtrinsicConfig {
    pub xyz: [f32; 3],
    pub rpy: [f32; 3],
}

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
    /// `vision_msgs/Detection2DArray` on `topics.detections`; each box becomes a mask.
    Detections,
    /// No semantics: the map still grows, every decision explores.
    None,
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
    pub topics: TopicsConfig,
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
            topics: TopicsConfig::default(),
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

impl CameraConfig {
    /// Horizontal field of view in radians, from the intrinsics.
    pub fn hfov(&self) -> f32 {
        2.0 * (self.width as f32 / (2.0 * self.fx)).atan()
    }
}

fn parse<T: serde::de::DeserializeOwned>(text: &str, file: &Path) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::Parse {
        file: file.to_path_buf(),
        message: e.to_string(),
    })
}

fn read(file: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(file).map_err(|source| ConfigError::Io {
        file: file.to_path_buf(),
        reason: source,
    })
}

impl AgentConfig {
    /// The shipped configuration (agent.toml + TurtleBot 4), compiled into the binary.
    pub fn embedded() -> Self {
        Self::from_strs(
            EMBEDDED_AGENT_TOML,
            Path::new("<embedded>/config/agent.toml"),
            EMBEDDED_ROBOT_TOML,
            Path::new("<embedded>/config/robots/turtlebot4.toml"),
        )
        .expect("the shipped config is valid (checked by a unit test)")
    }

    /// Loads an agent file and the robot file it names (relative to the agent file), or `robot`
    /// when given (a command-line override).
    pub fn load(agent: &Path, robot: Option<&Path>) -> Result<Self, ConfigError> {
        let agent_text = read(agent)?;
        let file: AgentFile = parse(&agent_text, agent)?;
        let robot_path = match (robot, &file.robot_file) {
            (Some(r), _) => r.to_path_buf(),
            (None, Some(r)) => agent.parent().unwrap_or(Path::new(".")).join(r),
            (None, None) => {
                return Err(ConfigError::Parse {
                    file: agent.to_path_buf(),
                    message: "missing key `robot_file` (or pass --robot FILE.toml)".into(),
                })
            }
        };
        let robot_text = read(&robot_path)?;
        Self::from_strs(&agent_text, agent, &robot_text, &robot_path)
    }

    /// Parses and validates both files from text; `agent_file` / `robot_file` name them in errors.
    pub fn from_strs(
        agent_text: &str,
        agent_file: &Path,
        robot_text: &str,
        robot_file: &Path,
    ) -> Result<Self, ConfigError> {
        let a: AgentFile = parse(agent_text, agent_file)?;
        let r: RobotFile = parse(robot_text, robot_file)?;
        let cfg = AgentConfig {
            map: a.map,
            bands: a.bands,
            perception: a.perception,
            arena: a.arena,
            values: a.values,
            plan: a.plan,
            control: a.control,
            robot: r.robot,
            camera: r.camera,
            robot_name: r.name,
            ros: r.ros,
            agent_file: agent_file.to_path_buf(),
            robot_file: robot_file.to_path_buf(),
            prompts: Default::default(),
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every numeric value; the first violation is returned with its file and key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let af = &self.agent_file;
        let rf = &self.robot_file;
        let c = &self.camera;
        check(af, "map.resolution_m", self.map.resolution_m, 0.005, 1.0)?;
        check(af, "map.rows", self.map.rows as f32, 8.0, 8192.0)?;
        check(af, "map.cols", self.map.cols as f32, 8.0, 8192.0)?;
        check(af, "bands.floor_min_m", self.bands.floor_min_m, -2.0, 0.0)?;
        check(af, "bands.floor_max_m", self.bands.floor_max_m, 0.0, 0.5)?;
        check(
            af,
            "bands.ceiling_m",
            self.bands.ceiling_m,
            self.bands.floor_max_m + 0.05,
            10.0,
        )?;
        check(
            af,
            "perception.pixel_stride",
            self.perception.pixel_stride as f32,
            1.0,
            64.0,
        )?;
        check(
            af,
            "perception.object_min_cells",
            self.perception.object_min_cells as f32,
            1.0,
            1e6,
        )?;
        check(
            af,
            "perception.association_overlap",
            self.perception.association_overlap,
            0.0,
            1.0,
        )?;
        let p = &self.perception;
        check(
            af,
            "perception.box_depth_quantile",
            p.box_depth_quantile,
            0.0,
            1.0,
        )?;
        check(
            af,
            "perception.object_min_frames",
            p.object_min_frames as f32,
            1.0,
            1000.0,
        )?;
        check(
            af,
            "perception.box_depth_band_m[0]",
            p.box_depth_band_m[0],
            0.0,
            100.0,
        )?;
        check(
            af,
            "perception.box_depth_band_m[1]",
            p.box_depth_band_m[1],
            0.0,
            100.0,
        )?;
        let ar = &self.arena;
        check(
            af,
            "arena.max_points_per_frame",
            ar.max_points_per_frame as f32,
            1.0,
            1e8,
        )?;
        check(af, "arena.max_objects", ar.max_objects as f32, 1.0, 65534.0)?;
        check(af, "arena.max_labels", ar.max_labels as f32, 1.0, 65534.0)?;
        check(
            af,
            "arena.max_trajectory",
            ar.max_trajectory as f32,
            1.0,
            1e7,
        )?;
        check(
            af,
            "arena.astar_open_capacity",
            ar.astar_open_capacity as f32,
            16.0,
            1e8,
        )?;
        check(
            af,
            "arena.max_path_cells",
            ar.max_path_cells as f32,
            2.0,
            1e7,
        )?;
        let v = &self.values;
        for (key, w) in [
            ("values.w_semantic", v.w_semantic),
            ("values.w_action", v.w_action),
            ("values.w_trajectory", v.w_trajectory),
            ("values.w_intuition", v.w_intuition),
        ] {
            check(af, key, w, 0.0, 100.0)?;
        }
        check(
            af,
            "values.approach_radius_m",
            v.approach_radius_m,
            0.0,
            100.0,
        )?;
        check(af, "plan.value_cost", self.plan.value_cost, 0.0, 1000.0)?;
        check(
            af,
            "plan.inflation_margin_m",
            self.plan.inflation_margin_m,
            0.0,
            5.0,
        )?;
        check(
            af,
            "plan.inflation_cost",
            self.plan.inflation_cost,
            0.0,
            1000.0,
        )?;
        let k = &self.control;
        check(af, "control.horizon", k.horizon as f32, 1.0, 200.0)?;
        check(af, "control.lookahead_m", k.lookahead_m, 0.01, 10.0)?;
        check(af, "control.goal_tolerance_m", k.goal_tolerance_m, 0.0, 5.0)?;
        check(
            af,
            "control.heading_tolerance_rad",
            k.heading_tolerance_rad,
            0.0,
            3.2,
        )?;
        check(
            af,
            "control.rotate_to_heading_rad",
            k.rotate_to_heading_rad,
            0.0,
            3.2,
        )?;
        check(af, "control.slow_radius_m", k.slow_radius_m, 0.001, 10.0)?;
        check(
            af,
            "control.turn_min_radius_m",
            k.turn_min_radius_m,
            0.0,
            100.0,
        )?;
        for (key, w) in [
            ("control.w_track_v", k.w_track_v),
            ("control.w_track_w", k.w_track_w),
            ("control.w_smooth_v", k.w_smooth_v),
            ("control.w_smooth_w", k.w_smooth_w),
        ] {
            check(af, key, w, 0.0, 1e4)?;
        }
        check(
            af,
            "control.w_track_v",
            k.w_track_v.min(k.w_track_w),
            1e-6,
            1e4,
        )?;
        check(af, "control.deadband_v", k.deadband_v, 0.0, 1.0)?;
        check(af, "control.deadband_w", k.deadband_w, 0.0, 1.0)?;
        check(
            af,
            "control.watchdog_timeout_s",
            k.watchdog_timeout_s,
            0.01,
            60.0,
        )?;
        check(af, "control.overrun_factor", k.overrun_factor, 1.0, 100.0)?;
        check(af, "control.safety_margin_m", k.safety_margin_m, 0.0, 1.0)?;
        check(
            af,
            "control.recovery_after_s",
            k.recovery_after_s,
            0.05,
            60.0,
        )?;
        check(
            af,
            "control.recovery_backup_m",
            k.recovery_backup_m,
            0.0,
            2.0,
        )?;
        let r = &self.robot;
        check(rf, "robot.radius_m", r.radius_m, 0.01, 5.0)?;
        check(rf, "robot.max_linear_mps", r.max_linear_mps, 0.01, 10.0)?;
        check(rf, "robot.max_angular_rps", r.max_angular_rps, 0.01, 20.0)?;
        check(rf, "robot.max_linear_accel", r.max_linear_accel, 0.01, 50.0)?;
        check(
            rf,
            "robot.max_angular_accel",
            r.max_angular_accel,
            0.01,
            100.0,
        )?;
        check(rf, "robot.control_rate_hz", r.control_rate_hz, 1.0, 1000.0)?;
        check(rf, "camera.width", c.width as f32, 1.0, 16384.0)?;
        check(rf, "camera.height", c.height as f32, 1.0, 16384.0)?;
        check(rf, "camera.fx", c.fx, 1.0, 1e5)?;
        check(rf, "camera.fy", c.fy, 1.0, 1e5)?;
        check(rf, "camera.cx", c.cx, 0.0, c.width as f32)?;
        check(rf, "camera.cy", c.cy, 0.0, c.height as f32)?;
        check(rf, "camera.depth_min_m", c.depth_min_m, 0.0, 100.0)?;
        check(
            rf,
            "camera.depth_max_m",
            c.depth_max_m,
            c.depth_min_m + 0.01,
            100.0,
        )?;
        for (i, key) in [
            "camera.extrinsic.xyz[0]",
            "camera.extrinsic.xyz[1]",
            "camera.extrinsic.xyz[2]",
        ]
        .into_iter()
        .enumerate()
        {
            check(rf, key, c.extrinsic.xyz[i], -10.0, 10.0)?;
        }
        for (i, key) in [
            "camera.extrinsic.rpy[0]",
            "camera.extrinsic.rpy[1]",
            "camera.extrinsic.rpy[2]",
        ]
        .into_iter()
        .enumerate()
        {
            check(rf, key, c.extrinsic.rpy[i], -7.0, 7.0)?;
        }
        let ros = &self.ros;
        check(rf, "ros.domain_id", ros.domain_id as f32, 0.0, 232.0)?;
        check(
            rf,
            "ros.decision_deadline_s",
            ros.decision_deadline_s,
            0.1,
            600.0,
        )?;
        check(rf, "ros.sync_tolerance_s", ros.sync_tolerance_s, 0.0, 2.0)?;
        Ok(())
    }

    /// Points per frame after the stride, for the configured camera.
    pub fn strided_points(&self) -> usize {
        let s = self.perception.pixel_stride;
        self.camera.width.div_ceil(s) * self.camera.height.div_ceil(s)
    }
}

/// `value` must be finite and in `[lo, hi]`.
fn check(file: &Path, key: &'static str, value: f32, lo: f32, hi: f32) -> Result<(), ConfigError> {
    if value.is_finite() && value >= lo && value <= hi {
        return Ok(());
    }
    Err(ConfigError::OutOfRange {
        file: file.to_path_buf(),
        key,
        value: value.to_string(),
        expected: format!("expected a finite value in [{lo}, {hi}]"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_names_and_domain() {
        let mut r = RosConfig::default();
        assert_eq!(r.resolve("cmd_vel"), "/cmd_vel");
        assert_eq!(r.resolve("/tf"), "/tf");
        r.namespace = "robot1".into();
        assert_eq!(
            r.resolve("oakd/stereo/image_raw"),
            "/robot1/oakd/stereo/image_raw"
        );
        r.namespace = "/robot1/".into();
        assert_eq!(r.resolve("cmd_vel"), "/robot1/cmd_vel");
        r.domain_id = 7;
        assert_eq!(r.domain_id_with(None), 7);
        assert_eq!(r.domain_id_with(Some(" 42 ")), 42);
        assert_eq!(r.domain_id_with(Some("233")), 7, "out of the ROS 2 range");
        assert_eq!(r.domain_id_with(Some("x")), 7);
        // The shipped robot file's [ros] section parses and keeps the defaults' names.
        let shipped = AgentConfig::embedded().ros;
        assert_eq!(shipped.topics.depth, "oakd/stereo/image_raw");
        assert_eq!(shipped.pose_source, PoseSource::Odom);
    }

    fn with_agent(edit: impl Fn(&str) -> String) -> Result<AgentConfig, ConfigError> {
        AgentConfig::from_strs(
            &edit(EMBEDDED_AGENT_TOML),
            Path::new("agent.toml"),
            EMBEDDED_ROBOT_TOML,
            Path::new("robot.toml"),
        )
    }

    #[test]
    fn shipped_config_is_valid() {
        let c = AgentConfig::embedded();
        assert_eq!(c.robot.radius_m, 0.17);
        assert_eq!(c.robot.max_linear_mps, 0.31);
        assert_eq!(c.robot.max_angular_rps, 1.9);
        assert_eq!(c.map.rows, 800);
        assert_eq!(c.values.profile, ValueProfile::Paper);
        assert!((c.camera.hfov().to_degrees() - 69.0).abs() < 0.5);
    }

    #[test]
    fn shipped_files_load_from_disk_with_relative_robot_file() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/agent.toml");
        let c = AgentConfig::load(&dir, None).unwrap();
        assert!(c.robot_file.ends_with("robots/turtlebot4.toml"));
    }

    #[test]
    fn unknown_key_names_key_and_file() {
        let err = with_agent(|t| t.replace("[map]\n", "[map]\nresolutoin = 0.1\n")).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("agent.toml"), "{msg}");
        assert!(msg.contains("resolutoin"), "{msg}");
    }

    #[test]
    fn out_of_range_names_key_and_file() {
        let err =
            with_agent(|t| t.replace("resolution_m = 0.05", "resolution_m = -1.0")).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("agent.toml") && msg.contains("map.resolution_m"),
            "{msg}"
        );
        let err = AgentConfig::from_strs(
            EMBEDDED_AGENT_TOML,
            Path::new("agent.toml"),
            &EMBEDDED_ROBOT_TOML.replace("radius_m = 0.17", "radius_m = nan"),
            Path::new("tb4.toml"),
        )
        .unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("tb4.toml") && msg.contains("robot.radius_m"),
            "{msg}"
        );
    }

    #[test]
    fn unknown_profile_is_an_error() {
        let err =
            with_agent(|t| t.replace("profile = \"paper\"", "profile = \"fancy\"")).unwrap_err();
        assert!(err.to_string().contains("fancy"), "{err}");
    }

    #[test]
    fn missing_file_names_it() {
        let err = AgentConfig::load(Path::new("/nonexistent/agent.toml"), None).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/agent.toml"));
    }
}
