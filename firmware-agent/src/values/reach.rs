//! The navigable cells the robot can reach: the waypoint candidates.
//!
//! Moves are 8-connected without corner cutting (a diagonal step needs both orthogonal neighbours
//! open), which is what the planner allows. Such a diagonal step can always be replaced by two
//! orthogonal ones through an open neighbour, so the reachable set is exactly the 4-connected
//! component of the robot's cell. The robot's own cell counts as open for the search (it may sit on a
//! cell the map calls an obstacle) but is a candidate only if it is navigable.
//!
//! The component is grown on bit rows, 64 cells per word: within a row a seed fills its whole run of
//! open cells (a Kogge–Stone occluded fill, carried across words), and rows pass their reached bits to
//! the open cells above and below in alternating downward and upward sweeps until a round changes
//! nothing. Each round is a few word operations per 64 cells, without the per-cell branches of a
//! breadth-first search, which mispredict on cluttered maps. Rooms and corridors converge in a few
//! rounds; a map that winds up and down `k` times needs about `k` rounds.

use crate::map::{GridSpec, Window};
use crate::plan::Footprint;

/// Bit rows for the open mask and the reached set, sized once for the whole grid.
#[derive(Debug, Clone)]
pub struct ReachScratch {
    words_per_row: usize,
    open: Vec<u64>,
    reached: Vec<u64>,
    /// Sweep rounds of the last call (for benchmarks and tests).
    pub rounds: u32,
}

impl ReachScratch {
    pub fn new(spec: &GridSpec) -> Self {
        let words_per_row = spec.cols.div_ceil(64);
        Self {
            words_per_row,
            open: vec![0; spec.rows * words_per_row],
            reached: vec![0; spec.rows * words_per_row],
            rounds: 0,
        }
    }

    pub fn bytes(&self) -> usize {
        (self.open.capacity() + self.reached.capacity()) * 8
    }
}

/// Fills `reachable` over `win` (indexed like the grid) with the navigable cells the robot fits on
/// (`footprint`, with `obstacle_dist` in metres) 4-connected to `start` through open cells, where
/// a cell is open when the planner may traverse it: `navigable` and the robot fits, or in the
/// footprint's escape zone, or `start`. Cells of `win` not reached are set to `false`; cells outside
/// `win` are not touched. `start` must lie in `win`.
#[allow(clippy::too_many_arguments)]
pub fn fill_reachable(
    spec: &GridSpec,
    win: Window,
    navigable: &[bool],
    obstacle_dist: &[f32],
    footprint: Footprint,
    start: (usize, usize),
    scratch: &mut ReachScratch,
    reachable: &mut [bool],
) {
    debug_assert!(win.contains(start));
    let stride = scratch.words_per_row;
    let words = win.cols().div_ceil(64);
    let cols = spec.cols;
    let ReachScratch {
        open,
        reached,
        rounds,
        ..
    } = scratch;
    let row = |r: usize| r * stride..r * stride + words;
    let fits = footprint.around(start, spec);
    for r in win.r0..win.r1 {
        let base = r * cols + win.c0;
        let cells = &navigable[base..r * cols + win.c1];
        let bits = &mut open[row(r)];
        for (k, (word, chunk)) in bits.iter_mut().zip(cells.chunks(64)).enumerate() {
            let mut w = 0u64;
            for (j, &b) in chunk.iter().enumerate() {
                let i = base + k * 64 + j;
                w |= ((b && fits.fits(i, obstacle_dist[i])) as u64) << j;
            }
            *word = w;
        }
        reached[row(r)].fill(0);
    }
    let (sr, sc) = start;
    let sb = sc - win.c0;
    open[sr * stride + sb / 64] |= 1 << (sb % 64);
    reached[sr * stride + sb / 64] |= 1 << (sb % 64);
    fill_runs(&open[row(sr)], &mut reached[row(sr)]);

    *rounds = 0;
    loop {
        *rounds += 1;
        let mut changed = false;
        for r in win.r0 + 1..win.r1 {
            changed |= pass_down(open, reached, r - 1, r, stride, words);
        }
        for r in (win.r0..win.r1.saturating_sub(1)).rev() {
            changed |= pass_down(open, reached, r + 1, r, stride, words);
        }
        if !changed {
            break;
        }
    }

    for r in win.r0..win.r1 {
        let bits = &reached[row(r)];
        let cells = &mut reachable[r * cols + win.c0..r * cols + win.c1];
        for (chunk, &word) in cells.chunks_mut(64).zip(bits) {
            for (j, cell) in chunk.iter_mut().enumerate() {
                *cell = (word >> j) & 1 != 0;
            }
        }
    }
    // The escape zone is open to pass through, but a waypoint must be a cell the robot fits on.
    let e = (footprint.escape_m / spec.resolution).ceil() as usize;
    for r in sr.saturating_sub(e).max(win.r0)..(sr + e + 1).min(win.r1) {
        for c in sc.saturating_sub(e).max(win.c0)..(sc + e + 1).min(win.c1) {
            let i = r * cols + c;
            if obstacle_dist[i] < footprint.contact_m {
                reachable[i] = false;
            }
        }
    }
    let si = sr * cols + sc;
    reachable[si] = navigable[si] && obstacle_dist[si] >= footprint.contact_m;
}

