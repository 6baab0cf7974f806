//! The obstacle-clearance field (distance to the nearest obstacle cell, exact up to a cap), kept
//! across decisions.
//!
//! The bounded transform is local: the value at a cell depends only on the obstacle cells within
//! `cap` of it. So only cells within `reach = cap + 1` of a change can change: of a row whose
//! obstacles changed, or of the rows and columns a grown window added. A transform over a band of
//! rows (or columns) is exact on the cells at least `reach` inside it, so each change is folded in
//! by one band transform reaching `reach` beyond the cells that can change, after which the band's
//! outer strips, whose values the band alone cannot give, are put back. Order: first the band of
//! changed and added rows (over the new window's width), then a band per side for added columns
//! (over all rows), which also fixes the added columns the row band's outer strips left stale.
//! A window that does not hold the last one, or a field that was cleared, recomputes in full.
//!
//! The obstacle cells of every row are kept as bits in grid columns, eight to a word; a decision
//! compares them (the obstacle bit of eight flag bytes is one masked `u64`) over the columns of the
//! last window.

use super::edt::{bounded_distance, EdtScratch, Seeds};
use crate::map::{GridSpec, Window};

#[derive(Debug, Clone)]
pub struct ClearanceField {
    /// Per grid row at the last update: its flag bytes masked to the obstacle bit, eight to a
    /// word (word `k`: columns `8k..8k+8`), cells outside the window 0; `words` words per row.
    bits: Vec<u64>,
    words: usize,
    /// The outer strips of a band, saved while the band is recomputed.
    saved: Vec<f32>,
    /// The window `bits` and the field describe; `None`: recompute in full.
    window: Option<Window>,
    /// Rows and columns recomputed by the last update (for tests and benchmarks): the row band's
    /// rows (every row when in full), the column bands' columns.
    pub last_rows: usize,
    pub last_cols: usize,
}

/// Which way a band runs.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Axis {
    Rows,
    Cols,
}

/// The `u64` whose bytes `j` with `lo <= j < hi` are `0xff` (in memory order, like the flag words).
fn byte_mask(lo: usize, hi: usize) -> u64 {
    let mut b = [0u8; 8];
    for x in b.iter_mut().take(hi.min(8)).skip(lo) {
        *x = 0xff;
    }
    u64::from_ne_bytes(b)
}

impl ClearanceField {
    /// `cap_cells`: the largest cap [`update`](Self::update) will be called with.
    pub fn new(spec: &GridSpec, cap_cells: usize) -> Self {
        let words = spec.cols.div_ceil(8);
        Self {
            bits: vec![0; spec.rows * words],
            words,
            saved: vec![0.0; 2 * (cap_cells + 1) * spec.rows.max(spec.cols)],
            window: None,
            last_rows: 0,
            last_cols: 0,
        }
    }

    pub fn bytes(&self) -> usize {
        self.bits.capacity() * 8 + self.saved.capacity() * 4
    }

    /// Forget the field: the next update recomputes it in full.
    pub fn invalidate(&mut self) {
        self.window = None;
    }

    /// Brings `out` up to date with the obstacle cells (`seeds`) of `win`: the same values as
    /// [`bounded_distance`] over `win`, recomputing only the cells that can have changed.
    pub fn update(
        &mut self,
        spec: &GridSpec,
        win: Window,
        cap: usize,
        edt: &mut EdtScratch,
        out: &mut [f32],
        seeds: Seeds,
    ) {
        let old = self.window.filter(|o| !o.is_empty() && win.holds(o));
        let cols = spec.cols;
        let mask = u64::from_ne_bytes([seeds.mask; 8]);
        let (w0, w1) = (win.c0 / 8, win.c1.div_ceil(8));
        let mut changed: Option<(usize, usize)> = None;
        for r in win.r0..win.r1 {
            let kept_row = old.filter(|o| r >= o.r0 && r < o.r1);
            let mut differs = kept_row.is_none();
            for k in w0..w1 {
                let (lo, hi) = ((8 * k).max(win.c0), (8 * k + 8).min(win.c1));
                let mut b = [0u8; 8];
                b[lo - 8 * k..hi - 8 * k]
                    .copy_from_slice(&seeds.flags[r * cols + lo..r * cols + hi]);
                let w = u64::from_ne_bytes(b) & mask;
                let stored = &mut self.bits[r * self.words + k];
                if let Some(o) = kept_row {
                    let in_old = byte_mask(o.c0.saturating_sub(8 * k), o.c1.saturating_sub(8 * k));
                    differs |= (*stored ^ w) & in_old != 0;
                }
                *stored = w;
            }
            if differs {
                changed = Some(changed.map_or((r, r), |(lo, _)| (lo, r)));
            }
        }
        self.window = Some(win);
        self.last_rows = 0;
        self.last_cols = 0;
        let Some(o) = old else {
            self.last_rows = win.rows();
            bounded_distance(spec, win, cap, edt, out, seeds);
            return;
        };
        let bands = [
            changed.map(|span| (Axis::Rows, span)),
            (win.c0 < o.c0).then(|| (Axis::Cols, (win.c0, o.c0 - 1))),
            (o.c1 < win.c1).then(|| (Axis::Cols, (o.c1, win.c1 - 1))),
        ];
        for (axis, span) in bands.into_iter().flatten() {
            self.band(spec, win, cap, edt, out, seeds, axis, span);
        }
    }

