//! Exact Euclidean distance transform in linear time (Meijster et al. 2000, with the lower envelope of
//! parabolas of Felzenszwalb & Huttenlocher 2012 for the second phase).
//!
//! For a seed set `S`, the output at cell `p` is `D²(p) = min_{s ∈ S} |p - s|²` in cells², exact
//! (integers up to 2·8192² are exactly representable in the f64 scratch and in f32 up to 2²⁴).
//! Phase 1, per column: `g(r, c)` = distance to the nearest seed in the same column (two sweeps).
//! Phase 2, per row: `D²(r, x) = min_q (x - q)² + g(r, q)²`, the lower envelope of parabolas rooted at
//! every column with a finite `g`. Cells with no seed get `f32::INFINITY`.

use crate::map::{GridSpec, Window};

/// Scratch buffers for one transform, sized once for the largest grid line.
#[derive(Debug, Clone)]
pub struct EdtScratch {
    f: Vec<f64>,
    v: Vec<usize>,
    z: Vec<f64>,
}

impl EdtScratch {
    pub fn new(spec: &GridSpec) -> Self {
        let n = spec.rows.max(spec.cols);
        Self {
            f: vec![0.0; n],
            v: vec![0; n],
            z: vec![0.0; n + 1],
        }
    }

    pub fn bytes(&self) -> usize {
        self.f.capacity() * 8 + self.v.capacity() * 8 + self.z.capacity() * 8
    }
}

/// Phase 1 of both transforms: the distance (in cells, capped at `cap`) from each cell of `win` to
/// the nearest seed in its column, into `out`. Both sweeps walk the grid row by row (all columns at
/// once), which is cache-friendly and vectorises. Returns whether any seed exists.
fn column_distances(
    spec: &GridSpec,
    win: Window,
    cap: f32,
    out: &mut [f32],
    is_seed: impl Fn(usize) -> bool,
) -> bool {
    let cols = spec.cols;
    let mut any = false;
    for r in win.r0..win.r1 {
        let base = r * cols;
        for c in win.c0..win.c1 {
            let i = base + c;
            out[i] = if is_seed(i) {
                any = true;
                0.0
            } else if r > win.r0 {
                (out[i - cols] + 1.0).min(cap)
            } else {
                cap
            };
        }
    }
    for r in (win.r0..win.r1.saturating_sub(1)).rev() {
        let (head, tail) = out.split_at_mut((r + 1) * cols);
        let row = &mut head[r * cols + win.c0..r * cols + win.c1];
        for (x, b) in row.iter_mut().zip(&tail[win.c0..win.c1]) {
            *x = x.min(b + 1.0);
        }
    }
    any
}

/// Squared EDT over `win` of `spec` into `out` (indexed like the grid; cells outside `win` are not
/// touched). Seeds are the cells for which `is_seed(index)` holds. Returns whether any seed exists.
pub fn squared_edt(
    spec: &GridSpec,
    win: Window,
    scratch: &mut EdtScratch,
    out: &mut [f32],
    is_seed: impl Fn(usize) -> bool,
) -> bool {
    let cols = spec.cols;
    let inf = f32::INFINITY;
    // Phase 1: column distances, stored in `out` as plain (not squared) cell counts.
    let any = column_distances(spec, win, f32::INFINITY, out, is_seed);
    if !any {
        return false;
    }
    // Phase 2: lower envelope of parabolas along each row.
    let n = win.cols();
    let EdtScratch { f, v, z } = scratch;
    for r in win.r0..win.r1 {
        let row = &mut out[r * cols + win.c0..r * cols + win.c1];
        let mut k: isize = -1;
        for q in 0..n {
            let g = row[q];
            if !g.is_finite() {
                continue;
            }
            let fq = (g as f64) * (g as f64);
            f[q] = fq;
            if k < 0 {
                k = 0;
                v[0] = q;
                z[0] = f64::NEG_INFINITY;
                z[1] = f64::INFINITY;
                continue;
            }
            let qf = q as f64;
            let mut s;
            loop {
                let vk = v[k as usize];
                let vkf = vk as f64;
                s = ((fq + qf * qf) - (f[vk] + vkf * vkf)) / (2.0 * qf - 2.0 * vkf);
                if s <= z[k as usize] {
                    k -= 1;
                    // z[0] is -inf, so k never drops below 0 here.
                } else {
                    break;
                }
            }
            k += 1;
            v[k as usize] = q;
            z[k as usize] = s;
            z[k as usize + 1] = f64::INFINITY;
        }
        if k < 0 {
            // No seed in any column reachable from this row: cannot happen when `any` is set, since
            // phase 1 propagates every seed along its whole column; keep the row infinite anyway.
            row.fill(inf);
            continue;
        }
        let mut k = 0usize;
        for (x, cell) in row.iter_mut().enumerate() {
            let xf = x as f64;
            while z[k + 1] < xf {
                k += 1;
            }
            let dx = xf - v[k] as f64;
            *cell = (dx * dx + f[v[k]]) as f32;
        }
    }
    true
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
        squared_edt(&spec, spec.full_window(), &mut s, &mut out, |i| seeds[i]);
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
            squared_edt(&spec, win, &mut s, &mut out, |i| seeds[i]);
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
    is_seed: impl Fn(usize) -> bool,
) -> bool {
    let cols = spec.cols;
    let k = cap_cells;
    let any = column_distances(spec, win, (k + 1) as f32, out, is_seed);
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
            let any = squared_edt(&spec, spec.full_window(), &mut s, &mut exact, |i| seeds[i]);
            let mut out = vec![0.0; rows * cols];
            let mut buf = Vec::with_capacity(cols + 2 * cap);
            let any2 = bounded_distance(&spec, spec.full_window(), cap, &mut buf, &mut out, |i| seeds[i]);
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
