//! Trajectory value map `m_t` (paper Eq. 3-4): prefer places not visited yet.
//!
//! `d(p)` = Euclidean distance from navigable cell `p` to the nearest visited cell and
//! `C(p) = (d(p) - min d) / (max d - min d)` over navigable cells. No visited cell, or
//! `max d = min d`, gives 0. The reference-code profile adds the authors' `+1e-6` to the denominator.
//!
//! The distance field is kept between decisions. The visited set only grows, and the transform of a
//! union of seed sets is the minimum of their transforms, so when the map and the window are the
//! same as last time the field is updated exactly as `min(old, EDT(cells visited since))`: the new
//! cells root parabolas in a few columns only, while a long trajectory roots them in every column
//! (the slow case of the envelope). Any other change recomputes the field in full.

use super::edt::{squared_edt, squared_edt_rows, EdtScratch, Seeds};
use super::{fill_window, map_navigable, metres};
use crate::map::{GridSpec, Window, WorldMap};

/// What the cached field was computed from.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Key {
    epoch: u64,
    window: Window,
    /// Length of the map's visited log folded in, and its last entry (a check against a different
    /// map that happens to share the epoch).
    folded: usize,
    last: Option<u32>,
}

/// The squared distance field to the visited cells (cells²), kept across decisions.
#[derive(Debug, Clone)]
pub struct TrajectoryField {
    d2: Vec<f32>,
    /// Marks of the newly visited cells for the incremental transform; all 0 between calls.
    fresh: Vec<u8>,
    key: Option<Key>,
    /// Whether the last update was incremental (for tests and benchmarks).
    pub last_incremental: bool,
}

impl TrajectoryField {
    pub fn new(spec: &GridSpec) -> Self {
        Self {
            d2: vec![f32::INFINITY; spec.len()],
            fresh: vec![0; spec.len()],
            key: None,
            last_incremental: false,
        }
    }

    pub fn bytes(&self) -> usize {
        self.d2.capacity() * 4 + self.fresh.capacity()
    }

    /// Forget the field: the next update recomputes it in full.
    pub fn invalidate(&mut self) {
        self.key = None;
    }

    /// Brings the field up to date with `map` over `win` and returns the range of squared distances
    /// over navigable cells (`None` with no visited cell). `flags` carry [`super::cells::VISITED`];
    /// `scratch_d2` is overwritten.
    #[allow(clippy::too_many_arguments)]
    fn update(
        &mut self,
        map: &WorldMap,
        spec: &GridSpec,
        win: Window,
        flags: &[u8],
        nav: &[bool],
        edt: &mut EdtScratch,
        scratch_d2: &mut [f32],
    ) -> Option<(f32, f32)> {
        let log = map.visited_log();
        let key = Key {
            epoch: map.epoch(),
            window: win,
            folded: log.len(),
            last: log.last().copied(),
        };
        // A field with nothing folded in was never filled (no visited cell then): recompute.
        let incremental = self.key.filter(|k| {
            k.epoch == key.epoch
                && k.window == win
                && k.folded > 0
                && k.folded <= log.len()
                && log.get(k.folded - 1).copied() == k.last
        });
        self.last_incremental = incremental.is_some();
        self.key = Some(key);
        let Some(old) = incremental else {
            let seeds = Seeds {
                flags,
                mask: super::cells::VISITED,
            };
            return squared_edt(spec, win, edt, &mut self.d2, seeds, nav);
        };
        let cols = spec.cols;
        let new = &log[old.folded..];
        for &i in new {
            self.fresh[i as usize] = 1;
        }
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        let mut range = |r: usize, row: &[f32]| {
            let m = &nav[r * cols + win.c0..r * cols + win.c1];
            let (l, h) = super::lanes::masked_min_max(row, m);
            lo = if l < lo { l } else { lo };
            hi = if h > hi { h } else { hi };
        };
        let d2 = &mut self.d2;
        let seeds = Seeds {
            flags: &self.fresh,
            mask: 1,
        };
        let any_new = squared_edt_rows(spec, win, edt, scratch_d2, seeds, |r, row| {
            let kept = &mut d2[r * cols + win.c0..r * cols + win.c1];
            for (k, &x) in kept.iter_mut().zip(row) {
                *k = if x < *k { x } else { *k };
            }
            range(r, kept);
        });
        if !any_new {
            for r in win.r0..win.r1 {
                range(r, &d2[r * cols + win.c0..r * cols + win.c1]);
            }
        }
        for &i in new {
            self.fresh[i as usize] = 0;
        }
        Some((lo, hi))
    }
}

