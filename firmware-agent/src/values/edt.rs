//! Exact Euclidean distance transforms in linear time (Meijster et al. 2000, with the lower envelope
//! of parabolas of Felzenszwalb & Huttenlocher 2012 for the second phase).
//!
//! For a seed set `S`, [`squared_edt`] gives at cell `p` `D²(p) = min_{s ∈ S} |p - s|²` in cells²,
//! exact (integers below 2²⁴ are exact in f32, which holds for grids up to 2 896 cells a side).
//! Phase 1, per column: `g(r, c)` = distance to the nearest seed in the same column (a downward and
//! an upward sweep). Phase 2, per row: `D²(r, x) = min_q (x - q)² + g(r, q)²`, the lower envelope of
//! parabolas rooted at every column with a finite `g`. Cells with no seed get `f32::INFINITY`.
//! The envelope is built in exact integer arithmetic: two parabolas rooted at `v < q` meet at
//! `s = ((g_q² + q²) - (g_v² + v²)) / (2(q - v))`, kept as a fraction and compared by cross
//! multiplication (numerators below 2·n², denominators below 2n, products far inside i64), so no
//! rounding can pick a wrong parabola and no division sits in the inner loop.
//!
//! Memory traffic, not arithmetic, bounds these transforms on a large grid, so each makes two passes
//! over it: the downward sweep, then the upward sweep, which finishes a row's `g` and at once runs
//! phase 2 (and the caller's statistics) on that row while it is in cache.

use crate::map::{GridSpec, Window};

/// Scratch buffers for the transforms, sized once for the largest grid line.
#[derive(Debug, Clone)]
pub struct EdtScratch {
    /// `g²` of each column of the current row.
    f: Vec<i64>,
    /// Roots of the parabolas on the envelope.
    v: Vec<usize>,
    /// Where parabola `k` starts being the lowest: `z[k] = num / den`, `den > 0`.
    z: Vec<Frac>,
    /// Window columns holding a seed: the only ones with a finite `g`, in every row.
    seeded: Vec<u32>,
    /// Phase-1 column distances of the row below the current one in the upward sweep (the grid
    /// row itself already holds its phase-2 result).
    below: Vec<f32>,
    /// One row of squared column distances padded on both sides (the bounded transform).
    padded: Vec<f32>,
}

/// A fraction with a positive denominator (`den == 0` encodes +inf and -inf by the sign of `num`).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Frac {
    num: i64,
    den: i64,
}

impl Frac {
    const NEG_INF: Frac = Frac { num: -1, den: 0 };
    const INF: Frac = Frac { num: 1, den: 0 };

    /// `self <= o`, for `self` finite.
    #[inline]
    fn le(self, o: Frac) -> bool {
        if o.den == 0 {
            return o.num > 0;
        }
        self.num * o.den <= o.num * self.den
    }

    /// The number of integers `x >= 0` with `x <= self`, for `self` finite.
    #[inline]
    fn floor_plus_one(self) -> i64 {
        self.num.div_euclid(self.den) + 1
    }
}

impl EdtScratch {
    /// `max_cap_cells`: the largest cap [`bounded_distance`] will be called with.
    pub fn new(spec: &GridSpec, max_cap_cells: usize) -> Self {
        let n = spec.rows.max(spec.cols);
        Self {
            f: vec![0; n],
            v: vec![0; n],
            z: vec![Frac::INF; n + 1],
            seeded: Vec::with_capacity(n),
            below: vec![0.0; n],
            padded: vec![0.0; spec.cols + 2 * max_cap_cells],
        }
    }

    pub fn bytes(&self) -> usize {
        self.f.capacity() * 8
            + self.v.capacity() * 8
            + self.z.capacity() * 16
            + self.seeded.capacity() * 4
            + (self.below.capacity() + self.padded.capacity()) * 4
    }
}

/// Which cells seed a transform: those whose byte in `flags` (indexed like the grid) has a bit of
/// `mask` set.
#[derive(Debug, Clone, Copy)]
pub struct Seeds<'a> {
    pub flags: &'a [u8],
    pub mask: u8,
}

