//! Simulator configuration (`config/sim/*.toml`), validated like the agent's.

use serde::Deserialize;
use std::path::{Path, PathBuf};

pub const EMBEDDED_SIM_TOML: &str = include_str!("../../config/sim/objectnav.toml");

#[derive(Debug, thiserror::Error)]
pub enum SimConfigError {
    #[error("cannot read {file}: {reason}")]
    Io {
        file: PathBuf,
        reason: std::io::Error,
    },
    #[error("invalid sim config {file}: {message}")]
    Parse { file: PathBuf, message: String },
    #[error("{file}: key `{key}`: {message}")]
    Invalid {
        file: PathBuf,
        key: String,
        message: String,
    },
    #[error("{file}: key `{key}` = {value} is out of range [{lo}, {hi}]")]
    OutOfRange {
        file: PathBuf,
        key: String,
        value: f64,
        lo: f64,
        hi: f64,
    },
}

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    pub camera: CameraSpec,
    pub robot: RobotSpec,
    /// Houses of the `*-mini` and `*-template` suites.
    pub house: HouseSpec,
    /// Harder houses of the `*-train` and `*-val` suites: more rooms, distractors, objects out of
    /// their usual room.
    #[serde(default = "HouseSpec::hard")]
    pub hard_house: HouseSpec,
    /// What the agent perceives: ground-truth labels or a detector model.
    #[serde(default)]
    pub perception: crate::detector::PerceptionSpec,
}

#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    pub width: usize,
    pub height: usize,
    pub hfov_deg: f32,
    pub height_m: f32,
    pub depth_min_m: f32,
    pub depth_max_m: f32,
    pub depth_noise_std_m: f32,
    pub rgb_noise: u8,
    /// Frames per second on the continuous robot (the OAK-D preview runs at 10 Hz); control
    /// ticks between two frames see none. The discrete robot gets a frame after every action.
    #[serde(default = "CameraSpec::default_rate_hz")]
    pub rate_hz: f32,
}

impl CameraSpec {
    pub const DEFAULT_RATE_HZ: f32 = 10.0;
    /// The camera rates a config (or a `--camera-hz`) may ask for.
    pub const RATE_HZ_RANGE: std::ops::RangeInclusive<f32> = 0.1..=1000.0;

    /// `hz` as a camera rate, or why not.
    pub fn check_rate(hz: f32) -> Result<f32, String> {
        let r = Self::RATE_HZ_RANGE;
        if r.contains(&hz) {
            Ok(hz)
        } else {
            Err(format!(
                "camera rate {hz} Hz is outside {} ..= {}",
                r.start(),
                r.end()
            ))
        }
    }

    fn default_rate_hz() -> f32 {
        Self::DEFAULT_RATE_HZ
    }

    /// Control ticks per camera frame at control rate `control_hz`: `round(control_hz /
    /// rate_hz)`, at least 1 (a camera faster than control gives a frame every tick).
    pub fn ticks_per_frame(&self, control_hz: f32) -> usize {
        ((control_hz / self.rate_hz).round() as usize).max(1)
    }

    /// Focal length in pixels (square pixels).
    pub fn focal(&self) -> f32 {
        self.width as f32 / 2.0 / (self.hfov_deg.to_radians() / 2.0).tan()
    }
}

#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    pub radius_m: f32,
    pub forward_step_m: f32,
    pub turn_deg: f32,
    pub max_linear_mps: f32,
    pub max_angular_rps: f32,
    pub rate_hz: f32,
    pub max_steps: usize,
    pub max_seconds: f32,
}

#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HouseSpec {
    pub min_size_m: [f32; 2],
    pub max_size_m: [f32; 2],
    pub min_room_m: f32,
    pub rooms: [usize; 2],
    /// Extra instances of look-alike categories per house, `[min, max]` (0 = none).
    #[serde(default)]
    pub distractors: [usize; 2],
    /// Probability that an object is placed in another room than its type's usual one.
    #[serde(default)]
    pub misplaced_p: f32,
}

impl HouseSpec {
    /// The shipped harder houses (`[hard_house]` in `config/sim/objectnav.toml`).
    pub fn hard() -> Self {
        HouseSpec {
            min_size_m: [16.0, 11.0],
            max_size_m: [22.0, 15.0],
            min_room_m: 2.8,
            rooms: [8, 12],
            distractors: [4, 8],
            misplaced_p: 0.2,
        }
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        Self::from_str(
            EMBEDDED_SIM_TOML,
            Path::new("<embedded>/config/sim/objectnav.toml"),
        )
        .expect("shipped sim config is valid")
    }
}

