//! The four value maps of InstructNav and their fusion (paper Sec. 3.3, Eq. 1-4).
//!
//! Every map lives on the explored navigable cells and is in [0, 1]; cells that are not navigable are
//! 0 in every map. Distances are Euclidean between cell centres, in metres, from the exact EDT in
//! [`edt`]. All buffers are allocated in [`ValueMaps::new`]; [`ValueMaps::compute`] allocates nothing.
//! Work is restricted to the window of cells ever seen: cells outside it are unknown, hence 0, and every
//! seed of every transform lies inside it, so the result is the same as over the whole grid.

pub mod action;
pub mod cells;
pub mod clearance;
pub mod edt;
pub mod fusion;
pub mod intuition;
pub mod lanes;
pub mod reach;
pub mod semantic;
pub mod trajectory;

use crate::dcon::NavAction;
use crate::geom::Pose2;
use crate::map::{GridSpec, LabelId, Window, WorldMap};
use crate::params::{in_range, ParamError, Params};
pub use crate::plan::Footprint;
use edt::EdtScratch;

/// The view direction the multimodal model picked, as a cone on the floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntuitionCone {
    /// World yaw of the chosen view's optical axis.
    pub yaw: f32,
    /// Full horizontal field of view, radians.
    pub hfov: f32,
    /// Depth range, metres.
    pub range: f32,
}

/// Per-source weights of the fusion `m = w_i m_i + w_a m_a + w_t m_t + w_s m_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights {
    pub semantic: f32,
    pub action: f32,
    pub trajectory: f32,
    pub intuition: f32,
}

impl Weights {
    pub const ONES: Weights = Weights {
        semantic: 1.0,
        action: 1.0,
        trajectory: 1.0,
        intuition: 1.0,
    };
    /// The authors' code averages the four maps.
    pub const REFERENCE_CODE: Weights = Weights {
        semantic: 0.25,
        action: 0.25,
        trajectory: 0.25,
        intuition: 0.25,
    };
}

/// What one decision asks of the value maps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValueQuery {
    pub robot: Pose2,
    /// Already normalised (no `Enter` / `Exit`).
    pub action: NavAction,
    /// The aligned landmark, `None` when it is not an observed label (the semantic map is then 0).
    pub landmark: Option<LabelId>,
    pub intuition: Option<IntuitionCone>,
    pub profile: ValueProfile,
    /// Used by the `paper` profile; `reference-code` always averages.
    pub weights: Weights,
    /// Where the robot fits: waypoint candidates are the cells it can reach on them.
    pub footprint: Footprint,
    /// Approach: the waypoint is the best reachable cell within this many metres of the landmark
    /// when there is one, else the argmax over the whole map; 0 takes the whole map's argmax, as
    /// the paper does. Off without a semantic weight (the ablation removes the landmark's pull).
    pub approach_radius_m: f32,
}

/// The chosen waypoint: the argmax of the fused map.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Waypoint {
    pub row: usize,
    pub col: usize,
    pub x: f32,
    pub y: f32,
    pub value: f32,
}

/// Wall time of each stage of the last [`ValueMaps::compute`], in microseconds: where a decision's
/// time goes, for the benchmark and for anyone tuning the arena size.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    pub classify_us: f32,
    pub clearance_us: f32,
    pub semantic_us: f32,
    pub trajectory_us: f32,
    pub action_us: f32,
    pub intuition_us: f32,
    pub reachable_us: f32,
    pub fuse_us: f32,
    pub argmax_us: f32,
}

impl StageTimes {
    pub fn total_us(&self) -> f32 {
        self.named().iter().map(|(_, t)| t).sum()
    }

