//! A* over the decision map, 8-connected, in preallocated arenas.
//!
//! Traversable cells: navigable cells the robot fits on ([`Footprint`]), plus the start cell (the
//! robot stands there even if the map has not confirmed it). Moving into cell `j` over step length `ℓ` (res or √2·res) costs
//!
//! `ℓ · (1 + value_cost · (1 - m_j / max m) + inflation(d_j))`
//!
//! where `m` is the fused map and `d_j` the distance to the nearest obstacle: `inflation(d)` is
//! `lethal_cost` for `d < radius` (the footprint with its safety margin would touch: allowed, so that
//! a robot near a wall is not stranded, but avoided), `inflation_cost · (1 - (d - radius) / margin)`
//! within the margin, else 0. The heuristic is the octile distance, admissible since every multiplier is ≥ 1,
//! so the path is optimal for this cost. Diagonal steps may not cut an obstacle corner.
//! The open set is a binary heap with a fixed capacity; running out of it, or a path longer than the
//! path arena, is an error, never a reallocation.

use crate::map::{Cell, GridSpec, Window};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// What the planner reads, all indexed like the grid: the navigable mask, the fused value map and its
/// maximum over the navigable cells (the `max m` of the step cost), obstacle distances in metres, the
/// window holding every navigable cell, and the footprint the waypoint's reachability was computed
/// with (so every reachable waypoint has a path).
#[derive(Debug, Clone, Copy)]
pub struct PlanGrid<'a> {
    pub navigable: &'a [bool],
    pub fused: &'a [f32],
    pub fused_max: f32,
    pub obstacle_dist: &'a [f32],
    pub window: Window,
    pub footprint: Footprint,
}

/// Where the robot fits. A navigable cell closer than `contact_m` to an obstacle is one where the
/// robot's bare footprint, centred on it, would touch: no waypoint and no path may use it, except
/// within `escape_m` of the robot's own cell. The robot may stand in such a cell (the map learnt of
/// an obstacle late, or it slid along a wall) and must still be able to plan its way out; in there
/// the planner's `lethal_cost` keeps the way out short.
///
/// Without this rule a path may thread a gap narrower than the robot at `lethal_cost`; the safety
/// layer then holds the robot at the gap, it backs up, and re-planning finds the same path.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Footprint {
    pub contact_m: f32,
    pub escape_m: f32,
}

impl Footprint {
    /// No footprint: every navigable cell is open.
    pub const NONE: Footprint = Footprint {
        contact_m: 0.0,
        escape_m: 0.0,
    };

    /// The open test around robot cell `start` on grid `spec`.
    pub fn around(&self, start: Cell, spec: &GridSpec) -> OpenTest {
        // A hair over, so an escape radius of whole cells keeps its rim.
        let e = self.escape_m / spec.resolution + 1e-3;
        OpenTest {
            contact_m: self.contact_m,
            start: (start.0 as isize, start.1 as isize),
            escape_cells2: (e * e) as isize,
            cols: spec.cols,
        }
    }
}

/// [`Footprint`] evaluated for one robot cell.
#[derive(Debug, Clone, Copy)]
pub struct OpenTest {
    contact_m: f32,
    start: (isize, isize),
    escape_cells2: isize,
    cols: usize,
}

impl OpenTest {
    /// Whether the robot fits on navigable cell `i` (a grid index), whose obstacle distance is `d`.
    #[inline]
    pub fn fits(&self, i: usize, d: f32) -> bool {
        if d >= self.contact_m {
            return true;
        }
        let (r, c) = ((i / self.cols) as isize, (i % self.cols) as isize);
        let (dr, dc) = (r - self.start.0, c - self.start.1);
        dr * dr + dc * dc <= self.escape_cells2
    }
}

/// The step-cost terms (`[plan]` in the agent file): a step into cell `j` costs
/// `step · (1 + inflation(d_j) + value_cost · (1 − m_j / max m))`, with `inflation` rising linearly
/// from 0 at `radius + inflation_margin_m` to `inflation_cost` at the footprint's radius.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanCosts {
    pub value_cost: f32,
    pub inflation_margin_m: f32,
    pub inflation_cost: f32,
}

impl crate::params::Params for PlanCosts {
    fn validate(&self) -> Result<(), crate::params::ParamError> {
        use crate::params::in_range;
        in_range("value_cost", self.value_cost, 0.0, 1000.0)?;
        in_range("inflation_margin_m", self.inflation_margin_m, 0.0, 5.0)?;
        in_range("inflation_cost", self.inflation_cost, 0.0, 1000.0)
    }
}

