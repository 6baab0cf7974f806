//! The true navigable grid and geodesic distances, at 0.05 m.
//!
//! A cell is **free** for planning when every point of it is at least `radius` from every wall,
//! furniture or outside cell: its centre is at least `radius + res·√2/2` from each obstacle cell's
//! square. A robot centred anywhere in a free cell therefore fits ([`NavGrid::fits`]). Geodesic distances are
//! Dijkstra over free cells with 16-connectivity (the 8 neighbours plus the 8 knight moves, each knight
//! move requiring both cells it crosses to be free), which is at most 2.8 % longer than the Euclidean
//! length of a straight segment (octile, 8-connected distances would be up to 8.2 % long).
//! Robot motion does not use the eroded mask: [`NavGrid::fits`] tests the exact disk against the
//! obstacle cells, so the footprint never overlaps an obstacle.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Grid geometry; row 0 is the bottom row (smallest y).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Grid2 {
    pub res: f32,
    pub origin: [f32; 2],
    pub rows: usize,
    pub cols: usize,
}

impl Grid2 {
    pub fn len(&self) -> usize {
        self.rows * self.cols
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    #[inline]
    pub fn index(&self, r: usize, c: usize) -> usize {
        r * self.cols + c
    }
    #[inline]
    pub fn cell(&self, i: usize) -> (usize, usize) {
        (i / self.cols, i % self.cols)
    }
    #[inline]
    pub fn cell_of(&self, x: f32, y: f32) -> Option<(usize, usize)> {
        let c = (x - self.origin[0]) / self.res;
        let r = (y - self.origin[1]) / self.res;
        if !(c >= 0.0 && r >= 0.0) || c >= self.cols as f32 || r >= self.rows as f32 {
            return None;
        }
        Some((r as usize, c as usize))
    }
    #[inline]
    pub fn index_of(&self, x: f32, y: f32) -> Option<usize> {
        self.cell_of(x, y).map(|(r, c)| self.index(r, c))
    }
    #[inline]
    pub fn center(&self, r: usize, c: usize) -> [f32; 2] {
        [
            self.origin[0] + (c as f32 + 0.5) * self.res,
            self.origin[1] + (r as f32 + 0.5) * self.res,
        ]
    }
}

#[derive(Debug, Clone)]
pub struct NavGrid {
    pub grid: Grid2,
    /// Planning: the robot centre may be in this cell.
    pub free: Vec<bool>,
    /// Obstacle cells (walls, furniture, outside).
    pub blocked: Vec<bool>,
    pub radius: f32,
}

const KNIGHT: [(isize, isize); 8] = [
    (1, 2),
    (2, 1),
    (2, -1),
    (1, -2),
    (-1, -2),
    (-2, -1),
    (-2, 1),
    (-1, 2),
];
const EIGHT: [(isize, isize); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
];

#[derive(PartialEq)]
struct Node(f32, u32);
impl Eq for Node {}
impl Ord for Node {
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then_with(|| o.1.cmp(&self.1))
    }
}
impl PartialOrd for Node {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

impl NavGrid {
    /// Erodes the obstacle mask `blocked` by a disk of `radius` metres.
    pub fn from_blocked(grid: Grid2, blocked: &[bool], radius: f32) -> Self {
        let mut free = vec![true; grid.len()];
        let reach = radius + grid.res * std::f32::consts::FRAC_1_SQRT_2;
        let k = (reach / grid.res).ceil() as isize + 1;
        let mut offsets = Vec::new();
        for dr in -k..=k {
            for dc in -k..=k {
                // Distance from a cell centre to the square of the cell (dr, dc) away.
                let ex = ((dc.abs() as f32) - 0.5).max(0.0) * grid.res;
                let ey = ((dr.abs() as f32) - 0.5).max(0.0) * grid.res;
                if ex.hypot(ey) < reach {
                    offsets.push((dr, dc));
                }
            }
        }
        for (i, &b) in blocked.iter().enumerate() {
            if !b {
                continue;
            }
            let (r, c) = grid.cell(i);
            for &(dr, dc) in &offsets {
                let (rr, cc) = (r as isize + dr, c as isize + dc);
                if rr >= 0 && cc >= 0 && (rr as usize) < grid.rows && (cc as usize) < grid.cols {
                    free[grid.index(rr as usize, cc as usize)] = false;
                }
            }
        }
        Self {
            grid,
            free,
            blocked: blocked.to_vec(),
            radius,
        }
    }