/// Phase 1, downward sweep: each cell of `win` gets its distance (in cells, capped at `cap`) to the
/// nearest seed at or above it in its column. Returns whether any seed exists.
fn sweep_down(spec: &GridSpec, win: Window, cap: f32, out: &mut [f32], seeds: Seeds) -> bool {
    let cols = spec.cols;
    let mut any = 0u8;
    for r in win.r0..win.r1 {
        let base = r * cols;
        let flags = &seeds.flags[base + win.c0..base + win.c1];
        let (head, tail) = out.split_at_mut(base);
        let row = &mut tail[win.c0..win.c1];
        any |= if r == win.r0 {
            first_row(row, flags, seeds.mask, cap)
        } else {
            let above = &head[base - cols + win.c0..base - cols + win.c1];
            step_from_above(row, above, flags, seeds.mask, cap)
        };
    }
    any != 0
}

/// Phase 1 then phase 2, upward: finishes each row's column distances from the row below (whose
/// distances `scratch.below` keeps), then hands the row to `finish(row_index, row, below_scratch…)`.
/// `finish` receives the row holding its final column distances and replaces them in place.
fn sweep_up(
    spec: &GridSpec,
    win: Window,
    out: &mut [f32],
    below: &mut [f32],
    mut finish: impl FnMut(usize, &mut [f32]),
) {
    let cols = spec.cols;
    let n = win.cols();
    let below = &mut below[..n];
    for r in (win.r0..win.r1).rev() {
        let row = &mut out[r * cols + win.c0..r * cols + win.c1];
        if r + 1 < win.r1 {
            step_from_below(row, below);
        }
        below.copy_from_slice(row);
        finish(r, row);
    }
}

// The row kernels take slices as arguments, which tells the compiler they do not alias: all of them
// vectorise.

/// The first row of the downward sweep: 0 on seeds, `cap` elsewhere. Returns the OR of the seed bits.
#[inline(never)]
fn first_row(row: &mut [f32], flags: &[u8], mask: u8, cap: f32) -> u8 {
    let mut any = 0;
    for (o, &f) in row.iter_mut().zip(flags) {
        any |= f & mask;
        *o = if f & mask != 0 { 0.0 } else { cap };
    }
    any
}

/// Downward: 0 on seeds, else one more than the cell above, capped. Returns the OR of the seed bits.
#[inline(never)]
fn step_from_above(row: &mut [f32], above: &[f32], flags: &[u8], mask: u8, cap: f32) -> u8 {
    let mut any = 0;
    for ((o, &a), &f) in row.iter_mut().zip(above).zip(flags) {
        any |= f & mask;
        let up = a + 1.0;
        let up = if up < cap { up } else { cap };
        *o = if f & mask != 0 { 0.0 } else { up };
    }
    any
}

/// Upward: the smaller of the cell and one more than the cell below.
#[inline(never)]
fn step_from_below(row: &mut [f32], below: &[f32]) {
    for (x, &b) in row.iter_mut().zip(below) {
        let down = b + 1.0;
        *x = if down < *x { down } else { *x };
    }
}

/// Squared EDT over `win` of `spec` into `out` (indexed like the grid; cells outside `win` are not
/// touched), in cells². Returns `None` when there is no seed (then every cell of `win` is
/// infinite), else the smallest and largest squared distance over the cells where `mask` holds
/// (`(inf, -inf)` when it holds nowhere) — the range the value maps normalise by.
pub fn squared_edt(
    spec: &GridSpec,
    win: Window,
    scratch: &mut EdtScratch,
    out: &mut [f32],
    seeds: Seeds,
    mask: &[bool],
) -> Option<(f32, f32)> {
    let cols = spec.cols;
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    let any = squared_edt_rows(spec, win, scratch, out, seeds, |r, row| {
        let m = &mask[r * cols + win.c0..r * cols + win.c1];
        let (l, h) = super::lanes::masked_min_max(row, m);
        lo = if l < lo { l } else { lo };
        hi = if h > hi { h } else { hi };
    });
    any.then_some((lo, hi))
}

