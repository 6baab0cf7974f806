//! Exact Euclidean distance transform in linear time (Meijster et al. 2000, with the lower envelope of
//! parabolas of Felzenszwalb & Huttenlocher 2012 for the second phase).
//!
//! For a seed set `S`, the output at cell `p` is `D²(p) = min_{s ∈ S} |p - s|²` in cells², exact
//! (integers up to 2·8192² are exactly representable in the f64 scratch and in f32 up to 2²⁴).
//! Phase 1, per column: `g(r, c)` = distance to the nearest seed in the same column (two sweeps).
//! Phase 2, per row: `D²(r, x) = min_q (x - q)² + g(r, q)²`, the lower envelope of parabolas rooted at
//! every column with a finite `g`. Cells with no seed get `f32::INFINITY`.
//! The envelope is built in exact integer arithmetic: two parabolas rooted at `v < q` meet at
//! `s = ((g_q² + q²) - (g_v² + v²)) / (2(q - v))`, kept as a fraction and compared by cross
//! multiplication (numerators below 2·n², denominators below 2n, products far inside i64), so no
//! rounding can pick a wrong parabola and no division sits in the inner loop.

use crate::map::{GridSpec, Window};

/// Scratch buffers for one transform, sized once for the largest grid line.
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
    pub fn new(spec: &GridSpec) -> Self {
        let n = spec.rows.max(spec.cols);
        Self {
            f: vec![0; n],
            v: vec![0; n],
            z: vec![Frac::INF; n + 1],
            seeded: Vec::with_capacity(n),
        }
    }

    pub fn bytes(&self) -> usize {
        self.f.capacity() * 8
            + self.v.capacity() * 8
            + self.z.capacity() * 16
            + self.seeded.capacity() * 4
    }
}

/// Which cells seed a transform: those whose byte in `flags` (indexed like the grid) has a bit of
/// `mask` set.
#[derive(Debug, Clone, Copy)]
pub struct Seeds<'a> {
    pub flags: &'a [u8],
    pub mask: u8,
}

/// Phase 1 of both transforms: the distance (in cells, capped at `cap`) from each cell of `win` to
/// the nearest seed in its column, into `out`. Both sweeps walk the grid row by row (all columns at
/// once) with compare-selects only, which is cache-friendly and vectorises. Returns whether any seed
/// exists.
fn column_distances(spec: &GridSpec, win: Window, cap: f32, out: &mut [f32], seeds: Seeds) -> bool {
    let cols = spec.cols;
    let mask = seeds.mask;
    let mut any = 0u8;
    for r in win.r0..win.r1 {
        let base = r * cols;
        let flags = &seeds.flags[base + win.c0..base + win.c1];
        for &f in flags {
            any |= f & mask;
        }
        if r == win.r0 {
            let row = &mut out[base + win.c0..base + win.c1];
            for (o, &f) in row.iter_mut().zip(flags) {
                *o = if f & mask != 0 { 0.0 } else { cap };
            }
            continue;
        }
        let (head, tail) = out.split_at_mut(base);
        let above = &head[base - cols + win.c0..base - cols + win.c1];
        let row = &mut tail[win.c0..win.c1];
        for ((o, &a), &f) in row.iter_mut().zip(above).zip(flags) {
            let up = a + 1.0;
            let up = if up < cap { up } else { cap };
            *o = if f & mask != 0 { 0.0 } else { up };
        }
    }
    for r in (win.r0..win.r1.saturating_sub(1)).rev() {
        let (head, tail) = out.split_at_mut((r + 1) * cols);
        let row = &mut head[r * cols + win.c0..r * cols + win.c1];
        for (x, b) in row.iter_mut().zip(&tail[win.c0..win.c1]) {
            let down = b + 1.0;
            *x = if down < *x { down } else { *x };
        }
    }
    any != 0
}