/// Passes the reached cells of row `from` to the open cells of row `to` and fills their runs.
/// Returns whether row `to` gained a cell.
#[inline]
fn pass_down(
    open: &[u64],
    reached: &mut [u64],
    from: usize,
    to: usize,
    stride: usize,
    words: usize,
) -> bool {
    let (f, t) = (from * stride, to * stride);
    let mut new = 0u64;
    for w in 0..words {
        new |= reached[f + w] & open[t + w] & !reached[t + w];
    }
    if new == 0 {
        return false;
    }
    for w in 0..words {
        reached[t + w] |= reached[f + w] & open[t + w];
    }
    fill_runs(&open[t..t + words], &mut reached[t..t + words]);
    true
}

/// Grows `seeds` (a subset of `open`) to the whole runs of consecutive open bits that contain a seed,
/// across word boundaries: one sweep towards higher bits, then one towards lower bits.
#[inline]
fn fill_runs(open: &[u64], seeds: &mut [u64]) {
    let mut carry = 0u64;
    for (s, &o) in seeds.iter_mut().zip(open) {
        *s = fill_up(*s | (carry & o), o);
        carry = *s >> 63;
    }
    let mut carry = 0u64;
    for (s, &o) in seeds.iter_mut().zip(open).rev() {
        *s = fill_down(*s | ((carry << 63) & o), o);
        carry = *s & 1;
    }
}

/// Kogge–Stone occluded fill: the bits of `g` plus every bit reachable from one by stepping towards
/// higher bits through set bits of `p`.
#[inline]
fn fill_up(mut g: u64, mut p: u64) -> u64 {
    g |= p & (g << 1);
    p &= p << 1;
    g |= p & (g << 2);
    p &= p << 2;
    g |= p & (g << 4);
    p &= p << 4;
    g |= p & (g << 8);
    p &= p << 8;
    g |= p & (g << 16);
    p &= p << 16;
    g | (p & (g << 32))
}