/// [`squared_edt`] that hands each finished row (window columns only) to `row_done(row_index,
/// row)` while it is in cache, instead of computing a range. Returns whether any seed exists;
/// `row_done` is not called when none does.
pub fn squared_edt_rows(
    spec: &GridSpec,
    win: Window,
    scratch: &mut EdtScratch,
    out: &mut [f32],
    seeds: Seeds,
    mut row_done: impl FnMut(usize, &[f32]),
) -> bool {
    let cols = spec.cols;
    if !sweep_down(spec, win, f32::INFINITY, out, seeds) {
        return false;
    }
    // After phase 1 a column's `g` is finite in every row if the column holds a seed and infinite in
    // every row otherwise, so every row's parabolas are rooted at the same columns. The downward
    // sweep already tells which: the last row is finite exactly there.
    let n = win.cols();
    let EdtScratch {
        f,
        v,
        z,
        seeded,
        below,
        ..
    } = scratch;
    seeded.clear();
    let last = &out[(win.r1 - 1) * cols + win.c0..(win.r1 - 1) * cols + win.c1];
    seeded.extend((0..n as u32).filter(|&q| last[q as usize].is_finite()));
    sweep_up(spec, win, out, below, |r, row| {
        lower_envelope(row, seeded, f, v, z);
        row_done(r, row);
    });
    true
}

/// Phase 2 on one row: replaces the column distances `row` (finite exactly at `seeded`) by
/// `min_q (x - q)² + g(q)²`.
fn lower_envelope(row: &mut [f32], seeded: &[u32], f: &mut [i64], v: &mut [usize], z: &mut [Frac]) {
    let n = row.len();
    let mut k: isize = -1;
    for &q in seeded {
        let q = q as usize;
        let g = row[q] as i64;
        let fq = g * g;
        f[q] = fq;
        if k < 0 {
            k = 0;
            v[0] = q;
            z[0] = Frac::NEG_INF;
            z[1] = Frac::INF;
            continue;
        }
        let qi = q as i64;
        let meet = |vk: usize| {
            let vi = vk as i64;
            Frac {
                num: (fq + qi * qi) - (f[vk] + vi * vi),
                den: 2 * (qi - vi),
            }
        };
        let mut s = meet(v[k as usize]);
        // z[0] is -inf, so the envelope never empties.
        while k > 0 && s.le(z[k as usize]) {
            k -= 1;
            s = meet(v[k as usize]);
        }
        k += 1;
        v[k as usize] = q;
        z[k as usize] = s;
        z[k as usize + 1] = Frac::INF;
    }
    if k < 0 {
        // No seeded column: cannot happen when a seed exists, since phase 1 carries every seed along
        // its whole column; keep the row infinite anyway.
        row.fill(f32::INFINITY);
        return;
    }
    // Parabola `j` is lowest on the integers in (z[j], z[j + 1]]: fill each such span with a plain
    // arithmetic loop. Values are integers below 2^24, exact in f32.
    let mut x0 = 0usize;
    for j in 0..=k as usize {
        let x1 = if j == k as usize {
            n
        } else {
            z[j + 1].floor_plus_one().clamp(x0 as i64, n as i64) as usize
        };
        let (vj, fj) = (v[j] as f32, f[v[j]] as f32);
        // i32 columns: their conversion to f32 vectorises, a usize's does not.
        for (x, cell) in (x0 as i32..x1 as i32).zip(&mut row[x0..x1]) {
            let dx = x as f32 - vj;
            *cell = dx * dx + fj;
        }
        x0 = x1;
    }
}