/// Squared EDT over `win` of `spec` into `out` (indexed like the grid; cells outside `win` are not
/// touched), in cells². Returns whether any seed exists; with none, `out` is left undefined.
pub fn squared_edt(
    spec: &GridSpec,
    win: Window,
    scratch: &mut EdtScratch,
    out: &mut [f32],
    seeds: Seeds,
) -> bool {
    let cols = spec.cols;
    // Phase 1: column distances, stored in `out` as plain (not squared) cell counts.
    let any = column_distances(spec, win, f32::INFINITY, out, seeds);
    if !any {
        return false;
    }
    // Phase 2: lower envelope of parabolas along each row. After phase 1 a column's `g` is finite
    // in every row if the column holds a seed and infinite in every row otherwise, so the parabolas
    // of every row are rooted at the same columns: list them once.
    let n = win.cols();
    let EdtScratch { f, v, z, seeded } = scratch;
    seeded.clear();
    let first = &out[win.r0 * cols + win.c0..win.r0 * cols + win.c1];
    seeded.extend((0..n as u32).filter(|&q| first[q as usize].is_finite()));
    for r in win.r0..win.r1 {
        let row = &mut out[r * cols + win.c0..r * cols + win.c1];
        let mut k: isize = -1;
        for &q in seeded.iter() {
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
            // No seed in any column reachable from this row: cannot happen when `any` is set, since
            // phase 1 propagates every seed along its whole column; keep the row infinite anyway.
            row.fill(f32::INFINITY);
            continue;
        }
        // Parabola `j` is lowest on the integers in (z[j], z[j + 1]]: fill each such span with a
        // plain arithmetic loop. Values are integers below 2^24, exact in f32.
        let mut x0 = 0usize;
        for j in 0..=k as usize {
            let x1 = if j == k as usize {
                n
            } else {
                z[j + 1].floor_plus_one().clamp(x0 as i64, n as i64) as usize
            };
            let (vj, fj) = (v[j] as f32, f[v[j]] as f32);
            for (x, cell) in row[x0..x1].iter_mut().enumerate() {
                let dx = (x0 + x) as f32 - vj;
                *cell = dx * dx + fj;
            }
            x0 = x1;
        }
    }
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
        let mut s = EdtScratch::new(&spec);
        squared_edt(
            &spec,
            spec.full_window(),
            &mut s,
            &mut out,
            Seeds {
                flags: &bytes(seeds),
                mask: 1,
            },
        );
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
        fn window_equals_full_grid_when_it_holds_every_seed(r0 in 0usize..5, c0 in 0usize..5, bits in proptest::collection::vec(0u8..6, 100)) {
            let (rows, cols) = (10, 10);
            let win = Window { r0, c0, r1: rows, c1: cols };
            let seeds: Vec<bool> = (0..rows * cols).map(|i| win.contains((i / cols, i % cols)) && bits[i] == 0).collect();
            let full = run(rows, cols, &seeds);
            let spec = GridSpec { rows, cols, resolution: 1.0, origin: [0.0, 0.0] };
            let mut out = vec![-1.0; rows * cols];
            let mut s = EdtScratch::new(&spec);
            squared_edt(&spec, win, &mut s, &mut out, Seeds { flags: &bytes(&seeds), mask: 1 });
            for i in 0..rows * cols {
                if win.contains((i / cols, i % cols)) { prop_assert_eq!(out[i], full[i]); } else { prop_assert_eq!(out[i], -1.0); }
            }
        }
    }
}

/// Distance to the nearest seed in metres, exact where it is at most `cap_cells` cells and
/// `f32::INFINITY` beyond, over `win` of `spec` into `out`. Returns whether any seed exists.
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
    row_buf: &mut Vec<f32>,
    out: &mut [f32],
    seeds: Seeds,
) -> bool {
    let cols = spec.cols;
    let k = cap_cells;
    let any = column_distances(spec, win, (k + 1) as f32, out, seeds);
    let n = win.cols();
    let cap2 = (k * k) as f32;
    // Squared column distances of one row, padded by `k` on both sides with values past the cap.
    debug_assert!(row_buf.capacity() >= n + 2 * k);
    row_buf.clear();
    row_buf.resize(n + 2 * k, f32::INFINITY);
    let res = spec.resolution;
    for r in win.r0..win.r1 {
        let row = &mut out[r * cols + win.c0..r * cols + win.c1];
        for (dst, g) in row_buf[k..k + n].iter_mut().zip(row.iter()) {
            *dst = g * g;
        }
        // Offsets outermost so the inner loop runs over contiguous cells; a plain compare-select
        // (not `f32::min`, whose NaN rules block it) lets it vectorise.
        row.copy_from_slice(&row_buf[k..k + n]);
        for j in 0..2 * k + 1 {
            if j == k {
                continue;
            }
            let dq = j as f32 - k as f32;
            let dq2 = dq * dq;
            for (cell, g2) in row.iter_mut().zip(&row_buf[j..j + n]) {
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
    }
    any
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
            let mut s = EdtScratch::new(&spec);
            let any = squared_edt(&spec, spec.full_window(), &mut s, &mut exact, Seeds { flags: &bytes(&seeds), mask: 1 });
            let mut out = vec![0.0; rows * cols];
            let mut buf = Vec::with_capacity(cols + 2 * cap);
            let any2 = bounded_distance(&spec, spec.full_window(), cap, &mut buf, &mut out, Seeds { flags: &bytes(&seeds), mask: 1 });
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