#[allow(clippy::too_many_arguments)]
pub fn compute(
    field: &mut TrajectoryField,
    map: &WorldMap,
    spec: &GridSpec,
    win: Window,
    reference: bool,
    flags: &[u8],
    nav: &[bool],
    edt: &mut EdtScratch,
    scratch_d2: &mut [f32],
    out: &mut [f32],
) {
    let range = field
        .update(map, spec, win, flags, nav, edt, scratch_d2)
        .and_then(|r| metres(r, spec));
    let (lo, span) = match range {
        Some((lo, hi)) if reference => (lo, hi - lo + 1e-6),
        Some((lo, hi)) if hi > lo => (lo, hi - lo),
        _ => {
            fill_window(out, spec, win, 0.0);
            return;
        }
    };
    map_navigable(spec, win, &field.d2, nav, out, |d| (d - lo) / span);
}

#[cfg(test)]
mod tests {
    use super::super::{Footprint, Pose2, ValueMaps, ValueQuery, Weights};
    use crate::config::ValueProfile;
    use crate::dcon::NavAction;
    use crate::map::{CellClass, GridSpec, WorldMap};

    /// Folding in the newly visited cells gives exactly the map a full recomputation gives, over a
    /// random walk; a cleared map or a grown window recomputes.
    #[test]
    fn incremental_field_equals_a_full_recomputation() {
        let spec = GridSpec {
            rows: 40,
            cols: 90,
            resolution: 0.1,
            origin: [0.0, 0.0],
        };
        let mut map = WorldMap::new(spec, 4, 4, 64);
        let mut rnd = crate::xorshift(0x1234_5678_9abc_def1u64);
        for r in 2..38 {
            for c in 3..85 {
                let class = if rnd().is_multiple_of(5) {
                    CellClass::Obstacle
                } else {
                    CellClass::Navigable
                };
                map.set_class((r, c), class);
            }
        }
        let q = |robot: Pose2| ValueQuery {
            robot,
            action: NavAction::Explore,
            landmark: None,
            intuition: None,
            profile: ValueProfile::Paper,
            weights: Weights::ONES,
            footprint: Footprint::NONE,
            approach_radius_m: 0.0,
        };
        let mut kept = ValueMaps::new(spec, 0.3);
        let (mut px, mut py) = (4.0f32, 2.0f32);
        for step in 0..40 {
            for _ in 0..(step % 4) {
                px = (px + (rnd() % 5) as f32 * 0.1 - 0.2).clamp(0.4, 8.4);
                py = (py + (rnd() % 5) as f32 * 0.1 - 0.2).clamp(0.3, 3.7);
                map.push_pose(px, py, 0.0);
            }
            let robot = Pose2 {
                x: px,
                y: py,
                yaw: 0.0,
            };
            kept.compute(&map, &q(robot));
            let mut fresh = ValueMaps::new(spec, 0.3);
            fresh.compute(&map, &q(robot));
            assert!(!fresh.trajectory_field.last_incremental);
            if step > 1 {
                assert!(kept.trajectory_field.last_incremental, "step {step}");
            }
            assert_eq!(kept.trajectory, fresh.trajectory, "step {step}");
        }
        // A grown window recomputes in full, and is still right.
        map.set_class((39, 89), CellClass::Navigable);
        let robot = Pose2 {
            x: px,
            y: py,
            yaw: 0.0,
        };
        kept.compute(&map, &q(robot));
        assert!(!kept.trajectory_field.last_incremental);
        let mut fresh = ValueMaps::new(spec, 0.3);
        fresh.compute(&map, &q(robot));
        assert_eq!(kept.trajectory, fresh.trajectory);
        // A cleared map starts over.
        map.clear();
        map.set_class((5, 5), CellClass::Navigable);
        map.set_class((5, 6), CellClass::Navigable);
        map.push_pose(0.55, 3.45, 0.0);
        kept.compute(&map, &q(robot));
        assert!(!kept.trajectory_field.last_incremental);
    }
}