/// Distance to the nearest seed in metres, exact where it is at most `cap_cells` cells and
/// `f32::INFINITY` beyond, over `win` of `spec` into `out`. Returns whether any seed exists.
/// `cap_cells` must not exceed the one `scratch` was made for.
///
/// Within the cap the nearest seed `s` has `|s.r - r| ≤ cap` and `|s.c - c| ≤ cap`, so phase 1 (the
/// column distance, capped at `cap + 1`) is exact for it and phase 2 only needs the `2·cap + 1`
/// columns around each cell: `D²(r, x) = min_{|q - x| ≤ cap} (x - q)² + g(r, q)²`. That fixed-width
/// inner loop is what makes this several times cheaper than [`squared_edt`] on cluttered maps,
/// where every column holds a seed and the parabola envelope is at its slowest.
pub fn bounded_distance(
    spec: &GridSpec,
    win: Window,
    cap_cells: usize,
    scratch: &mut EdtScratch,
    out: &mut [f32],
    seeds: Seeds,
) -> bool {
    let k = cap_cells;
    let n = win.cols();
    let any = sweep_down(spec, win, (k + 1) as f32, out, seeds);
    if !any {
        super::fill_window(out, spec, win, f32::INFINITY);
        return false;
    }
    let cap2 = (k * k) as f32;
    let res = spec.resolution;
    let EdtScratch { below, padded, .. } = scratch;
    // Squared column distances of one row, padded by `k` on both sides with values past the cap.
    let padded = &mut padded[..n + 2 * k];
    padded.fill(f32::INFINITY);
    sweep_up(spec, win, out, below, |_, row| {
        for (dst, g) in padded[k..k + n].iter_mut().zip(row.iter()) {
            *dst = g * g;
        }
        // Offsets outermost so the inner loop runs over contiguous cells; a plain compare-select
        // (not `f32::min`, whose NaN rules block it) lets it vectorise.
        row.copy_from_slice(&padded[k..k + n]);
        for j in 0..2 * k + 1 {
            if j == k {
                continue;
            }
            let dq = j as f32 - k as f32;
            let dq2 = dq * dq;
            for (cell, g2) in row.iter_mut().zip(&padded[j..j + n]) {
                let v = dq2 + g2;
                *cell = if v < *cell { v } else { *cell };
            }
        }
        for cell in row.iter_mut() {
            *cell = if *cell <= cap2 {
                cell.sqrt() * res
            } else {
                f32::INFINITY
            };
        }
    });
    true
}

