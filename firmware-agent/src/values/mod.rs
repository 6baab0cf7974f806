//! The four value maps of InstructNav and their fusion (paper Sec. 3.3, Eq. 1-4).
//!
//! Every map lives on the explored navigable cells and is in [0, 1]; cells that are not navigable are
//! 0 in every map. Distances are Euclidean between cell centres, in metres, from the exact EDT in
//! [`edt`]. All buffers are allocated in [`ValueMaps::new`]; [`ValueMaps::compute`] allocates nothing.
//! Work is restricted to the window of cells ever seen: cells outside it are unknown, hence 0, and every
//! seed of every transform lies inside it, so the result is the same as over the whole grid.

pub mod action;
pub mod edt;
pub mod fusion;
pub mod intuition;
pub mod semantic;
pub mod trajectory;

use crate::config::ValueProfile;
use crate::dcon::NavAction;
use crate::map::{CellClass, GridSpec, LabelId, Window, WorldMap};
use edt::EdtScratch;

/// A planar pose in the map frame (REP-103: x forward/east, y left/north, yaw counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose2 {
    pub x: f32,
    pub y: f32,
    pub yaw: f32,
}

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
    row_buf: Vec<f32>,
    /// 1 on navigable cells, 0 elsewhere, for the current window.
    pub navigable: Vec<bool>,
    /// Navigable cells connected to the robot's cell (8-connected, no corner cutting): the only
    /// waypoint candidates, since a waypoint the robot cannot reach is no plan.
    pub reachable: Vec<bool>,
    queue: Vec<u32>,
    dist: Vec<f32>,
    edt: EdtScratch,
    window: Window,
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
            row_buf: Vec::with_capacity(spec.cols + 2 * cap),
            spec,
            semantic: vec![0.0; n],
            action: vec![0.0; n],
            trajectory: vec![0.0; n],
            intuition: vec![0.0; n],
            fused: vec![0.0; n],
            obstacle_dist: vec![f32::INFINITY; n],
            navigable: vec![false; n],
            reachable: vec![false; n],
            queue: Vec::with_capacity(n),
            dist: vec![0.0; n],
            edt: EdtScratch::new(&spec),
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
                (grids + self.row_buf.capacity()) * 4 + self.navigable.capacity(),
            ),
            ("values.edt_scratch", self.edt.bytes()),
        ]
    }

    /// What the planner needs from the last [`compute`](Self::compute).
    pub fn plan_grid(&self) -> crate::plan::PlanGrid<'_> {
        crate::plan::PlanGrid {
            navigable: &self.navigable,
            fused: &self.fused,
            obstacle_dist: &self.obstacle_dist,
            window: self.window,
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
        if !win_contains(&win, &self.window) {
            // The map was cleared or recentred: forget values outside the new window.
            self.zero(self.window);
        }
        self.window = win;
        if win.is_empty() {
            return None;
        }
        let spec = self.spec;
        for r in win.r0..win.r1 {
            for c in win.c0..win.c1 {
                let i = spec.index(r, c);
                self.navigable[i] = map.is_navigable(i);
            }
        }
        // Obstacle clearance (used by the reference profile and by the planner's inflation).
        edt::bounded_distance(
            &spec,
            win,
            self.clearance_cap_cells,
            &mut self.row_buf,
            &mut self.obstacle_dist,
            |i| map.class(i) == CellClass::Obstacle,
        );

        let reference = q.profile == ValueProfile::ReferenceCode;
        semantic::compute(
            map,
            &spec,
            win,
            q.landmark,
            reference.then_some(REFERENCE_SEMANTIC_CUTOFF_M),
            &self.navigable,
            &mut self.edt,
            &mut self.dist,
            &mut self.semantic,
        );
        trajectory::compute(
            map,
            &spec,
            win,
            reference,
            &self.navigable,
            &mut self.edt,
            &mut self.dist,
            &mut self.trajectory,
        );
        action::compute(
            map,
            &spec,
            win,
            q.robot,
            q.action,
            &self.navigable,
            &mut self.action,
        );
        intuition::compute(
            &spec,
            win,
            q.robot,
            q.intuition,
            &self.navigable,
            &mut self.intuition,
        );
        let weights = if reference {
            Weights::REFERENCE_CODE
        } else {
            q.weights
        };
        fusion::fuse(self, win, weights, reference);
        self.flood_reachable(win, q.robot);
        fusion::argmax(&self.fused, &self.reachable, &spec, win, q.robot)
    }

    /// Marks the navigable cells of `win` connected to the robot's cell (breadth-first, in the
    /// preallocated queue). A robot off the grid reaches nothing.
    fn flood_reachable(&mut self, win: Window, robot: Pose2) {
        let spec = self.spec;
        for_window(win, &spec, |i| self.reachable[i] = false);
        let Some((r0, c0)) = spec.cell_of(robot.x, robot.y) else {
            return;
        };
        if !win.contains((r0, c0)) {
            return;
        }
        let start = spec.index(r0, c0);
        self.queue.clear();
        self.queue.push(start as u32);
        self.reachable[start] = true;
        let cols = spec.cols;
        // 8-connected, diagonals only between two open orthogonal neighbours. Offsets in index
        // space: interior cells (not on the window's border) need no bounds checks per neighbour.
        let (n, s_, w, e) = (-(cols as isize), cols as isize, -1isize, 1isize);
        let orth = [n, s_, w, e];
        let diag = [
            (n + w, n, w),
            (n + e, n, e),
            (s_ + w, s_, w),
            (s_ + e, s_, e),
        ];
        let mut head = 0;
        while head < self.queue.len() {
            let i = self.queue[head] as usize;
            head += 1;
            let (r, c) = spec.cell_of_index(i);
            let interior = r > win.r0 && r + 1 < win.r1 && c > win.c0 && c + 1 < win.c1;
            if interior {
                let open = |j: usize, nav: &[bool]| nav[j] || j == start;
                for d in orth {
                    let j = (i as isize + d) as usize;
                    if !self.reachable[j] && open(j, &self.navigable) {
                        self.reachable[j] = true;
                        self.queue.push(j as u32);
                    }
                }
                for (d, a, b) in diag {
                    let j = (i as isize + d) as usize;
                    if self.reachable[j] || !open(j, &self.navigable) {
                        continue;
                    }
                    let (ja, jb) = ((i as isize + a) as usize, (i as isize + b) as usize);
                    if open(ja, &self.navigable) && open(jb, &self.navigable) {
                        self.reachable[j] = true;
                        self.queue.push(j as u32);
                    }
                }
                continue;
            }
            self.expand_border(r, c, win, start);
        }
        // The robot's own cell is a candidate only if it is navigable.
        self.reachable[start] = self.navigable[start];
    }

    /// [`Self::flood_reachable`]'s step for a cell on the window's border (bounds checked).
    fn expand_border(&mut self, r: usize, c: usize, win: Window, start: usize) {
        let spec = self.spec;
        let ok = |i: usize, nav: &[bool]| nav[i] || i == start;
        for (dr, dc) in crate::map::grid::NEIGHBOURS_8 {
            let (nr, nc) = (r as isize + dr, c as isize + dc);
            if nr < win.r0 as isize
                || nc < win.c0 as isize
                || nr >= win.r1 as isize
                || nc >= win.c1 as isize
            {
                continue;
            }
            let j = spec.index(nr as usize, nc as usize);
            if self.reachable[j] || !ok(j, &self.navigable) {
                continue;
            }
            if dr != 0 && dc != 0 {
                let a = spec.index(r, nc as usize);
                let b = spec.index(nr as usize, c);
                if !(ok(a, &self.navigable) && ok(b, &self.navigable)) {
                    continue;
                }
            }
            self.reachable[j] = true;
            // Capacity is the grid size and each cell enters once: never reallocates.
            self.queue.push(j as u32);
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

fn win_contains(outer: &Window, inner: &Window) -> bool {
    inner.is_empty()
        || (outer.r0 <= inner.r0
            && outer.c0 <= inner.c0
            && outer.r1 >= inner.r1
            && outer.c1 >= inner.c1)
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

/// Min and max of `dist` over navigable cells of `w` (`None` if there is none).
pub(crate) fn navigable_range(
    dist: &[f32],
    nav: &[bool],
    spec: &GridSpec,
    w: Window,
) -> Option<(f32, f32)> {
    let mut lo = f32::INFINITY;
    let mut hi = f32::NEG_INFINITY;
    for_window(w, spec, |i| {
        if nav[i] {
            lo = lo.min(dist[i]);
            hi = hi.max(dist[i]);
        }
    });
    (lo <= hi).then_some((lo, hi))
}

/// A cone on the floor with apex at the robot: bearings within `half` (inclusive, with a 1e-5 rad
/// slack for cells exactly on the edge) of `centre`. Tested with dot products, not `atan2`:
/// for `half ≤ π/2` a vector `v` is inside iff `v·u ≥ 0` and `(v·u)² ≥ cos²(half)·|v|²`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Cone {
    ux: f32,
    uy: f32,
    cos_half: f32,
}

impl Cone {
    pub(crate) fn new(centre: f32, half: f32) -> Self {
        Self {
            ux: centre.cos(),
            uy: centre.sin(),
            cos_half: (half + 1e-5).min(std::f32::consts::PI).cos(),
        }
    }

    #[inline]
    pub(crate) fn contains(&self, dx: f32, dy: f32) -> bool {
        let dot = dx * self.ux + dy * self.uy;
        let k = self.cos_half * self.cos_half * (dx * dx + dy * dy);
        if self.cos_half >= 0.0 {
            dot >= 0.0 && dot * dot >= k
        } else {
            dot >= 0.0 || dot * dot <= k
        }
    }
}

/// Wraps an angle to (-π, π].
#[inline]
pub fn wrap_angle(a: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    let mut a = a % TAU;
    if a > PI {
        a -= TAU;
    } else if a <= -PI {
        a += TAU;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The flood fill (interior fast path + border path) against a plain bounds-checked BFS, on
    /// random grids and windows, with the robot on open and on blocked cells.
    #[test]
    fn flood_reachable_matches_a_plain_bfs() {
        let spec = GridSpec {
            rows: 23,
            cols: 31,
            resolution: 0.1,
            origin: [0.0, 0.0],
        };
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut rnd = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for trial in 0..200 {
            let mut v = ValueMaps::new(spec, 0.3);
            let density = 10 + (trial % 5) as u64 * 10;
            for b in v.navigable.iter_mut() {
                *b = rnd() % 100 >= density;
            }
            let (r0, c0) = ((rnd() % 5) as usize, (rnd() % 5) as usize);
            let win = Window {
                r0,
                c0,
                r1: spec.rows - (rnd() % 4) as usize,
                c1: spec.cols - (rnd() % 4) as usize,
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
