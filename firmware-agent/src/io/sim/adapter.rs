//! Simulator adapter: the agent sees the simulator exactly as it would see the robot's sensors.
//!
//! The sim's pinhole camera (focal `f`, principal point at the image centre, `height_m` above the
//! floor, looking along the robot heading) becomes the agent's camera config; a rendered frame becomes
//! a borrowed [`Frame`] with f32 depth and either the instance label image (one label per object
//! instance, `doorway` for door frames; `--perception gt`) or, when the run uses the simulator's
//! detector model, its boxes turned into masks by the same code as the robot's
//! `Detection2DArray` ingest ([`crate::perception::boxes`]).

use crate::config::AgentConfig;
use crate::frame::{DepthView, Detection, Frame, Semantics};
use crate::geom::Pose2;
use crate::perception::boxes::OwnedDetection;
use instructnav_sim::render::Frame as SimFrame;
use instructnav_sim::robot::RobotState;
use instructnav_sim::SimConfig;

/// `base` with the camera replaced by the simulator's and the robot radius and limits by its robot.
pub fn agent_config_for(sim: &SimConfig, base: &AgentConfig) -> AgentConfig {
    let mut cfg = base.clone();
    let c = &sim.camera;
    let f = c.focal();
    cfg.camera.width = c.width;
    cfg.camera.height = c.height;
    cfg.camera.fx = f;
    cfg.camera.fy = f;
    cfg.camera.cx = c.width as f32 / 2.0;
    cfg.camera.cy = c.height as f32 / 2.0;
    cfg.camera.depth_min_m = c.depth_min_m;
    cfg.camera.depth_max_m = c.depth_max_m;
    cfg.camera.extrinsic.xyz = [0.0, 0.0, c.height_m];
    cfg.camera.extrinsic.rpy = [0.0, 0.0, 0.0];
    cfg.robot.radius_m = sim.robot.radius_m;
    cfg.robot.max_linear_mps = sim.robot.max_linear_mps;
    cfg.robot.max_angular_rps = sim.robot.max_angular_rps;
    cfg.robot.control_rate_hz = sim.robot.rate_hz;
    cfg
}

pub fn pose_of(state: &RobotState) -> Pose2 {
    Pose2 {
        x: state.x,
        y: state.y,
        yaw: state.yaw,
    }
}

/// The detector's boxes of `f` as the robot's ingest makes them (into `out`, cleared first);
/// nothing for a frame without detections.
pub fn detections(f: &SimFrame, out: &mut Vec<OwnedDetection>) {
    out.clear();
    for b in f.detections.iter().flatten() {
        let [u0, v0, u1, v1] = b.bbox.map(|x| x as f64);
        let center = [(u0 + u1) / 2.0, (v0 + v1) / 2.0];
        let size = [u1 - u0, v1 - v0];
        out.extend(OwnedDetection::from_box(
            b.label, b.score, center, size, f.width, f.height,
        ));
    }
}

/// A borrowed agent frame over a rendered sim frame: `dets` (views of [`detections`]) when the
/// frame has detections, else the label image with `labels` from
/// [`instructnav_sim::render::instance_labels`].
pub fn frame<'a>(
    f: &'a SimFrame,
    labels: &'a [&'a str],
    dets: &'a [Detection<'a>],
    state: &RobotState,
    stamp: f64,
) -> Frame<'a> {
    let semantics = if f.detections.is_some() {
        Semantics::Masks(dets)
    } else {
        Semantics::LabelImage {
            ids: &f.instance,
            labels,
        }
    };
    Frame {
        stamp,
        pose: pose_of(state),
        width: f.width,
        height: f.height,
        depth: DepthView::Metres(&f.depth),
        rgb: Some(&f.rgb),
        semantics,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// `config/robots/sim.toml`, the robot file `instructnav run` takes to drive `sim serve`,
    /// describes the robot the simulator serves: its camera mount, camera model and limits.
    #[test]
    fn the_sim_robot_file_describes_the_served_robot() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let sim = SimConfig::load(&root.join("config/sim/small.toml")).unwrap();
        let file = AgentConfig::load(
            &root.join("config/agent.toml"),
            Some(&root.join("config/robots/sim.toml")),
        )
        .unwrap();
        let served = agent_config_for(&sim, &file);
        assert_eq!(file.camera.extrinsic, served.camera.extrinsic);
        let (a, b) = (&file.camera, &served.camera);
        assert_eq!((a.width, a.height), (b.width, b.height));
        assert!(
            (a.fx - b.fx).abs() < 0.01 && (a.cx - b.cx).abs() < 1e-6,
            "{a:?} {b:?}"
        );
        assert_eq!(
            (a.depth_min_m, a.depth_max_m),
            (b.depth_min_m, b.depth_max_m)
        );
        assert_eq!(file.robot.radius_m, served.robot.radius_m);
        assert_eq!(file.robot.max_linear_mps, served.robot.max_linear_mps);
        assert_eq!(file.robot.max_angular_rps, served.robot.max_angular_rps);
        assert_eq!(file.robot.control_rate_hz, served.robot.control_rate_hz);
    }
}
