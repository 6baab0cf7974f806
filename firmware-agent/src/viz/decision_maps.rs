//! The value maps of one decision as PNGs (`NNN-fused.png`, and the four sources with `All`):
//! jet colours over the explored window, obstacles grey, unknown black, the path white, the robot
//! green, the waypoint magenta. Written by `sim run --maps` and `replay --maps`.

use super::{render_window, write_rgb_png, GridPicture};
use crate::Agent;
use std::path::Path;

/// Which value-map pictures to write per decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapPictures {
    None,
    Fused,
    All,
}

/// Writes decision `k`'s pictures into `dir` (created if needed); failures are logged, not fatal.
pub fn write_decision_maps(agent: &Agent, dir: &Path, k: usize, which: MapPictures) {
    if which == MapPictures::None {
        return;
    }
    if let Err(e) = std::fs::create_dir_all(dir) {
        tracing::warn!("cannot create {}: {e}", dir.display());
        return;
    }
    let v = &agent.planning.values;
    let spec = agent.map.spec;
    let robot = spec.cell_of(agent.pose().x, agent.pose().y);
    let waypoint = agent
        .last_outcome()
        .and_then(|o| o.waypoint)
        .map(|w| (w.row, w.col));
    let maps: [(&str, &[f32]); 5] = [
        ("fused", &v.fused),
        ("semantic", &v.semantic),
        ("action", &v.action),
        ("trajectory", &v.trajectory),
        ("intuition", &v.intuition),
    ];
    let n = if which == MapPictures::All { 5 } else { 1 };
    for (name, data) in maps.iter().take(n) {
        let pic = GridPicture {
            map: &agent.map,
            values: data,
            robot,
            waypoint,
            path: if *name == "fused" { agent.path() } else { &[] },
        };
        let (w, h, px) = render_window(&pic, agent.map.bounds(), 2);
        if let Err(e) = write_rgb_png(&dir.join(format!("{k:03}-{name}.png")), w, h, &px) {
            tracing::warn!("{e}");
        }
    }
}