    pub fn named(&self) -> [(&'static str, f32); 9] {
        [
            ("classify", self.classify_us),
            ("clearance", self.clearance_us),
            ("semantic", self.semantic_us),
            ("trajectory", self.trajectory_us),
            ("action", self.action_us),
            ("intuition", self.intuition_us),
            ("reachable", self.reachable_us),
            ("fuse", self.fuse_us),
            ("argmax", self.argmax_us),
        ]
    }
}

/// Microseconds since the previous lap.
struct Lap(std::time::Instant);

impl Lap {
    fn next(&mut self) -> f32 {
        let now = std::time::Instant::now();
        let us = (now - self.0).as_secs_f32() * 1e6;
        self.0 = now;
        us
    }
}

/// The reference code's semantic cut-off: cells farther than this from the landmark get 0.
pub const REFERENCE_SEMANTIC_CUTOFF_M: f32 = 1.5;
/// The reference code zeroes the fused map this close to an obstacle.
pub const REFERENCE_OBSTACLE_CLEARANCE_M: f32 = 0.25;
/// The reference code clips the fused map on navigable cells to this range.
pub const REFERENCE_CLIP: (f32, f32) = (0.1, 1.0);

/// The value-map arena: one f32 grid per map plus the distance scratch.
#[derive(Debug, Clone)]
pub struct ValueMaps {
    pub spec: GridSpec,
    pub semantic: Vec<f32>,
    pub action: Vec<f32>,
    pub trajectory: Vec<f32>,
    pub intuition: Vec<f32>,
    pub fused: Vec<f32>,
    /// Distance from each cell to the nearest obstacle cell in metres, exact up to
    /// [`clearance_cap_m`](Self::clearance_cap_m) and infinite beyond (or with no obstacle).
    pub obstacle_dist: Vec<f32>,
    clearance_cap_cells: usize,
    /// 1 on navigable cells, 0 elsewhere, for the current window.
    pub navigable: Vec<bool>,
    /// Navigable cells the robot fits on ([`Footprint`]) connected to the robot's cell (8-connected,
    /// no corner cutting): the only waypoint candidates, since a waypoint the robot cannot reach is
    /// no plan.
    pub reachable: Vec<bool>,
    reach: reach::ReachScratch,
    cells: cells::CellFlags,
    /// The distance field behind the trajectory map, kept across decisions.
    pub trajectory_field: trajectory::TrajectoryField,
    /// The obstacle clearance behind `obstacle_dist`, kept across decisions.
    pub clearance_field: clearance::ClearanceField,
    dist: Vec<f32>,
    edt: EdtScratch,
    /// Per row of the grid: the largest fused value over its reachable cells (last compute).
    row_max: Vec<f32>,
    /// The largest fused value over navigable cells (0 when there is none), for the planner.
    fused_max: f32,
    window: Window,
    /// The footprint of the last compute, handed to the planner with the maps.
    footprint: Footprint,
    /// Stage timings of the last [`compute`](Self::compute).
    pub times: StageTimes,
    written_semantic: Written,
    written_action: Written,
    written_intuition: Written,
}

impl ValueMaps {
    /// `clearance_cap_m`: how far obstacle distances must be exact (the planner's radius plus
    /// inflation margin; at least the reference profile's 0.25 m).
    pub fn new(spec: GridSpec, clearance_cap_m: f32) -> Self {
        let n = spec.len();
        let cap = (clearance_cap_m.max(REFERENCE_OBSTACLE_CLEARANCE_M) / spec.resolution).ceil()
            as usize
            + 1;
        Self {
            clearance_cap_cells: cap,
            spec,
            semantic: vec![0.0; n],
            action: vec![0.0; n],
            trajectory: vec![0.0; n],
            intuition: vec![0.0; n],
            fused: vec![0.0; n],
            obstacle_dist: vec![f32::INFINITY; n],
            navigable: vec![false; n],
            reachable: vec![false; n],
            reach: reach::ReachScratch::new(&spec),
            cells: cells::CellFlags::new(&spec),
            trajectory_field: trajectory::TrajectoryField::new(&spec),
            clearance_field: clearance::ClearanceField::new(&spec, cap),
            dist: vec![0.0; n],
            edt: EdtScratch::new(&spec, cap),
            row_max: vec![f32::NEG_INFINITY; spec.rows],
            fused_max: 0.0,
            footprint: Footprint::NONE,
            times: StageTimes::default(),
            written_semantic: Written::default(),
            written_action: Written::default(),
            written_intuition: Written::default(),
            window: Window {
                r0: 0,
                c0: 0,
                r1: 0,
                c1: 0,
            },
        }
    }

