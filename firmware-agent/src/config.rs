//! Agent configuration: TOML files, validated on load.
//!
//! Two files make one [`AgentConfig`]: the agent file (`config/agent.toml`: map, height bands,
//! perception, arenas, value maps, planner) and the robot file it names (`config/robots/*.toml`:
//! footprint, limits, camera, ROS interface). Each table is one part's own parameter struct, declared
//! and validated beside the code that reads it ([`crate::params`]); this module only reads the files,
//! places the tables and names the file and the dotted key in every error (unknown keys are rejected
//! by serde's `deny_unknown_fields`, values out of range by the part's `validate`). The types are
//! re-exported here so callers can name them from one place. The shipped files are also compiled in,
//! so the binary runs with no files at all.

use serde::Deserialize;
use std::path::{Path, PathBuf};

pub use crate::agent::ArenaConfig;
pub use crate::control::controller::SmootherKind;
pub use crate::control::{ControlConfig, RobotConfig};
pub use crate::io::ros::config::{Box3d, PoseSource, RosConfig, SemanticsSource, TopicsConfig};
pub use crate::map::{BandsConfig, MapConfig};
use crate::params::{nested, ParamError, Params};
pub use crate::perception::{CameraConfig, ExtrinsicConfig, PerceptionConfig};
pub use crate::plan::PlanCosts;
pub use crate::values::{ValueProfile, ValuesConfig};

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
    #[error("{file}: {error}")]
    OutOfRange { file: PathBuf, error: ParamError },
}

/// The whole agent configuration: agent file plus robot file.
#[derive(Debug, Clone)]
pub struct AgentConfig {
    pub map: MapConfig,
    pub bands: BandsConfig,
    pub perception: PerceptionConfig,
    pub arena: ArenaConfig,
    pub values: ValuesConfig,
    pub plan: PlanCosts,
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
    plan: PlanCosts,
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
        let mut cfg = AgentConfig {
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
        cfg.ros.labels.table =
            crate::io::ros::classes::ClassTable::load(&cfg.ros.labels, robot_file).map_err(
                |e| ConfigError::Parse {
                    file: robot_file.to_path_buf(),
                    message: format!("ros.labels.classes: {e}"),
                },
            )?;
        Ok(cfg)
    }

    /// Every part's [`Params::validate`], its keys under the part's table; the first violation is
    /// returned with the file it belongs to.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let in_file = |file: &Path, table: &str, part: &dyn Params| {
            nested(table, part).map_err(|error| ConfigError::OutOfRange {
                file: file.to_path_buf(),
                error,
            })
        };
        let (af, rf) = (self.agent_file.as_path(), self.robot_file.as_path());
        in_file(af, "map", &self.map)?;
        in_file(af, "bands", &self.bands)?;
        in_file(af, "perception", &self.perception)?;
        in_file(af, "arena", &self.arena)?;
        in_file(af, "values", &self.values)?;
        in_file(af, "plan", &self.plan)?;
        in_file(af, "control", &self.control)?;
        in_file(rf, "robot", &self.robot)?;
        in_file(rf, "camera", &self.camera)?;
        in_file(rf, "ros", &self.ros)
    }

    /// Points per frame after the stride, for the configured camera.
    pub fn strided_points(&self) -> usize {
        let s = self.perception.pixel_stride;
        self.camera.width.div_ceil(s) * self.camera.height.div_ceil(s)
    }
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

    /// A nested part's key is named by its full dotted path, under the file it is in.
    #[test]
    fn nested_part_keys_are_prefixed() {
        let err = with_agent(|t| t.replace("lookahead_m = 0.4", "lookahead_m = -1.0")).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("agent.toml") && msg.contains("`control.tracker.lookahead_m` = -1"),
            "{msg}"
        );
        let err =
            with_agent(|t| t.replace("[control.qp]\n", "[control.qp]\nhorizn = 3\n")).unwrap_err();
        assert!(err.to_string().contains("horizn"), "{err}");
        let robot = |from: &str, to: &str| {
            let text = EMBEDDED_ROBOT_TOML.replace(from, to);
            assert_ne!(
                text, EMBEDDED_ROBOT_TOML,
                "{from} is in the shipped robot file"
            );
            let err = AgentConfig::from_strs(
                EMBEDDED_AGENT_TOML,
                Path::new("agent.toml"),
                &text,
                Path::new("tb4.toml"),
            );
            err.unwrap_err().to_string()
        };
        let msg = robot("xyz = [0.06,", "xyz = [60.0,");
        assert!(
            msg.contains("tb4.toml") && msg.contains("`camera.extrinsic.xyz[0]` = 60"),
            "{msg}"
        );
        let msg = robot("domain_id = 0", "domain_id = 400");
        assert!(
            msg.contains("tb4.toml") && msg.contains("`ros.domain_id`"),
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