/// Test seeds as flag bytes with mask 1.
#[cfg(test)]
fn bytes(seeds: &[bool]) -> Vec<u8> {
    seeds.iter().map(|&s| s as u8).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute(rows: usize, cols: usize, seeds: &[bool]) -> Vec<f32> {
        let mut out = vec![f32::INFINITY; rows * cols];
        for r in 0..rows {
            for c in 0..cols {
                for (j, _) in seeds.iter().enumerate().filter(|(_, s)| **s) {
                    let (sr, sc) = (j / cols, j % cols);
                    let d = (r as f32 - sr as f32).powi(2) + (c as f32 - sc as f32).powi(2);
                    out[r * cols + c] = out[r * cols + c].min(d);
                }
            }
        }
        out
    }

    fn run(rows: usize, cols: usize, seeds: &[bool]) -> Vec<f32> {
        let spec = GridSpec {
            rows,
            cols,
            resolution: 1.0,
            origin: [0.0, 0.0],
        };
        let mut out = vec![0.0; rows * cols];
        let mut s = EdtScratch::new(&spec, 0);
        let mask = vec![true; rows * cols];
        let range = squared_edt(
            &spec,
            spec.full_window(),
            &mut s,
            &mut out,
            Seeds {
                flags: &bytes(seeds),
                mask: 1,
            },
            &mask,
        );
        // The range over an all-true mask is the plain min and max.
        let plain = out
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &x| {
                (l.min(x), h.max(x))
            });
        assert_eq!(range, seeds.iter().any(|&s| s).then_some(plain));
        out
    }

    #[test]
    fn single_seed_hand_computed() {
        let mut seeds = vec![false; 12];
        seeds[5] = true; // (1, 1) in a 3 x 4 grid
        let d = run(3, 4, &seeds);
        assert_eq!(
            d,
            vec![2.0, 1.0, 2.0, 5.0, 1.0, 0.0, 1.0, 4.0, 2.0, 1.0, 2.0, 5.0]
        );
    }

    #[test]
    fn no_seed_is_infinite() {
        let d = run(2, 3, &[false; 6]);
        assert!(d.iter().all(|x| x.is_infinite()));
    }

    proptest! {
        #[test]
        fn equals_brute_force(rows in 1usize..24, cols in 1usize..24, seed_bits in proptest::collection::vec(0u8..10, 576)) {
            let seeds: Vec<bool> = (0..rows * cols).map(|i| seed_bits[i] == 0).collect();
            prop_assert_eq!(run(rows, cols, &seeds), brute(rows, cols, &seeds));
        }

        #[test]
        fn range_is_over_the_masked_cells(rows in 1usize..16, cols in 1usize..16, bits in proptest::collection::vec(0u8..8, 256), mbits in proptest::collection::vec(any::<bool>(), 256)) {
            let seeds: Vec<bool> = (0..rows * cols).map(|i| bits[i] == 0).collect();
            let mask = &mbits[..rows * cols];
            let spec = GridSpec { rows, cols, resolution: 1.0, origin: [0.0, 0.0] };
            let mut out = vec![0.0; rows * cols];
            let mut s = EdtScratch::new(&spec, 0);
            let range = squared_edt(&spec, spec.full_window(), &mut s, &mut out, Seeds { flags: &bytes(&seeds), mask: 1 }, mask);
            let want = brute(rows, cols, &seeds).iter().zip(mask).filter(|(_, &m)| m)
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), (&x, _)| (l.min(x), h.max(x)));
            prop_assert_eq!(range, seeds.iter().any(|&s| s).then_some(want));
        }

        #[test]
        fn window_equals_full_grid_when_it_holds_every_seed(r0 in 0usize..5, c0 in 0usize..5, bits in proptest::collection::vec(0u8..6, 100)) {
            let (rows, cols) = (10, 10);
            let win = Window { r0, c0, r1: rows, c1: cols };
            let seeds: Vec<bool> = (0..rows * cols).map(|i| win.contains((i / cols, i % cols)) && bits[i] == 0).collect();
            let full = run(rows, cols, &seeds);
            let spec = GridSpec { rows, cols, resolution: 1.0, origin: [0.0, 0.0] };
            let mut out = vec![-1.0; rows * cols];
            let mut s = EdtScratch::new(&spec, 0);
            squared_edt(&spec, win, &mut s, &mut out, Seeds { flags: &bytes(&seeds), mask: 1 }, &[false; 100]);
            for i in 0..rows * cols {
                if win.contains((i / cols, i % cols)) { prop_assert_eq!(out[i], full[i]); } else { prop_assert_eq!(out[i], -1.0); }
            }
        }
    }
}

#[cfg(test)]
mod bounded_tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn bounded_equals_exact_within_the_cap(rows in 1usize..30, cols in 1usize..30, cap in 0usize..9, bits in proptest::collection::vec(0u8..12, 900)) {
            let spec = GridSpec { rows, cols, resolution: 0.05, origin: [0.0, 0.0] };
            let seeds: Vec<bool> = (0..rows * cols).map(|i| bits[i] == 0).collect();
            let mut exact = vec![0.0; rows * cols];
            let mut s = EdtScratch::new(&spec, cap);
            let any = squared_edt(&spec, spec.full_window(), &mut s, &mut exact, Seeds { flags: &bytes(&seeds), mask: 1 }, &vec![false; rows * cols]).is_some();
            let mut out = vec![0.0; rows * cols];
            let any2 = bounded_distance(&spec, spec.full_window(), cap, &mut s, &mut out, Seeds { flags: &bytes(&seeds), mask: 1 });
            prop_assert_eq!(any, any2);
            for i in 0..rows * cols {
                if exact[i] <= (cap * cap) as f32 {
                    prop_assert!((out[i] - exact[i].sqrt() * 0.05).abs() < 1e-6, "cell {}: {} vs {}", i, out[i], exact[i]);
                } else {
                    prop_assert!(out[i].is_infinite());
                }
            }
        }
    }
}