/// One search's parameters: the footprint radius it keeps clear (closer is `lethal_cost`) and the
/// configured cost terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanParams {
    pub radius_m: f32,
    pub lethal_cost: f32,
    pub costs: PlanCosts,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error, serde::Serialize)]
pub enum PlanError {
    #[error("start cell is outside the map")]
    StartOutside,
    #[error("goal cell is not navigable")]
    GoalNotNavigable,
    #[error("no path from start to goal on the navigable cells")]
    NoPath,
    #[error("A* open set is full (raise arena.astar_open_capacity)")]
    OpenSetFull,
    #[error("path is longer than the path arena (raise arena.max_path_cells)")]
    PathTooLong,
}

/// An open-set entry: `f` (non-negative, so its IEEE bits order like the value) in the high half and
/// the cell index in the low half. One integer comparison orders by `f`, then by index, which keeps
/// the search deterministic.
#[inline]
fn open_key(f: f32, i: usize) -> Reverse<u64> {
    Reverse(((f.to_bits() as u64) << 32) | i as u64)
}

/// Per-cell search state, packed so one cache line serves a relaxation.
#[derive(Debug, Clone, Copy, Default)]
struct Node {
    g: f32,
    parent: u32,
    /// `2·generation` while open, `2·generation + 1` once closed; anything else is stale.
    stamp: u32,
}

#[derive(Debug, Clone)]
pub struct AStar {
    spec: GridSpec,
    nodes: Vec<Node>,
    generation: u32,
    open: BinaryHeap<Reverse<u64>>,
    open_capacity: usize,
    path: Vec<Cell>,
    path_capacity: usize,
    /// Nodes expanded by the last search.
    pub expanded: usize,
}

use crate::map::grid::NEIGHBOURS_8 as NEIGHBOURS;

impl AStar {
    pub fn new(spec: GridSpec, open_capacity: usize, path_capacity: usize) -> Self {
        let n = spec.len();
        Self {
            spec,
            nodes: vec![Node::default(); n],
            generation: 0,
            open: BinaryHeap::with_capacity(open_capacity),
            open_capacity,
            path: Vec::with_capacity(path_capacity),
            path_capacity,
            expanded: 0,
        }
    }