    pub fn memory(&self) -> [(&'static str, usize); 2] {
        let grids = self.semantic.capacity()
            + self.action.capacity()
            + self.trajectory.capacity()
            + self.intuition.capacity()
            + self.fused.capacity()
            + self.obstacle_dist.capacity()
            + self.dist.capacity();
        [
            (
                "values.grids",
                grids * 4 + self.navigable.capacity() + self.reachable.capacity(),
            ),
            (
                "values.scratch",
                self.edt.bytes()
                    + self.reach.bytes()
                    + self.cells.bytes()
                    + self.trajectory_field.bytes()
                    + self.clearance_field.bytes(),
            ),
        ]
    }

    /// What the planner needs from the last [`compute`](Self::compute).
    pub fn plan_grid(&self) -> crate::plan::PlanGrid<'_> {
        crate::plan::PlanGrid {
            navigable: &self.navigable,
            fused: &self.fused,
            fused_max: self.fused_max,
            obstacle_dist: &self.obstacle_dist,
            window: self.window,
            footprint: self.footprint,
        }
    }

    /// Obstacle distances are exact up to this many metres.
    pub fn clearance_cap_m(&self) -> f32 {
        self.clearance_cap_cells as f32 * self.spec.resolution
    }

    /// The window the last [`compute`](Self::compute) covered.
    pub fn window(&self) -> Window {
        self.window
    }

    /// Recomputes every map for `q` on `map` and returns the argmax waypoint (`None` when no cell is
    /// navigable yet).
    pub fn compute(&mut self, map: &WorldMap, q: &ValueQuery) -> Option<Waypoint> {
        let win = map.bounds();
        if !win.holds(&self.window) {
            // The map was cleared or recentred: forget values outside the new window.
            self.zero(self.window);
        }
        self.window = win;
        if win.is_empty() {
            self.fused_max = 0.0;
            return None;
        }
        let spec = self.spec;
        let mut lap = Lap(std::time::Instant::now());
        let mut t = StageTimes::default();
        self.cells
            .classify(map, win, q.landmark, &mut self.navigable);
        t.classify_us = lap.next();
        let flags = &self.cells.flags;
        // Obstacle clearance (used by the reference profile and by the planner's inflation).
        self.clearance_field.update(
            &spec,
            win,
            self.clearance_cap_cells,
            &mut self.edt,
            &mut self.obstacle_dist,
            edt::Seeds {
                flags,
                mask: cells::OBSTACLE,
            },
        );
        t.clearance_us = lap.next();

        let reference = q.profile == ValueProfile::ReferenceCode;
        let scale = semantic::compute(
            &spec,
            win,
            q.landmark.is_some(),
            reference.then_some(REFERENCE_SEMANTIC_CUTOFF_M),
            flags,
            &self.navigable,
            &mut self.edt,
            &mut self.dist,
            &mut self.semantic,
            &mut self.written_semantic,
        );
        t.semantic_us = lap.next();
        trajectory::compute(
            &mut self.trajectory_field,
            map,
            &spec,
            win,
            reference,
            flags,
            &self.navigable,
            &mut self.edt,
            &mut self.dist,
            &mut self.trajectory,
        );
        t.trajectory_us = lap.next();
        action::compute(
            &spec,
            win,
            q.robot,
            q.action,
            flags,
            &self.navigable,
            &mut self.action,
            &mut self.written_action,
        );
        t.action_us = lap.next();
        intuition::compute(
            &spec,
            win,
            q.robot,
            q.intuition,
            &self.navigable,
            &mut self.intuition,
            &mut self.written_intuition,
        );
        t.intuition_us = lap.next();
        self.footprint = q.footprint;
        self.flood_reachable(win, q.robot);
        t.reachable_us = lap.next();
        let weights = if reference {
            Weights::REFERENCE_CODE
        } else {
            q.weights
        };
        let best = fusion::fuse(self, win, weights, reference);
        t.fuse_us = lap.next();
        let mut waypoint = best.and_then(|best| {
            fusion::argmax(
                &self.fused,
                &self.reachable,
                &self.row_max,
                best,
                &spec,
                win,
                q.robot,
            )
        });
        let near = scale
            .filter(|_| {
                q.action == NavAction::Approach
                    && q.approach_radius_m > 0.0
                    && (reference || weights.semantic > 0.0)
            })
            .map(|s| s.value_within(q.approach_radius_m));
        if let (Some(near), Some(w)) = (near, waypoint) {
            // The trajectory map, normalised over the whole map, outweighs the semantic map's
            // slope near the landmark and sent approach waypoints to far corners of the house.
            if self.semantic[spec.index(w.row, w.col)] < near {
                let (reachable, semantic) = (&self.reachable, &self.semantic);
                let k = (q.approach_radius_m / spec.resolution).ceil() as usize + 1;
                waypoint = fusion::argmax_where(
                    &self.fused,
                    |i| reachable[i] && semantic[i] >= near,
                    &spec,
                    self.cells.landmark_bounds.grown(k, &win),
                    q.robot,
                )
                .or(waypoint);
            }
        }
        t.argmax_us = lap.next();
        self.times = t;
        waypoint
    }