    /// Recomputes the cells within `cap + 1` of rows (or columns) `lo..=hi` of `win`.
    #[allow(clippy::too_many_arguments)]
    fn band(
        &mut self,
        spec: &GridSpec,
        win: Window,
        cap: usize,
        edt: &mut EdtScratch,
        out: &mut [f32],
        seeds: Seeds,
        axis: Axis,
        (lo, hi): (usize, usize),
    ) {
        let reach = cap + 1;
        let (start, end) = match axis {
            Axis::Rows => (win.r0, win.r1),
            Axis::Cols => (win.c0, win.c1),
        };
        // The cells that can change, and the band whose transform is exact on them.
        let keep = (
            lo.saturating_sub(reach).max(start),
            (hi + reach + 1).min(end),
        );
        let outer = (
            keep.0.saturating_sub(reach).max(start),
            (keep.1 + reach).min(end),
        );
        // `win` cut to `a..b` along the axis.
        let span = |a: usize, b: usize| match axis {
            Axis::Rows => Window {
                r0: a,
                r1: b,
                ..win
            },
            Axis::Cols => Window {
                c0: a,
                c1: b,
                ..win
            },
        };
        let band = span(outer.0, outer.1);
        let strips = [span(outer.0, keep.0), span(keep.1, outer.1)];
        let cols = spec.cols;
        let mut k = 0;
        for s in strips {
            for r in s.r0..s.r1 {
                self.saved[k..k + s.cols()].copy_from_slice(&out[r * cols + s.c0..r * cols + s.c1]);
                k += s.cols();
            }
        }
        bounded_distance(spec, band, cap, edt, out, seeds);
        let mut k = 0;
        for s in strips {
            for r in s.r0..s.r1 {
                out[r * cols + s.c0..r * cols + s.c1].copy_from_slice(&self.saved[k..k + s.cols()]);
                k += s.cols();
            }
        }
        match axis {
            Axis::Rows => self.last_rows = keep.1 - keep.0,
            Axis::Cols => self.last_cols += keep.1 - keep.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn full(spec: &GridSpec, win: Window, cap: usize, flags: &[u8]) -> Vec<f32> {
        let mut out = vec![f32::INFINITY; spec.len()];
        let mut edt = EdtScratch::new(spec, cap);
        bounded_distance(spec, win, cap, &mut edt, &mut out, Seeds { flags, mask: 1 });
        out
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Over a sequence of random obstacle edits (a band of rows, single cells, nothing, anywhere
        /// on the grid) and window growths (each side by 0-5 cells), the kept field equals a full
        /// transform after every update, in the window.
        #[test]
        fn kept_field_equals_a_full_transform(
            rows in 20usize..70,
            cols in 20usize..150,
            cap in 1usize..6,
            seed in any::<u64>(),
            steps in 1usize..6,
        ) {
            let spec = GridSpec { rows, cols, resolution: 0.05, origin: [0.0, 0.0] };
            let bound = Window { r0: 2, c0: 3, r1: rows - 1, c1: cols - 2 };
            let mut rng = seed;
            let mut next = move || {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                rng
            };
            let mut flags: Vec<u8> = (0..spec.len()).map(|_| (next() % 9 == 0) as u8).collect();
            let inset = |x: u64| (x % 7) as usize;
            let mut win = Window {
                r0: bound.r0 + inset(next()),
                c0: bound.c0 + inset(next()),
                r1: bound.r1 - inset(next()),
                c1: bound.c1 - inset(next()),
            };
            let mut field = ClearanceField::new(&spec, cap);
            let mut edt = EdtScratch::new(&spec, cap);
            let mut out = vec![f32::INFINITY; spec.len()];
            field.update(&spec, win, cap, &mut edt, &mut out, Seeds { flags: &flags, mask: 1 });
            for _ in 0..steps {
                match next() % 4 {
                    0 => {
                        let r = (next() as usize) % rows;
                        let c = (next() as usize) % cols;
                        flags[r * cols + c] ^= 1;
                    }
                    1 => {
                        let r0 = (next() as usize) % rows;
                        let r1 = (r0 + 1 + (next() as usize) % 4).min(rows);
                        for r in r0..r1 {
                            for c in 0..cols {
                                flags[r * cols + c] = (next() % 5 == 0) as u8;
                            }
                        }
                    }
                    2 => {
                        let grow = |x: u64| (x % 6) as usize;
                        win = Window {
                            r0: win.r0.saturating_sub(grow(next())).max(bound.r0),
                            c0: win.c0.saturating_sub(grow(next())).max(bound.c0),
                            r1: (win.r1 + grow(next())).min(bound.r1),
                            c1: (win.c1 + grow(next())).min(bound.c1),
                        };
                    }
                    _ => {}
                }
                field.update(&spec, win, cap, &mut edt, &mut out, Seeds { flags: &flags, mask: 1 });
                let want = full(&spec, win, cap, &flags);
                for r in win.r0..win.r1 {
                    for c in win.c0..win.c1 {
                        let i = r * cols + c;
                        prop_assert_eq!(out[i], want[i], "({}, {})", r, c);
                    }
                }
            }
        }
    }

    /// A 40 x 40 grid with a field and scratch for cap 4, and an output buffer.
    fn grid40() -> (GridSpec, ClearanceField, EdtScratch, Vec<f32>) {
        let spec = GridSpec {
            rows: 40,
            cols: 40,
            resolution: 0.05,
            origin: [0.0, 0.0],
        };
        let field = ClearanceField::new(&spec, 4);
        let edt = EdtScratch::new(&spec, 4);
        (spec, field, edt, vec![f32::INFINITY; spec.len()])
    }

    #[test]
    fn unchanged_obstacles_recompute_nothing_and_a_new_window_everything() {
        let (spec, mut field, mut edt, mut out) = grid40();
        let win = spec.full_window();
        let mut flags = vec![0u8; spec.len()];
        flags[20 * 40 + 20] = 1;
        // Rows the update recomputed.
        let mut update = |flags: &[u8], win: Window| {
            let seeds = Seeds { flags, mask: 1 };
            field.update(&spec, win, 4, &mut edt, &mut out, seeds);
            field.last_rows
        };
        assert_eq!(update(&flags, win), 40);
        assert_eq!(update(&flags, win), 0);
        flags[10 * 40 + 5] = 1;
        assert_eq!(update(&flags, win), 11, "rows 5..=15");
        assert_eq!(update(&flags, Window { r1: 39, ..win }), 39);
    }

    /// A window grown by two columns on the left recomputes the new columns and the 5 + 5 next to
    /// them (cap 4: reach 5), no row band; grown by a row at the top, that row and the 5 below.
    #[test]
    fn a_grown_window_recomputes_only_bands_along_the_new_cells() {
        let (spec, mut field, mut edt, mut out) = grid40();
        let win = Window {
            r0: 10,
            c0: 10,
            r1: 30,
            c1: 30,
        };
        let flags: Vec<u8> = (0..spec.len()).map(|i| (i % 7 == 0) as u8).collect();
        let seeds = Seeds {
            flags: &flags,
            mask: 1,
        };
        field.update(&spec, win, 4, &mut edt, &mut out, seeds);
        let wider = Window { c0: 8, ..win };
        field.update(&spec, wider, 4, &mut edt, &mut out, seeds);
        assert_eq!((field.last_rows, field.last_cols), (0, 2 + 5));
        let taller = Window { r0: 9, ..wider };
        field.update(&spec, taller, 4, &mut edt, &mut out, seeds);
        assert_eq!((field.last_rows, field.last_cols), (1 + 5, 0));
        let want = full(&spec, taller, 4, &flags);
        for r in taller.r0..taller.r1 {
            for c in taller.c0..taller.c1 {
                assert_eq!(out[r * 40 + c], want[r * 40 + c], "({r}, {c})");
            }
        }
    }
}
