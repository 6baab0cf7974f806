//! A* over the decision map, 8-connected, in preallocated arenas.
//!
//! Traversable cells: navigable cells, plus the start cell (the robot stands there even if the map
//! has not confirmed it). Moving into cell `j` over step length `ℓ` (res or √2·res) costs
//!
//! `ℓ · (1 + value_cost · (1 - m_j / max m) + inflation(d_j))`
//!
//! where `m` is the fused map and `d_j` the distance to the nearest obstacle: `inflation(d)` is
//! `lethal_cost` for `d < radius` (the footprint would touch; allowed only so that a robot or a
//! waypoint hugging a wall is not stranded), `inflation_cost · (1 - (d - radius) / margin)` within
//! the margin, else 0. The heuristic is the octile distance, admissible since every multiplier is ≥ 1,
//! so the path is optimal for this cost. Diagonal steps may not cut an obstacle corner.
//! The open set is a binary heap with a fixed capacity; running out of it, or a path longer than the
//! path arena, is an error, never a reallocation.

use crate::map::{Cell, GridSpec, Window};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// What the planner reads, all indexed like the grid: the navigable mask, the fused value map,
/// obstacle distances in metres, and the window holding every navigable cell.
#[derive(Debug, Clone, Copy)]
pub struct PlanGrid<'a> {
    pub navigable: &'a [bool],
    pub fused: &'a [f32],
    pub obstacle_dist: &'a [f32],
    pub window: Window,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanParams {
    pub radius_m: f32,
    pub margin_m: f32,
    pub inflation_cost: f32,
    pub value_cost: f32,
    pub lethal_cost: f32,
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

#[derive(Debug, Clone, Copy, PartialEq)]
struct Open {
    f: f32,
    i: u32,
}
impl Eq for Open {}
impl Ord for Open {
    fn cmp(&self, o: &Self) -> Ordering {
        // Min-heap on f, then on index for determinism.
        o.f.total_cmp(&self.f).then_with(|| o.i.cmp(&self.i))
    }
}
impl PartialOrd for Open {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

#[derive(Debug, Clone)]
pub struct AStar {
    spec: GridSpec,
    g: Vec<f32>,
    parent: Vec<u32>,
    /// Generation stamp: `g` and `parent` are valid only where `seen == generation`.
    seen: Vec<u32>,
    closed: Vec<u32>,
    generation: u32,
    open: BinaryHeap<Open>,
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
            g: vec![0.0; n],
            parent: vec![0; n],
            seen: vec![0; n],
            closed: vec![0; n],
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
                self.g.capacity() * 4 + self.parent.capacity() * 4 + self.seen.capacity() * 8,
            ),
            (
                "astar.open+path",
                self.open.capacity() * std::mem::size_of::<Open>()
                    + self.path.capacity() * std::mem::size_of::<Cell>(),
            ),
        ]
    }

    /// New episode: same grid size, possibly a new origin.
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
            obstacle_dist,
            window: win,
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
        if !(navigable[gi] || gi == si) {
            return Err(PlanError::GoalNotNavigable);
        }
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            // Wrapped after 4 billion searches: stale stamps could alias, so reset them.
            self.seen.fill(0);
            self.closed.fill(0);
            self.generation = 1;
        }
        let gen = self.generation;
        let mut vmax = 0.0f32;
        crate::values::for_window(win, &spec, |i| {
            if fused[i] > vmax {
                vmax = fused[i];
            }
        });
        let inv_vmax = if vmax > 0.0 { 1.0 / vmax } else { 0.0 };
        let res = spec.resolution;
        let h = |r: usize, c: usize| {
            let dr = (r as f32 - goal.0 as f32).abs();
            let dc = (c as f32 - goal.1 as f32).abs();
            res * (dr.max(dc) + (std::f32::consts::SQRT_2 - 1.0) * dr.min(dc))
        };
        let traversable = |i: usize| i == si || navigable[i];

        self.g[si] = 0.0;
        self.parent[si] = si as u32;
        self.seen[si] = gen;
        self.open.push(Open {
            f: h(start.0, start.1),
            i: si as u32,
        });
        while let Some(Open { i, .. }) = self.open.pop() {
            let i = i as usize;
            if self.closed[i] == gen {
                continue;
            }
            self.closed[i] = gen;
            self.expanded += 1;
            if i == gi {
                return self.reconstruct(si, gi);
            }
            let (r, c) = spec.cell_of_index(i);
            for (k, &(dr, dc)) in NEIGHBOURS.iter().enumerate() {
                let (nr, nc) = (r as isize + dr, c as isize + dc);
                if nr < 0 || nc < 0 || nr >= spec.rows as isize || nc >= spec.cols as isize {
                    continue;
                }
                let (nr, nc) = (nr as usize, nc as usize);
                let j = spec.index(nr, nc);
                if self.closed[j] == gen || !traversable(j) {
                    continue;
                }
                let diagonal = k >= 4;
                if diagonal && !(traversable(spec.index(r, nc)) && traversable(spec.index(nr, c))) {
                    continue;
                }
                let len = if diagonal {
                    res * std::f32::consts::SQRT_2
                } else {
                    res
                };
                let d = obstacle_dist[j];
                let inflation = if d < p.radius_m {
                    p.lethal_cost
                } else if p.margin_m > 0.0 && d < p.radius_m + p.margin_m {
                    p.inflation_cost * (1.0 - (d - p.radius_m) / p.margin_m)
                } else {
                    0.0
                };
                let value_term = p.value_cost * (1.0 - (fused[j] * inv_vmax).clamp(0.0, 1.0));
                let ng = self.g[i] + len * (1.0 + value_term + inflation);
                if self.seen[j] == gen && ng >= self.g[j] {
                    continue;
                }
                if self.open.len() >= self.open_capacity {
                    return Err(PlanError::OpenSetFull);
                }
                self.seen[j] = gen;
                self.g[j] = ng;
                self.parent[j] = i as u32;
                self.open.push(Open {
                    f: ng + h(nr, nc),
                    i: j as u32,
                });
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
            i = self.parent[i] as usize;
        }
        self.path.reverse();
        Ok(&self.path)
    }

    /// Cost of the last path under the search's metric (the `g` of its goal).
    pub fn last_cost(&self) -> Option<f32> {
        self.path
            .last()
            .map(|&(r, c)| self.g[self.spec.index(r, c)])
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
            obstacle_dist: d,
            window: m.spec.full_window(),
        }
    }

    fn nav(m: &WorldMap) -> Vec<bool> {
        (0..m.spec.len()).map(|i| m.is_navigable(i)).collect()
    }

    fn params() -> PlanParams {
        PlanParams {
            radius_m: 0.0,
            margin_m: 0.0,
            inflation_cost: 0.0,
            value_cost: 0.0,
            lethal_cost: 0.0,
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
        let p = PlanParams {
            value_cost: 10.0,
            ..params()
        };
        let (nv, d) = (nav(&m), vec![f32::INFINITY; n]);
        let path = a
            .plan(grid(&nv, &fused, &d, &m), (0, 0), (0, 4), &p)
            .unwrap();
        assert!(path.iter().all(|&(r, _)| r == 0));
    }
}