    pub fn is_free_at(&self, x: f32, y: f32) -> bool {
        self.grid.index_of(x, y).is_some_and(|i| self.free[i])
    }

    /// Whether a disk of the robot's radius centred at `(x, y)` overlaps no obstacle cell (exact
    /// disk-vs-square test); positions off the grid never fit.
    pub fn fits(&self, x: f32, y: f32) -> bool {
        let g = self.grid;
        if g.cell_of(x, y).is_none() {
            return false;
        }
        let r = self.radius;
        let c0 = ((x - r - g.origin[0]) / g.res).floor().max(0.0) as usize;
        let c1 = (((x + r - g.origin[0]) / g.res).floor() as usize).min(g.cols - 1);
        let r0 = ((y - r - g.origin[1]) / g.res).floor().max(0.0) as usize;
        let r1 = (((y + r - g.origin[1]) / g.res).floor() as usize).min(g.rows - 1);
        for row in r0..=r1 {
            for col in c0..=c1 {
                if !self.blocked[g.index(row, col)] {
                    continue;
                }
                let bx0 = g.origin[0] + col as f32 * g.res;
                let by0 = g.origin[1] + row as f32 * g.res;
                let dx = (bx0 - x).max(x - (bx0 + g.res)).max(0.0);
                let dy = (by0 - y).max(y - (by0 + g.res)).max(0.0);
                if dx * dx + dy * dy < r * r {
                    return false;
                }
            }
        }
        true
    }

    /// Geodesic distance (metres) from every cell to the nearest source cell; infinite where
    /// unreachable or not free.
    pub fn geodesic(&self, sources: impl IntoIterator<Item = usize>) -> Vec<f32> {
        let g = self.grid;
        let mut dist = vec![f32::INFINITY; g.len()];
        let mut heap = BinaryHeap::new();
        for s in sources {
            if self.free[s] && dist[s] > 0.0 {
                dist[s] = 0.0;
                heap.push(Node(0.0, s as u32));
            }
        }
        let ok = |r: isize, c: isize| {
            r >= 0
                && c >= 0
                && (r as usize) < g.rows
                && (c as usize) < g.cols
                && self.free[g.index(r as usize, c as usize)]
        };
        while let Some(Node(d, i)) = heap.pop() {
            let i = i as usize;
            if d > dist[i] {
                continue;
            }
            let (r, c) = g.cell(i);
            let (r, c) = (r as isize, c as isize);
            let relax = |nr: isize,
                         nc: isize,
                         len: f32,
                         dist: &mut Vec<f32>,
                         heap: &mut BinaryHeap<Node>| {
                let j = g.index(nr as usize, nc as usize);
                let nd = d + len * g.res;
                if nd < dist[j] {
                    dist[j] = nd;
                    heap.push(Node(nd, j as u32));
                }
            };
            for (k, &(dr, dc)) in EIGHT.iter().enumerate() {
                let (nr, nc) = (r + dr, c + dc);
                if !ok(nr, nc) {
                    continue;
                }
                if k >= 4 && !(ok(r + dr, c) && ok(r, c + dc)) {
                    continue;
                }
                relax(
                    nr,
                    nc,
                    if k >= 4 {
                        std::f32::consts::SQRT_2
                    } else {
                        1.0
                    },
                    &mut dist,
                    &mut heap,
                );
            }
            for &(dr, dc) in &KNIGHT {
                let (nr, nc) = (r + dr, c + dc);
                // The segment crosses the two cells between; both must be free.
                let (mr, mc) = if dr.abs() == 2 {
                    (r + dr / 2, c)
                } else {
                    (r, c + dc / 2)
                };
                let (m2r, m2c) = if dr.abs() == 2 {
                    (r + dr / 2, c + dc)
                } else {
                    (r + dr, c + dc / 2)
                };
                if ok(nr, nc) && ok(mr, mc) && ok(m2r, m2c) {
                    relax(nr, nc, 5f32.sqrt(), &mut dist, &mut heap);
                }
            }
        }
        dist
    }