/// [`fill_up`] towards lower bits.
#[inline]
fn fill_down(mut g: u64, mut p: u64) -> u64 {
    g |= p & (g >> 1);
    p &= p >> 1;
    g |= p & (g >> 2);
    p &= p >> 2;
    g |= p & (g >> 4);
    p &= p >> 4;
    g |= p & (g >> 8);
    p &= p >> 8;
    g |= p & (g >> 16);
    p &= p >> 16;
    g | (p & (g >> 32))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_fill_across_words_from_any_seed() {
        // Open bits 60..=70 span two words; a seed at 65 reaches all of them and nothing else.
        let mut open = [0u64; 2];
        for b in (60..=70).chain([72, 73]) {
            open[b / 64] |= 1 << (b % 64);
        }
        let mut seeds = [0u64; 2];
        seeds[1] |= 1 << 1; // bit 65
        fill_runs(&open, &mut seeds);
        let got: Vec<usize> = (0..128)
            .filter(|b| seeds[b / 64] >> (b % 64) & 1 == 1)
            .collect();
        assert_eq!(got, (60..=70).collect::<Vec<_>>());
    }

    #[test]
    fn a_winding_corridor_needs_several_rounds_and_is_filled() {
        // Down, right, up, right, down: only alternating sweeps reach the end. (0, 6) is cut off.
        let rows = ["#.####.", "#.#...#", "#.#.#.#", "#...#.#", "#####.#"];
        let spec = GridSpec {
            rows: rows.len(),
            cols: 7,
            resolution: 1.0,
            origin: [0.0, 0.0],
        };
        let nav: Vec<bool> = rows
            .iter()
            .flat_map(|r| r.chars().map(|c| c == '.'))
            .collect();
        let mut scratch = ReachScratch::new(&spec);
        let mut reach = vec![true; spec.len()];
        fill_reachable(
            &spec,
            spec.full_window(),
            &nav,
            &vec![f32::INFINITY; spec.len()],
            Footprint::NONE,
            (0, 1),
            &mut scratch,
            &mut reach,
        );
        for (i, &n) in nav.iter().enumerate() {
            assert_eq!(reach[i], n && i != spec.index(0, 6), "cell {i}");
        }
        assert_eq!(scratch.rounds, 3);
    }

    /// The reachable set is the planner's: every reachable cell has a path, every other cell beyond
    /// the escape zone none, on random grids with random clearances and a footprint that closes
    /// some cells; no reachable cell is one the robot does not fit on.
    #[test]
    fn reachable_cells_are_exactly_those_the_planner_finds_a_path_to() {
        use crate::plan::{AStar, PlanError, PlanGrid, PlanParams};
        let spec = GridSpec {
            rows: 13,
            cols: 70,
            resolution: 0.05,
            origin: [0.0, 0.0],
        };
        let n = spec.len();
        let footprint = Footprint {
            contact_m: 0.1,
            escape_m: 0.15,
        };
        let params = PlanParams {
            radius_m: 0.12,
            lethal_cost: 50.0,
            costs: crate::plan::PlanCosts {
                value_cost: 1.0,
                inflation_margin_m: 0.1,
                inflation_cost: 2.0,
            },
        };
        let mut rnd = crate::xorshift(0x9e37_79b9_7f4a_7c15u64);
        let mut scratch = ReachScratch::new(&spec);
        let mut astar = AStar::new(spec, 8 * n, n);
        let mut reach = vec![false; n];
        let (mut reached, mut closed) = (0, 0);
        for _ in 0..40 {
            let nav: Vec<bool> = (0..n).map(|_| rnd() % 100 >= 20).collect();
            let clear: Vec<f32> = (0..n).map(|_| (rnd() % 300) as f32 / 1000.0).collect();
            let start = spec.cell_of_index(rnd() as usize % n);
            fill_reachable(
                &spec,
                spec.full_window(),
                &nav,
                &clear,
                footprint,
                start,
                &mut scratch,
                &mut reach,
            );
            let fused = vec![0.5; n];
            let grid = PlanGrid {
                navigable: &nav,
                fused: &fused,
                fused_max: 0.5,
                obstacle_dist: &clear,
                window: spec.full_window(),
                footprint,
            };
            for g in (0..n).step_by(7) {
                let planned = astar.plan(grid, start, spec.cell_of_index(g), &params);
                let (r, c) = spec.cell_of_index(g);
                let in_escape = r.abs_diff(start.0).pow(2) + c.abs_diff(start.1).pow(2) <= 9;
                if reach[g] {
                    reached += 1;
                    assert!(planned.is_ok(), "cell {g}: {planned:?}");
                    assert!(clear[g] >= footprint.contact_m, "cell {g} is no waypoint");
                } else if nav[g] && !in_escape {
                    assert!(
                        matches!(
                            planned,
                            Err(PlanError::NoPath | PlanError::GoalNotNavigable)
                        ),
                        "cell {g}: {planned:?}"
                    );
                    closed += usize::from(clear[g] < footprint.contact_m);
                }
            }
        }
        assert!(reached > 100 && closed > 100, "{reached} {closed}");
    }
}
