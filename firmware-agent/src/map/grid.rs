//! Grid geometry: cell indexing and the world <-> cell mapping.
//!
//! Row 0 is the **top** row (largest y), as in an image and in the scenario files; column 0 is the
//! smallest x. `origin` is the world position of the bottom-left corner of the grid. Cell `(r, c)`
//! has its centre at `x = ox + (c + 0.5)·res`, `y = oy + (rows - 1 - r + 0.5)·res`.

/// A cell as (row, col).
pub type Cell = (usize, usize);

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSpec {
    pub rows: usize,
    pub cols: usize,
    /// Cell edge in metres.
    pub resolution: f32,
    /// World (x, y) of the bottom-left corner.
    pub origin: [f32; 2],
}

impl GridSpec {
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
    pub fn cell_of_index(&self, i: usize) -> Cell {
        (i / self.cols, i % self.cols)
    }

    /// The cell containing world point (x, y), or `None` outside the grid (or for non-finite input).
    #[inline]
    pub fn cell_of(&self, x: f32, y: f32) -> Option<Cell> {
        let fc = (x - self.origin[0]) / self.resolution;
        let fr = (y - self.origin[1]) / self.resolution;
        if !(fc >= 0.0 && fr >= 0.0) || fc >= self.cols as f32 || fr >= self.rows as f32 {
            return None;
        }
        let c = fc as usize;
        let rb = fr as usize;
        Some((self.rows - 1 - rb, c))
    }

    /// World (x, y) of a cell centre.
    #[inline]
    pub fn center(&self, r: usize, c: usize) -> [f32; 2] {
        [
            self.origin[0] + (c as f32 + 0.5) * self.resolution,
            self.origin[1] + ((self.rows - 1 - r) as f32 + 0.5) * self.resolution,
        ]
    }

    pub fn full_window(&self) -> Window {
        Window {
            r0: 0,
            c0: 0,
            r1: self.rows,
            c1: self.cols,
        }
    }
}

/// The 8-neighbourhood as (row, column) steps: the four orthogonal ones first, then the diagonals.
pub const NEIGHBOURS_8: [(isize, isize); 8] = [
    (-1, 0),
    (1, 0),
    (0, -1),
    (0, 1),
    (-1, -1),
    (-1, 1),
    (1, -1),
    (1, 1),
];

/// A half-open rectangle of cells `[r0, r1) x [c0, c1)`; the default is empty.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Window {
    pub r0: usize,
    pub c0: usize,
    pub r1: usize,
    pub c1: usize,
}

impl Window {
    pub fn rows(&self) -> usize {
        self.r1.saturating_sub(self.r0)
    }
    pub fn cols(&self) -> usize {
        self.c1.saturating_sub(self.c0)
    }
    pub fn is_empty(&self) -> bool {
        self.rows() == 0 || self.cols() == 0
    }
    pub fn contains(&self, (r, c): Cell) -> bool {
        r >= self.r0 && r < self.r1 && c >= self.c0 && c < self.c1
    }
    /// Whether every cell of `inner` is in `self` (an empty `inner` always is).
    pub fn holds(&self, inner: &Window) -> bool {
        inner.is_empty()
            || (self.r0 <= inner.r0
                && self.c0 <= inner.c0
                && self.r1 >= inner.r1
                && self.c1 >= inner.c1)
    }
    /// The smallest window holding both.
    pub fn union(&self, o: &Window) -> Window {
        if self.is_empty() {
            return *o;
        }
        if o.is_empty() {
            return *self;
        }
        Window {
            r0: self.r0.min(o.r0),
            c0: self.c0.min(o.c0),
            r1: self.r1.max(o.r1),
            c1: self.c1.max(o.c1),
        }
    }
    /// `self` grown by `k` cells on every side, within `bounds` (an empty window stays empty).
    pub fn grown(&self, k: usize, bounds: &Window) -> Window {
        if self.is_empty() {
            return *self;
        }
        Window {
            r0: self.r0.saturating_sub(k).max(bounds.r0),
            c0: self.c0.saturating_sub(k).max(bounds.c0),
            r1: (self.r1 + k).min(bounds.r1),
            c1: (self.c1 + k).min(bounds.c1),
        }
    }
    pub fn around(cell: Cell) -> Window {
        Window {
            r0: cell.0,
            c0: cell.1,
            r1: cell.0 + 1,
            c1: cell.1 + 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_cell_round_trip() {
        let g = GridSpec {
            rows: 4,
            cols: 5,
            resolution: 0.5,
            origin: [-1.0, 2.0],
        };
        // bottom-left cell is the last row
        assert_eq!(g.cell_of(-0.99, 2.01), Some((3, 0)));
        assert_eq!(g.cell_of(1.49, 3.99), Some((0, 4)));
        assert_eq!(g.cell_of(1.5, 3.0), None);
        assert_eq!(g.cell_of(f32::NAN, 3.0), None);
        for r in 0..4 {
            for c in 0..5 {
                let [x, y] = g.center(r, c);
                assert_eq!(g.cell_of(x, y), Some((r, c)));
            }
        }
    }
}
