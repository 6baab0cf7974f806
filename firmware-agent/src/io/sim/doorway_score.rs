//! How well the map's geometric doorways ([`crate::perception::doorways`]) match the house's true
//! doors (evaluation only: it reads the simulator's house).
//!
//! At an episode's end the doorway search runs on the agent's final map. A true door counts when
//! the map could show it: the cells at its centre, `clearance_m` to both sides through it, and
//! `min_width_m` beyond both of its edges along the wall are all seen (within [`PROBE_M`]). A found doorway and a
//! counted true door **match** when their centres are within [`MATCH_M`]. Precision = matched
//! found / found; recall = matched true / counted true.

use crate::map::{CellClass, WorldMap};
use crate::perception::doorways::{DoorwayConfig, DoorwayFinder};
use instructnav_sim::house::{House, DOOR_WIDTH};

/// Centres this close are the same door.
pub const MATCH_M: f32 = 0.5;
/// A probe point counts as seen when a cell this close to it is.
pub const PROBE_M: f32 = 0.1;

/// Counts of one episode (sums over a suite).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct DoorwayScore {
    pub found: usize,
    pub matched_found: usize,
    pub true_seen: usize,
    pub matched_true: usize,
}

impl DoorwayScore {
    pub fn add(&mut self, o: &DoorwayScore) {
        self.found += o.found;
        self.matched_found += o.matched_found;
        self.true_seen += o.true_seen;
        self.matched_true += o.matched_true;
    }

    pub fn precision(&self) -> Option<f64> {
        (self.found > 0).then(|| self.matched_found as f64 / self.found as f64)
    }

    pub fn recall(&self) -> Option<f64> {
        (self.true_seen > 0).then(|| self.matched_true as f64 / self.true_seen as f64)
    }
}

/// The score of `map` against `house`'s doors.
pub fn score(map: &WorldMap, cfg: &DoorwayConfig, house: &House) -> DoorwayScore {
    let mut finder = DoorwayFinder::new(cfg);
    finder.search(map);
    let found = finder.doorways();
    // Seen within [`PROBE_M`]: a wall face seen head-on lands its points in the cells in front of
    // the wall's centre line, not on it.
    let seen = |x: f32, y: f32| {
        let k = (PROBE_M / map.spec.resolution).ceil() as isize;
        (-k..=k).any(|dr| {
            (-k..=k).any(|dc| {
                let (x, y) = (
                    x + dc as f32 * map.spec.resolution,
                    y + dr as f32 * map.spec.resolution,
                );
                map.spec
                    .cell_of(x, y)
                    .is_some_and(|(r, c)| map.class(map.spec.index(r, c)) != CellClass::Unknown)
            })
        })
    };
    let along = DOOR_WIDTH / 2.0 + cfg.min_width_m;
    let doors: Vec<[f32; 2]> = house
        .doors
        .iter()
        .filter(|d| {
            let [x, y] = d.center;
            // The wall runs along x when `along_x`: the passage is along y.
            let (px, py, wx, wy) = if d.along_x {
                (0.0, cfg.clearance_m, along, 0.0)
            } else {
                (cfg.clearance_m, 0.0, 0.0, along)
            };
            seen(x, y)
                && seen(x + px, y + py)
                && seen(x - px, y - py)
                && seen(x + wx, y + wy)
                && seen(x - wx, y - wy)
        })
        .map(|d| d.center)
        .collect();
    let near = |a: [f32; 2], b: [f32; 2]| (a[0] - b[0]).hypot(a[1] - b[1]) <= MATCH_M;
    for f in found {
        if !doors.iter().any(|&d| near(f.center, d)) {
            tracing::debug!(
                "doorway at {:?} (width {:.2} m) matches no door",
                f.center,
                f.width_m
            );
        }
    }
    DoorwayScore {
        found: found.len(),
        matched_found: found
            .iter()
            .filter(|f| doors.iter().any(|&d| near(f.center, d)))
            .count(),
        true_seen: doors.len(),
        matched_true: doors
            .iter()
            .filter(|&&d| found.iter().any(|f| near(f.center, d)))
            .count(),
    }
}
