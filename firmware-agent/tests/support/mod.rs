//! Shared helpers for the integration tests: a synthetic room rendered for the shipped camera.
#![allow(dead_code)]

use instructnav_agent::config::AgentConfig;
use instructnav_agent::frame::{DepthView, Frame, Semantics};
use instructnav_agent::geom::Pose2;
use instructnav_agent::perception::synthetic::{BoxRoom, LabelledBox};

pub const LABELS: [&str; 2] = ["sofa", "tv_monitor"];

/// A 6 m x 5 m room with a sofa against the east wall and a tv on the north wall.
pub fn room() -> BoxRoom {
    BoxRoom {
        min: [-1.0, -2.5],
        max: [5.0, 2.5],
        height: 2.5,
        boxes: vec![
            LabelledBox {
                min: [4.0, -1.0, 0.0],
                max: [4.9, 1.0, 0.8],
                label: 1,
            },
            LabelledBox {
                min: [1.0, 2.3, 0.5],
                max: [2.2, 2.45, 1.2],
                label: 2,
            },
        ],
    }
}

pub fn render(cfg: &AgentConfig, pose: Pose2) -> (Vec<f32>, Vec<u16>) {
    let c = &cfg.camera;
    let mut depth = vec![0.0; c.width * c.height];
    let mut ids = vec![0; c.width * c.height];
    room().render(c, pose, &mut depth, &mut ids);
    (depth, ids)
}

/// A frame of the room rendered at `pose`, with its label image.
pub fn frame<'a>(
    cfg: &AgentConfig,
    stamp: f64,
    pose: Pose2,
    depth: &'a [f32],
    ids: &'a [u16],
) -> Frame<'a> {
    Frame {
        stamp,
        pose,
        width: cfg.camera.width,
        height: cfg.camera.height,
        depth: DepthView::Metres(depth),
        rgb: None,
        semantics: Semantics::LabelImage {
            ids,
            labels: &LABELS,
        },
    }
}

/// Runs `instructnav sim run --sim-config config/sim/small.toml ARGS --out OUT`, asserts it
/// succeeded (printing its stderr otherwise) and returns `OUT/summary.json`.
pub fn sim_run_small<S: AsRef<std::ffi::OsStr>>(
    args: impl IntoIterator<Item = S>,
    out: &std::path::Path,
) -> serde_json::Value {
    let small = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/sim/small.toml");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_instructnav"))
        .args(["sim", "run", "--sim-config", small])
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}
