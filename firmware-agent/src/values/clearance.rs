//! The obstacle-clearance field (distance to the nearest obstacle cell, exact up to a cap), kept
//! across decisions.
//!
//! The bounded transform is local: the value at a cell depends only on the obstacle cells within
//! `cap` of it. So when the window is the same as last time, only rows within `cap + 1` of a row
//! whose obstacles changed can change, and those rows are exact when the transform runs over a band
//! that reaches `cap + 1` rows further still. The obstacle cells of every window row are kept as
//! bits; a decision compares them, recomputes the band spanning the changed rows (or nothing), and
//! puts back the band's outer rows, whose values the band alone cannot give. A new window, or a
//! field that was cleared, recomputes in full. The comparison reads the flags eight cells at a time
//! (the obstacle bit of eight flag bytes is one masked `u64`).

use super::edt::{bounded_distance, EdtScratch, Seeds};
use crate::map::{GridSpec, Window};

#[derive(Debug, Clone)]
pub struct ClearanceField {
    /// Per window row at the last update: its flag bytes masked to the obstacle bit, eight to a
    /// word, `words` words per grid row.
    bits: Vec<u64>,
    words: usize,
    /// The outer rows of a band, saved while the band is recomputed.
    saved: Vec<f32>,
    /// The window `bits` and the field describe; `None`: recompute in full.
    window: Option<Window>,
    /// Rows recomputed by the last update (for tests and benchmarks).
    pub last_rows: usize,
}

impl ClearanceField {
    /// `cap_cells`: the largest cap [`update`](Self::update) will be called with.
    pub fn new(spec: &GridSpec, cap_cells: usize) -> Self {
        let words = spec.cols.div_ceil(8);
        Self {
            bits: vec![0; spec.rows * words],
            words,
            saved: vec![0.0; 2 * (cap_cells + 1) * spec.cols],
            window: None,
            last_rows: 0,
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
    /// [`bounded_distance`] over `win`, recomputing only the rows that can have changed.
    pub fn update(
        &mut self,
        spec: &GridSpec,
        win: Window,
        cap: usize,
        edt: &mut EdtScratch,
        out: &mut [f32],
        seeds: Seeds,
    ) {
        let same_window = self.window == Some(win);
        let mut changed: Option<(usize, usize)> = None;
        for r in win.r0..win.r1 {
            let row = &seeds.flags[r * spec.cols + win.c0..r * spec.cols + win.c1];
            let bits = &mut self.bits[r * self.words..(r + 1) * self.words];
            let mask = u64::from_ne_bytes([seeds.mask; 8]);
            let mut differs = false;
            for (word, chunk) in bits.iter_mut().zip(row.chunks(8)) {
                let mut b = [0u8; 8];
                b[..chunk.len()].copy_from_slice(chunk);
                let w = u64::from_ne_bytes(b) & mask;
                differs |= *word != w;
                *word = w;
            }
            if differs {
                changed = Some(changed.map_or((r, r), |(lo, _)| (lo, r)));
            }
        }
        self.window = Some(win);
        if !same_window {
            self.last_rows = win.rows();
            bounded_distance(spec, win, cap, edt, out, seeds);
            return;
        }
        let Some((lo, hi)) = changed else {
            self.last_rows = 0;
            return;
        };
        // Rows that can change, and the band whose transform is exact on them.
        let reach = cap + 1;
        let keep = (
            lo.saturating_sub(reach).max(win.r0),
            (hi + reach + 1).min(win.r1),
        );
        let band = Window {
            r0: keep.0.saturating_sub(reach).max(win.r0),
            r1: (keep.1 + reach).min(win.r1),
            ..win
        };
        let cols = spec.cols;
        let (above, below) = (band.r0..keep.0, keep.1..band.r1);
        let mut k = 0;
        for r in above.clone().chain(below.clone()) {
            self.saved[k..k + win.cols()]
                .copy_from_slice(&out[r * cols + win.c0..r * cols + win.c1]);
            k += win.cols();
        }
        bounded_distance(spec, band, cap, edt, out, seeds);
        let mut k = 0;
        for r in above.chain(below) {
            out[r * cols + win.c0..r * cols + win.c1]
                .copy_from_slice(&self.saved[k..k + win.cols()]);
            k += win.cols();
        }
        self.last_rows = keep.1 - keep.0;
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
        /// Over a sequence of random obstacle edits (a band of rows, single cells, nothing), the
        /// kept field equals a full transform after every update, in the window.
        #[test]
        fn kept_field_equals_a_full_transform(
            rows in 20usize..70,
            cols in 20usize..150,
            cap in 1usize..6,
            seed in any::<u64>(),
            steps in 1usize..6,
        ) {
            let spec = GridSpec { rows, cols, resolution: 0.05, origin: [0.0, 0.0] };
            let win = Window { r0: 2, c0: 3, r1: rows - 1, c1: cols - 2 };
            let mut rng = seed;
            let mut next = move || {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                rng
            };
            let mut flags: Vec<u8> = (0..spec.len()).map(|_| (next() % 9 == 0) as u8).collect();
            let mut field = ClearanceField::new(&spec, cap);
            let mut edt = EdtScratch::new(&spec, cap);
            let mut out = vec![f32::INFINITY; spec.len()];
            field.update(&spec, win, cap, &mut edt, &mut out, Seeds { flags: &flags, mask: 1 });
            for _ in 0..steps {
                match next() % 3 {
                    0 => {
                        let r = win.r0 + (next() as usize) % win.rows();
                        let c = win.c0 + (next() as usize) % win.cols();
                        flags[r * cols + c] ^= 1;
                    }
                    1 => {
                        let r0 = win.r0 + (next() as usize) % win.rows();
                        let r1 = (r0 + 1 + (next() as usize) % 4).min(win.r1);
                        for r in r0..r1 {
                            for c in win.c0..win.c1 {
                                flags[r * cols + c] = (next() % 5 == 0) as u8;
                            }
                        }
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

    #[test]
    fn unchanged_obstacles_recompute_nothing_and_a_new_window_everything() {
        let spec = GridSpec {
            rows: 40,
            cols: 40,
            resolution: 0.05,
            origin: [0.0, 0.0],
        };
        let win = Window {
            r0: 0,
            c0: 0,
            r1: 40,
            c1: 40,
        };
        let mut flags = vec![0u8; spec.len()];
        flags[20 * 40 + 20] = 1;
        let mut field = ClearanceField::new(&spec, 4);
        let mut edt = EdtScratch::new(&spec, 4);
        let mut out = vec![f32::INFINITY; spec.len()];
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
}