    /// The free cell nearest `(x, y)` (itself if free), searching outwards up to `max_m`.
    pub fn nearest_free(&self, x: f32, y: f32, max_m: f32) -> Option<usize> {
        let g = self.grid;
        let (r0, c0) = g.cell_of(x, y)?;
        let k = (max_m / g.res).ceil() as isize;
        let mut best: Option<(f32, usize)> = None;
        for dr in -k..=k {
            for dc in -k..=k {
                let (r, c) = (r0 as isize + dr, c0 as isize + dc);
                if r < 0 || c < 0 || r as usize >= g.rows || c as usize >= g.cols {
                    continue;
                }
                let i = g.index(r as usize, c as usize);
                let d = (dr * dr + dc * dc) as f32;
                if self.free[i] && best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, i));
                }
            }
        }
        best.map(|(_, i)| i)
    }

    /// Follows the steepest descent of `field` from cell `i` for up to `max_m` metres; returns the
    /// cells visited (the greedy shortest path).
    pub fn descend(&self, field: &[f32], mut i: usize, max_m: f32) -> Vec<usize> {
        let g = self.grid;
        let mut out = vec![i];
        let mut travelled = 0.0;
        while travelled < max_m && field[i] > 0.0 {
            let (r, c) = g.cell(i);
            // Steepest descent: the neighbour that loses the most distance per metre moved.
            let mut best: Option<(f32, usize, f32)> = None;
            for &(dr, dc) in EIGHT.iter().chain(KNIGHT.iter()) {
                let (nr, nc) = (r as isize + dr, c as isize + dc);
                if nr < 0 || nc < 0 || nr as usize >= g.rows || nc as usize >= g.cols {
                    continue;
                }
                let j = g.index(nr as usize, nc as usize);
                if field[j] >= field[i] || field[j].is_nan() {
                    continue;
                }
                let len = ((dr * dr + dc * dc) as f32).sqrt() * g.res;
                let slope = (field[i] - field[j]) / len;
                if best.is_none_or(|b| slope > b.0) {
                    best = Some((slope, j, len));
                }
            }
            let Some(best) = best else { break };
            travelled += best.2;
            i = best.1;
            out.push(i);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geodesic_is_close_to_euclidean_in_open_space_and_goes_around_walls() {
        let grid = Grid2 {
            res: 0.05,
            origin: [0.0, 0.0],
            rows: 100,
            cols: 100,
        };
        let blocked = vec![false; grid.len()];
        let nav = NavGrid::from_blocked(grid, &blocked, 0.0);
        let d = nav.geodesic([grid.index(0, 0)]);
        for (r, c) in [(99, 99), (99, 40), (30, 99), (50, 10)] {
            let e = ((r * r + c * c) as f32).sqrt() * 0.05;
            let g = d[grid.index(r, c)];
            assert!(
                g >= e - 1e-4 && g <= e * 1.028 + 1e-4,
                "({r},{c}) geodesic {g} euclid {e}"
            );
        }
        let mut blocked = vec![false; grid.len()];
        for r in 0..90 {
            blocked[grid.index(r, 50)] = true;
        }
        let nav = NavGrid::from_blocked(grid, &blocked, 0.1);
        let d = nav.geodesic([grid.index(10, 10)]);
        let straight = 80.0 * 0.05;
        assert!(
            d[grid.index(10, 90)] > straight * 1.5,
            "must go around the wall"
        );
        assert!(d[grid.index(10, 50)].is_infinite());
    }
}