impl SimConfig {
    pub fn load(file: &Path) -> Result<Self, SimConfigError> {
        let text = std::fs::read_to_string(file).map_err(|source| SimConfigError::Io {
            file: file.to_path_buf(),
            reason: source,
        })?;
        Self::from_str(&text, file)
    }

    #[allow(clippy::should_implement_trait)]
    pub fn from_str(text: &str, file: &Path) -> Result<Self, SimConfigError> {
        let c: SimConfig = toml::from_str(text).map_err(|e| SimConfigError::Parse {
            file: file.to_path_buf(),
            message: e.to_string(),
        })?;
        let f = file;
        let cam = &c.camera;
        check(f, "camera.width", cam.width as f64, 8.0, 8192.0)?;
        check(f, "camera.height", cam.height as f64, 8.0, 8192.0)?;
        check(f, "camera.hfov_deg", cam.hfov_deg as f64, 10.0, 170.0)?;
        check(f, "camera.height_m", cam.height_m as f64, 0.05, 2.4)?;
        check(f, "camera.depth_min_m", cam.depth_min_m as f64, 0.0, 10.0)?;
        check(
            f,
            "camera.depth_max_m",
            cam.depth_max_m as f64,
            cam.depth_min_m as f64 + 0.1,
            100.0,
        )?;
        check(
            f,
            "camera.depth_noise_std_m",
            cam.depth_noise_std_m as f64,
            0.0,
            1.0,
        )?;
        let rates = CameraSpec::RATE_HZ_RANGE;
        check(
            f,
            "camera.rate_hz",
            cam.rate_hz as f64,
            *rates.start() as f64,
            *rates.end() as f64,
        )?;
        let r = &c.robot;
        check(f, "robot.radius_m", r.radius_m as f64, 0.05, 0.5)?;
        check(
            f,
            "robot.forward_step_m",
            r.forward_step_m as f64,
            0.01,
            2.0,
        )?;
        check(f, "robot.turn_deg", r.turn_deg as f64, 1.0, 180.0)?;
        check(
            f,
            "robot.max_linear_mps",
            r.max_linear_mps as f64,
            0.01,
            5.0,
        )?;
        check(
            f,
            "robot.max_angular_rps",
            r.max_angular_rps as f64,
            0.01,
            20.0,
        )?;
        check(f, "robot.rate_hz", r.rate_hz as f64, 1.0, 1000.0)?;
        check(f, "robot.max_steps", r.max_steps as f64, 1.0, 1e6)?;
        check(f, "robot.max_seconds", r.max_seconds as f64, 1.0, 1e5)?;
        check_house(f, "house", &c.house)?;
        check_house(f, "hard_house", &c.hard_house)?;
        c.perception.validate(f)?;
        Ok(c)
    }
}

fn check_house(file: &Path, section: &str, h: &HouseSpec) -> Result<(), SimConfigError> {
    let key = |k: &str| format!("{section}.{k}");
    for i in 0..2 {
        let k = key(&format!("min_size_m[{i}]"));
        check(file, &k, h.min_size_m[i] as f64, 4.0, 60.0)?;
        let lo = h.min_size_m[i] as f64;
        let k = key(&format!("max_size_m[{i}]"));
        check(file, &k, h.max_size_m[i] as f64, lo, 60.0)?;
    }
    check(file, &key("min_room_m"), h.min_room_m as f64, 2.0, 10.0)?;
    check(file, &key("rooms[0]"), h.rooms[0] as f64, 4.0, 20.0)?;
    check(
        file,
        &key("rooms[1]"),
        h.rooms[1] as f64,
        h.rooms[0] as f64,
        20.0,
    )?;
    check(
        file,
        &key("distractors[0]"),
        h.distractors[0] as f64,
        0.0,
        50.0,
    )?;
    let lo = h.distractors[0] as f64;
    check(
        file,
        &key("distractors[1]"),
        h.distractors[1] as f64,
        lo,
        50.0,
    )?;
    check(file, &key("misplaced_p"), h.misplaced_p as f64, 0.0, 1.0)
}

pub(crate) fn check(
    file: &Path,
    key: &str,
    value: f64,
    lo: f64,
    hi: f64,
) -> Result<(), SimConfigError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(SimConfigError::OutOfRange {
            file: file.to_path_buf(),
            key: key.to_string(),
            value,
            lo,
            hi,
        })
    }
}