    pub fn memory(&self) -> [(&'static str, usize); 2] {
        [
            (
                "astar.grids",
                self.nodes.capacity() * std::mem::size_of::<Node>(),
            ),
            (
                "astar.open+path",
                self.open.capacity() * std::mem::size_of::<u64>()
                    + self.path.capacity() * std::mem::size_of::<Cell>(),
            ),
        ]
    }

    /// New episode: same grid size, possibly a new origin.
    pub fn spec(&self) -> GridSpec {
        self.spec
    }

    pub fn reset(&mut self, spec: GridSpec) {
        assert_eq!(
            (spec.rows, spec.cols),
            (self.spec.rows, self.spec.cols),
            "grid size is fixed"
        );
        self.spec = spec;
        self.path.clear();
    }

    /// The last path found, start first.
    pub fn path(&self) -> &[Cell] {
        &self.path
    }

    /// Plans from `start` to `goal` over `g` (see [`PlanGrid`]). On success the path (start first)
    /// is in [`path`](Self::path).
    pub fn plan(
        &mut self,
        grid: PlanGrid,
        start: Cell,
        goal: Cell,
        p: &PlanParams,
    ) -> Result<&[Cell], PlanError> {
        let PlanGrid {
            navigable,
            fused,
            fused_max: vmax,
            obstacle_dist,
            window: _,
            footprint,
        } = grid;
        let spec = self.spec;
        self.path.clear();
        self.open.clear();
        self.expanded = 0;
        if start.0 >= spec.rows || start.1 >= spec.cols {
            return Err(PlanError::StartOutside);
        }
        let si = spec.index(start.0, start.1);
        if goal.0 >= spec.rows || goal.1 >= spec.cols {
            return Err(PlanError::GoalNotNavigable);
        }
        let gi = spec.index(goal.0, goal.1);
        let fits = footprint.around(start, &spec);
        let traversable = |i: usize| i == si || (navigable[i] && fits.fits(i, obstacle_dist[i]));
        if !traversable(gi) {
            return Err(PlanError::GoalNotNavigable);
        }
        self.generation += 1;
        if self.generation >= u32::MAX / 2 {
            // After 2 billion searches the stamps could alias: reset them.
            self.nodes.fill(Node::default());
            self.generation = 1;
        }
        let (open_stamp, closed_stamp) = (2 * self.generation, 2 * self.generation + 1);
        let inv_vmax = if vmax > 0.0 { 1.0 / vmax } else { 0.0 };
        let res = spec.resolution;
        let h = |i: usize| {
            let (r, c) = spec.cell_of_index(i);
            let dr = (r as f32 - goal.0 as f32).abs();
            let dc = (c as f32 - goal.1 as f32).abs();
            res * (dr.max(dc) + (std::f32::consts::SQRT_2 - 1.0) * dr.min(dc))
        };
        // Neighbour k as an index offset, with the two orthogonal cells a diagonal step passes.
        let cols = spec.cols as isize;
        let step: [(isize, isize, isize); 8] =
            NEIGHBOURS.map(|(dr, dc)| (dr * cols + dc, dr * cols, dc));
        let (diag_len, orth_len) = (res * std::f32::consts::SQRT_2, res);
        let (margin, costs) = (p.costs.inflation_margin_m, p.costs);

        self.nodes[si] = Node {
            g: 0.0,
            parent: si as u32,
            stamp: open_stamp,
        };
        self.open.push(open_key(h(si), si));
        while let Some(Reverse(key)) = self.open.pop() {
            let i = (key & 0xffff_ffff) as usize;
            if self.nodes[i].stamp == closed_stamp {
                continue;
            }
            self.nodes[i].stamp = closed_stamp;
            self.expanded += 1;
            if i == gi {
                return self.reconstruct(si, gi);
            }
            let gi_here = self.nodes[i].g;
            let (r, c) = spec.cell_of_index(i);
            // Only cells on the grid's edge need bounds checks.
            let edge = r == 0 || c == 0 || r + 1 == spec.rows || c + 1 == spec.cols;
            for (k, &(dj, da, db)) in step.iter().enumerate() {
                if edge {
                    let (dr, dc) = NEIGHBOURS[k];
                    let (nr, nc) = (r as isize + dr, c as isize + dc);
                    if nr < 0 || nc < 0 || nr >= spec.rows as isize || nc >= spec.cols as isize {
                        continue;
                    }
                }
                let j = (i as isize + dj) as usize;
                let node = self.nodes[j];
                if node.stamp == closed_stamp || !traversable(j) {
                    continue;
                }
                let diagonal = k >= 4;
                if diagonal
                    && !(traversable((i as isize + da) as usize)
                        && traversable((i as isize + db) as usize))
                {
                    continue;
                }
                let len = if diagonal { diag_len } else { orth_len };
                let d = obstacle_dist[j];
                let inflation = if d < p.radius_m {
                    p.lethal_cost
                } else if margin > 0.0 && d < p.radius_m + margin {
                    costs.inflation_cost * (1.0 - (d - p.radius_m) / margin)
                } else {
                    0.0
                };
                let value_term = costs.value_cost * (1.0 - (fused[j] * inv_vmax).clamp(0.0, 1.0));
                let ng = gi_here + len * (1.0 + value_term + inflation);
                if node.stamp == open_stamp && ng >= node.g {
                    continue;
                }
                if self.open.len() >= self.open_capacity {
                    return Err(PlanError::OpenSetFull);
                }
                self.nodes[j] = Node {
                    g: ng,
                    parent: i as u32,
                    stamp: open_stamp,
                };
                self.open.push(open_key(ng + h(j), j));
            }
        }
        Err(PlanError::NoPath)
    }

    fn reconstruct(&mut self, si: usize, gi: usize) -> Result<&[Cell], PlanError> {
        let mut i = gi;
        loop {
            if self.path.len() >= self.path_capacity {
                self.path.clear();
                return Err(PlanError::PathTooLong);
            }
            self.path.push(self.spec.cell_of_index(i));
            if i == si {
                break;
            }
            i = self.nodes[i].parent as usize;
        }
        self.path.reverse();
        Ok(&self.path)
    }

    /// Cost of the last path under the search's metric (the `g` of its goal).
    pub fn last_cost(&self) -> Option<f32> {
        self.path
            .last()
            .map(|&(r, c)| self.nodes[self.spec.index(r, c)].g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::{CellClass, WorldMap};

    fn grid<'a>(nav: &'a [bool], f: &'a [f32], d: &'a [f32], m: &WorldMap) -> PlanGrid<'a> {
        PlanGrid {
            navigable: nav,
            fused: f,
            fused_max: f.iter().cloned().fold(0.0, f32::max),
            obstacle_dist: d,
            window: m.spec.full_window(),
            footprint: Footprint::NONE,
        }
    }

    fn nav(m: &WorldMap) -> Vec<bool> {
        (0..m.spec.len()).map(|i| m.is_navigable(i)).collect()
    }

    fn params() -> PlanParams {
        PlanParams {
            radius_m: 0.0,
            lethal_cost: 0.0,
            costs: PlanCosts {
                value_cost: 0.0,
                inflation_margin_m: 0.0,
                inflation_cost: 0.0,
            },
        }
    }

    fn map_from(rows: &[&str]) -> WorldMap {
        let spec = GridSpec {
            rows: rows.len(),
            cols: rows[0].len(),
            resolution: 1.0,
            origin: [0.0, 0.0],
        };
        let mut m = WorldMap::new(spec, 4, 4, 4);
        for (r, line) in rows.iter().enumerate() {
            for (c, ch) in line.chars().enumerate() {
                let class = match ch {
                    '.' => CellClass::Navigable,
                    '#' => CellClass::Obstacle,
                    _ => CellClass::Unknown,
                };
                m.set_class((r, c), class);
            }
        }
        m
    }

    #[test]
    fn goes_around_a_wall_optimally() {
        let m = map_from(&[".....", ".###.", "....."]);
        let n = m.spec.len();
        let mut a = AStar::new(m.spec, 64, 64);
        let (nv, f, d) = (nav(&m), vec![0.0; n], vec![f32::INFINITY; n]);
        let path = a
            .plan(grid(&nv, &f, &d, &m), (1, 0), (1, 4), &params())
            .unwrap()
            .to_vec();
        assert_eq!(path.first(), Some(&(1, 0)));
        assert_eq!(path.last(), Some(&(1, 4)));
        // Diagonals may not cut the wall's corners: up 1, across 4, down 1.
        assert!(
            (a.last_cost().unwrap() - 6.0).abs() < 1e-5,
            "{:?}",
            a.last_cost()
        );
        for w in path.windows(2) {
            let (a, b) = (w[0], w[1]);
            assert!(a.0.abs_diff(b.0) <= 1 && a.1.abs_diff(b.1) <= 1);
            assert!(m.is_navigable(m.spec.index(b.0, b.1)));
        }
    }

    #[test]
    fn no_path_and_full_open_set_are_errors() {
        let m = map_from(&["..#..", "..#..", "..#.."]);
        let n = m.spec.len();
        let mut a = AStar::new(m.spec, 64, 64);
        let (nv, f, d) = (nav(&m), vec![0.0; n], vec![f32::INFINITY; n]);
        assert_eq!(
            a.plan(grid(&nv, &f, &d, &m), (0, 0), (0, 4), &params()),
            Err(PlanError::NoPath)
        );
        assert_eq!(
            a.plan(grid(&nv, &f, &d, &m), (0, 0), (0, 2), &params()),
            Err(PlanError::GoalNotNavigable)
        );
        let m = map_from(&[".........", ".........", "........."]);
        let n = m.spec.len();
        let (nv, f, d) = (nav(&m), vec![0.0; n], vec![f32::INFINITY; n]);
        let mut a = AStar::new(m.spec, 2, 64);
        assert_eq!(
            a.plan(grid(&nv, &f, &d, &m), (1, 0), (1, 8), &params()),
            Err(PlanError::OpenSetFull)
        );
        let mut a = AStar::new(m.spec, 64, 3);
        assert_eq!(
            a.plan(grid(&nv, &f, &d, &m), (1, 0), (1, 8), &params()),
            Err(PlanError::PathTooLong)
        );
    }

    #[test]
    fn prefers_high_value_cells() {
        let m = map_from(&[".....", ".....", "....."]);
        let n = m.spec.len();
        let mut fused = vec![0.0; n];
        for c in 0..5 {
            fused[m.spec.index(0, c)] = 1.0;
        }
        let mut a = AStar::new(m.spec, 64, 64);
        let mut p = params();
        p.costs.value_cost = 10.0;
        let (nv, d) = (nav(&m), vec![f32::INFINITY; n]);
        let path = a
            .plan(grid(&nv, &fused, &d, &m), (0, 0), (0, 4), &p)
            .unwrap();
        assert!(path.iter().all(|&(r, _)| r == 0));
    }

    /// A* with its heuristic and packed open keys finds the same optimal cost as a plain Dijkstra
    /// over the same step costs, on random grids with random values and clearances.
    #[test]
    fn cost_equals_plain_dijkstra_on_random_grids() {
        let (rows, cols) = (17, 23);
        let spec = GridSpec {
            rows,
            cols,
            resolution: 0.05,
            origin: [0.0, 0.0],
        };
        let mut rnd = crate::xorshift(0x2545_f491_4f6c_dd1du64);
        let p = PlanParams {
            radius_m: 0.1,
            lethal_cost: 20.0,
            costs: PlanCosts {
                value_cost: 1.5,
                inflation_margin_m: 0.1,
                inflation_cost: 2.0,
            },
        };
        // Closer than 0.08 m only within 2 cells of the start.
        let footprint = Footprint {
            contact_m: 0.08,
            escape_m: 0.1,
        };
        let mut solved = 0;
        for _ in 0..200 {
            let n = spec.len();
            let nav: Vec<bool> = (0..n).map(|_| rnd() % 100 >= 25).collect();
            let fused: Vec<f32> = (0..n).map(|_| (rnd() % 1000) as f32 / 1000.0).collect();
            let clear: Vec<f32> = (0..n).map(|_| (rnd() % 400) as f32 / 1000.0).collect();
            let (s, g) = ((rnd() as usize) % n, (rnd() as usize) % n);
            if !nav[g] {
                continue;
            }
            let contact_goal = {
                let ((gr, gc), (sr, sc)) = (spec.cell_of_index(g), spec.cell_of_index(s));
                clear[g] < 0.08 && gr.abs_diff(sr).pow(2) + gc.abs_diff(sc).pow(2) > 4 && g != s
            };
            let grid = PlanGrid {
                navigable: &nav,
                fused: &fused,
                fused_max: fused.iter().cloned().fold(0.0, f32::max),
                obstacle_dist: &clear,
                window: spec.full_window(),
                footprint,
            };
            let mut a = AStar::new(spec, 4 * n, n);
            let got = a
                .plan(grid, spec.cell_of_index(s), spec.cell_of_index(g), &p)
                .map(|_| ());
            let got = got.map(|()| a.last_cost().unwrap());
            // Reference: Dijkstra over the same moves and step costs, in f64.
            let vmax = fused.iter().cloned().fold(0.0f32, f32::max);
            let cost = |j: usize, len: f64| {
                let d = clear[j];
                let (margin, costs) = (p.costs.inflation_margin_m, &p.costs);
                let infl = if d < p.radius_m {
                    p.lethal_cost
                } else if d < p.radius_m + margin {
                    costs.inflation_cost * (1.0 - (d - p.radius_m) / margin)
                } else {
                    0.0
                };
                let v = costs.value_cost * (1.0 - (fused[j] / vmax).clamp(0.0, 1.0));
                len * (1.0 + v as f64 + infl as f64)
            };
            let (sr, sc) = spec.cell_of_index(s);
            let open = |j: usize| {
                let (r, c) = spec.cell_of_index(j);
                let near = r.abs_diff(sr).pow(2) + c.abs_diff(sc).pow(2) <= 4;
                j == s || (nav[j] && (clear[j] >= 0.08 || near))
            };
            let mut dist = vec![f64::INFINITY; n];
            let mut heap = BinaryHeap::new();
            dist[s] = 0.0;
            heap.push(Reverse(((0.0f64).to_bits(), s)));
            while let Some(Reverse((db, i))) = heap.pop() {
                let d = f64::from_bits(db);
                if d > dist[i] {
                    continue;
                }
                let (r, c) = spec.cell_of_index(i);
                for (dr, dc) in NEIGHBOURS {
                    let (nr, nc) = (r as isize + dr, c as isize + dc);
                    if nr < 0 || nc < 0 || nr >= rows as isize || nc >= cols as isize {
                        continue;
                    }
                    let (nr, nc) = (nr as usize, nc as usize);
                    let j = spec.index(nr, nc);
                    let diag = dr != 0 && dc != 0;
                    if !open(j) || (diag && !(open(spec.index(r, nc)) && open(spec.index(nr, c)))) {
                        continue;
                    }
                    let len = if diag { 0.05 * 2f64.sqrt() } else { 0.05 };
                    let nd = d + cost(j, len);
                    if nd < dist[j] {
                        dist[j] = nd;
                        heap.push(Reverse((nd.to_bits(), j)));
                    }
                }
            }
            match got {
                Ok(c) => {
                    solved += 1;
                    assert!(
                        (c as f64 - dist[g]).abs() < 1e-3 * dist[g].max(1.0),
                        "A* {c} vs Dijkstra {}",
                        dist[g]
                    );
                }
                Err(PlanError::GoalNotNavigable) => assert!(contact_goal),
                Err(e) => {
                    assert_eq!(e, PlanError::NoPath);
                    assert!(dist[g].is_infinite());
                }
            }
        }
        assert!(solved > 50, "{solved}");
    }
}