    /// Marks the navigable cells of `win` the robot can reach ([`reach`]). A robot off the grid or
    /// outside the window reaches nothing.
    fn flood_reachable(&mut self, win: Window, robot: Pose2) {
        let spec = self.spec;
        match spec.cell_of(robot.x, robot.y).filter(|&c| win.contains(c)) {
            Some(start) => reach::fill_reachable(
                &spec,
                win,
                &self.navigable,
                &self.obstacle_dist,
                self.footprint,
                start,
                &mut self.reach,
                &mut self.reachable,
            ),
            None => for_window(win, &spec, |i| self.reachable[i] = false),
        }
    }

    /// New episode: same grid size, possibly a new origin; clears every map in place.
    pub fn reset(&mut self, spec: GridSpec) {
        assert_eq!(
            (spec.rows, spec.cols),
            (self.spec.rows, self.spec.cols),
            "grid size is fixed"
        );
        self.spec = spec;
        self.zero(spec.full_window());
        self.window = Window {
            r0: 0,
            c0: 0,
            r1: 0,
            c1: 0,
        };
    }

    fn zero(&mut self, w: Window) {
        let spec = self.spec;
        self.trajectory_field.invalidate();
        self.clearance_field.invalidate();
        self.written_semantic = Written::default();
        self.written_action = Written::default();
        self.written_intuition = Written::default();
        for_window(w, &spec, |i| {
            self.semantic[i] = 0.0;
            self.action[i] = 0.0;
            self.trajectory[i] = 0.0;
            self.intuition[i] = 0.0;
            self.fused[i] = 0.0;
            self.navigable[i] = false;
            self.reachable[i] = false;
            self.obstacle_dist[i] = f32::INFINITY;
        });
    }
}

/// Calls `f` on every cell index of `w`, row-major.
#[inline]
pub(crate) fn for_window(w: Window, spec: &GridSpec, mut f: impl FnMut(usize)) {
    for r in w.r0..w.r1 {
        let base = r * spec.cols;
        for c in w.c0..w.c1 {
            f(base + c);
        }
    }
}

/// The part of a value map that may hold non-zero values; the rest is 0 (a map is only written
/// inside the window, and zeroed over it when the window is given up). A map that comes out all
/// zero — no landmark, an Approach's action map, no intuition — then clears only what was written
/// since it was last zero, not the whole window (2.5 MB of stores each on the 800 x 800 grid).
#[derive(Debug, Clone, Copy, Default)]
pub struct Written(pub(crate) Window);

impl Written {
    /// Zeroes what may be non-zero; the map is all zero after.
    pub(crate) fn zero(&mut self, out: &mut [f32], spec: &GridSpec) {
        fill_window(out, spec, self.0, 0.0);
        self.0 = Window::default();
    }
}

/// Sets every cell of `w` to `v`.
pub(crate) fn fill_window(out: &mut [f32], spec: &GridSpec, w: Window, v: f32) {
    for r in w.r0..w.r1 {
        out[r * spec.cols + w.c0..r * spec.cols + w.c1].fill(v);
    }
}

/// A range of squared cell distances in metres (`sqrt` is monotonic, so this is the range of the
/// metric distances); `None` when it is empty (no navigable cell).
pub(crate) fn metres((lo, hi): (f32, f32), spec: &GridSpec) -> Option<(f32, f32)> {
    let res = spec.resolution;
    (lo <= hi).then(|| (lo.sqrt() * res, hi.sqrt() * res))
}

/// `out = f(d)` on navigable cells of `w` and 0 elsewhere, where `d = sqrt(d2) · resolution` is the
/// metric distance of the cell. `f` should be branch-free (selects) so the row loop vectorises.
#[inline]
pub(crate) fn map_navigable(
    spec: &GridSpec,
    w: Window,
    d2: &[f32],
    nav: &[bool],
    out: &mut [f32],
    f: impl Fn(f32) -> f32,
) {
    let res = spec.resolution;
    for r in w.r0..w.r1 {
        let row = r * spec.cols + w.c0..r * spec.cols + w.c1;
        let cells = out[row.clone()]
            .iter_mut()
            .zip(&d2[row.clone()])
            .zip(&nav[row]);
        for ((o, &d2), &n) in cells {
            let v = f(d2.sqrt() * res);
            *o = if n { v } else { 0.0 };
        }
    }
}

/// `out = 1` on navigable cells of `w` other than the robot's own where `inside(dx, dy, d²)` holds
/// for the offset `(dx, dy)` from the robot to the cell centre, 0 elsewhere.
#[inline]
pub(crate) fn mark_bearing(
    spec: &GridSpec,
    w: Window,
    robot: Pose2,
    nav: &[bool],
    out: &mut [f32],
    inside: impl Fn(f32, f32, f32) -> bool,
) {
    let (ox, res) = (spec.origin[0], spec.resolution);
    for r in w.r0..w.r1 {
        let base = r * spec.cols;
        let dy = spec.center(r, 0)[1] - robot.y;
        let cells = (w.c0 as i32..w.c1 as i32)
            .zip(&nav[base + w.c0..base + w.c1])
            .zip(&mut out[base + w.c0..base + w.c1]);
        // Same arithmetic as `GridSpec::center`, on i32 columns so the conversion vectorises.
        for ((c, &n), o) in cells {
            let dx = (ox + (c as f32 + 0.5) * res) - robot.x;
            let d2 = dx * dx + dy * dy;
            *o = (n & (d2 >= 1e-12) & inside(dx, dy, d2)) as u8 as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::{wrap_angle, Cone};

    /// One `ValueMaps` kept over a sequence of decisions — actions, landmark or none, intuition or
    /// none, an approach radius, a growing window — gives exactly the maps and the waypoint of a
    /// fresh one each time (the kept fields and the zeroing of only what was written).
    #[test]
    fn kept_maps_equal_fresh_maps_over_mixed_decisions() {
        use crate::map::CellClass;
        let spec = GridSpec {
            rows: 50,
            cols: 70,
            resolution: 0.1,
            origin: [0.0, 0.0],
        };
        let mut map = WorldMap::new(spec, 4, 4, 64);
        let sofa = map.labels.intern("sofa").unwrap();
        let inst = map.new_object(sofa, 0).unwrap();
        let mut rnd = crate::xorshift(0x2545_f491_4f6c_dd1du64);
        let reveal =
            |map: &mut WorldMap, rows: std::ops::Range<usize>, rnd: &mut dyn FnMut() -> u64| {
                for r in rows {
                    for c in 5..65 {
                        match rnd() % 12 {
                            0 => map.set_class((r, c), CellClass::Obstacle),
                            1 if r > 20 => map.assign_object((r, c), inst, 0),
                            _ => map.set_class((r, c), CellClass::Navigable),
                        }
                    }
                }
            };
        reveal(&mut map, 10..25, &mut rnd);
        let mut kept = ValueMaps::new(spec, 0.3);
        for step in 0..36 {
            if step % 6 == 5 {
                // The window grows (and with it, once, the sofa appears).
                let r0 = 25 + step / 6 * 4;
                reveal(&mut map, r0..r0 + 4, &mut rnd);
            }
            let robot = Pose2 {
                x: 1.0 + (rnd() % 40) as f32 * 0.1,
                y: 3.0 + (rnd() % 10) as f32 * 0.1,
                yaw: (rnd() % 628) as f32 * 0.01,
            };
            map.push_pose(robot.x, robot.y, robot.yaw);
            let action = NavAction::ALL[(rnd() % NavAction::ALL.len() as u64) as usize]
                .normalise(None)
                .0;
            let q = ValueQuery {
                robot,
                action,
                landmark: (!rnd().is_multiple_of(3)).then_some(sofa),
                intuition: rnd().is_multiple_of(2).then(|| IntuitionCone {
                    yaw: (rnd() % 628) as f32 * 0.01,
                    hfov: 1.38,
                    range: 1.5,
                }),
                profile: ValueProfile::Paper,
                weights: Weights::ONES,
                footprint: Footprint::NONE,
                approach_radius_m: if step % 2 == 0 { 0.8 } else { 0.0 },
            };
            let wk = kept.compute(&map, &q);
            let mut fresh = ValueMaps::new(spec, 0.3);
            let wf = fresh.compute(&map, &q);
            assert_eq!(wk, wf, "step {step}");
            for (name, k, f) in [
                ("semantic", &kept.semantic, &fresh.semantic),
                ("action", &kept.action, &fresh.action),
                ("trajectory", &kept.trajectory, &fresh.trajectory),
                ("intuition", &kept.intuition, &fresh.intuition),
                ("fused", &kept.fused, &fresh.fused),
            ] {
                assert!(k == f, "step {step}: {name} differs ({action:?})");
            }
        }
    }

    /// The bit-row flood fill against a plain 8-connected, no-corner-cutting BFS, on random grids
    /// and windows wider than one 64-cell word, with the robot on open and on blocked cells.
    #[test]
    fn flood_reachable_matches_a_plain_bfs() {
        let spec = GridSpec {
            rows: 23,
            cols: 150,
            resolution: 0.1,
            origin: [0.0, 0.0],
        };
        let mut rnd = crate::xorshift(0x9e37_79b9_7f4a_7c15u64);
        for trial in 0..200 {
            let mut v = ValueMaps::new(spec, 0.3);
            let density = 10 + (trial % 5) as u64 * 10;
            for b in v.navigable.iter_mut() {
                *b = rnd() % 100 >= density;
            }
            let (r0, c0) = ((rnd() % 5) as usize, (rnd() % 70) as usize);
            let win = Window {
                r0,
                c0,
                r1: spec.rows - (rnd() % 4) as usize,
                c1: spec.cols - (rnd() % 8) as usize,
            };
            let (sr, sc) = (
                win.r0 + (rnd() as usize % win.rows()),
                win.c0 + (rnd() as usize % win.cols()),
            );
            let [x, y] = spec.center(sr, sc);
            v.flood_reachable(win, Pose2 { x, y, yaw: 0.0 });
            // Reference.
            let start = spec.index(sr, sc);
            let open = |i: usize| v.navigable[i] || i == start;
            let mut seen = vec![false; spec.len()];
            let mut queue = vec![(sr, sc)];
            seen[start] = true;
            while let Some((r, c)) = queue.pop() {
                for dr in -1i32..=1 {
                    for dc in -1i32..=1 {
                        let (nr, nc) = (r as i32 + dr, c as i32 + dc);
                        if (dr, dc) == (0, 0)
                            || nr < win.r0 as i32
                            || nc < win.c0 as i32
                            || nr >= win.r1 as i32
                            || nc >= win.c1 as i32
                        {
                            continue;
                        }
                        let (nr, nc) = (nr as usize, nc as usize);
                        let j = spec.index(nr, nc);
                        let corner_ok = dr == 0
                            || dc == 0
                            || (open(spec.index(r, nc)) && open(spec.index(nr, c)));
                        if !seen[j] && open(j) && corner_ok {
                            seen[j] = true;
                            queue.push((nr, nc));
                        }
                    }
                }
            }
            seen[start] = v.navigable[start];
            for r in win.r0..win.r1 {
                for c in win.c0..win.c1 {
                    let i = spec.index(r, c);
                    assert_eq!(v.reachable[i], seen[i], "trial {trial}, cell ({r}, {c})");
                }
            }
        }
    }

    #[test]
    fn cone_matches_atan2_including_edges() {
        for centre in [0.0f32, 0.7, -2.0, 3.1] {
            for half in [0.3f32, std::f32::consts::FRAC_PI_4, 1.2, 2.0, 3.0] {
                let cone = Cone::new(centre, half);
                for k in 0..720 {
                    let a = k as f32 * std::f32::consts::TAU / 720.0;
                    let (dx, dy) = (a.cos() * 2.0, a.sin() * 2.0);
                    let off = wrap_angle(a - centre).abs();
                    if (off - half).abs() > 1e-3 {
                        assert_eq!(
                            cone.contains(dx, dy),
                            off <= half,
                            "centre {centre} half {half} angle {a}"
                        );
                    }
                }
                // Exactly on the edge counts as inside.
                let e = centre + half;
                assert!(cone.contains(e.cos(), e.sin()));
            }
        }
        // Grid diagonals are on the ±45° edge of an axis-aligned sector.
        assert!(Cone::new(0.0, std::f32::consts::FRAC_PI_4).contains(1.0, -1.0));
        assert!(
            Cone::new(std::f32::consts::FRAC_PI_2, std::f32::consts::FRAC_PI_4).contains(-2.0, 2.0)
        );
    }
}

/// Which formulation of the value maps to use.
#[derive(Debug, Clone, Copy, serde::Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ValueProfile {
    /// Eq. 1-4 of the paper, fused with the configured weights.
    #[default]
    Paper,
    /// The authors' released code: weights 0.25, semantic cut-off 1.5 m, fused map clipped to [0.1, 1],
    /// cells within 0.25 m of an obstacle zeroed.
    ReferenceCode,
}

/// `[values]`: the value-map formulation, the fusion weights and the approach radius.
#[derive(Debug, Clone, serde::Deserialize, PartialEq)]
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

impl Params for ValuesConfig {
    fn validate(&self) -> Result<(), ParamError> {
        for (key, w) in [
            ("w_semantic", self.w_semantic),
            ("w_action", self.w_action),
            ("w_trajectory", self.w_trajectory),
            ("w_intuition", self.w_intuition),
        ] {
            in_range(key, w, 0.0, 100.0)?;
        }
        in_range("approach_radius_m", self.approach_radius_m, 0.0, 100.0)
    }
}
