//! Semantic value map `m_s` (paper Eq. 1-2).
//!
//! `d(p)` = Euclidean distance from navigable cell `p` to the nearest cell of the landmark, and
//! `C(p) = 1 - (d(p) - min d) / (max d - min d)`, min and max over navigable cells. No landmark cell
//! (absent or unobserved landmark) gives 0 everywhere; `max d = min d` gives 1 on every navigable cell.
//! With a `cutoff` (the reference-code profile) the denominator gets the authors' `+1e-6` and cells
//! farther than `cutoff` metres are set to 0.

use super::cells::LANDMARK;
use super::edt::{squared_edt, EdtScratch, Seeds};
use super::{map_navigable, metres, Written};
use crate::map::{GridSpec, Window};

/// How a distance to the landmark became a value in the last [`compute`]:
/// `C = 1 - (d - lo) / denom` (`denom` 0: every navigable cell is 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SemanticScale {
    pub lo: f32,
    pub denom: f32,
}

impl SemanticScale {
    /// The least value a navigable cell within `radius` metres of the landmark has: cells with at
    /// least this value are those within `radius` (`C` falls with `d`; with a cut-off, cells
    /// beyond it are 0, below this whenever `radius` is within the cut-off). Infinite when no cell
    /// can be that near.
    pub fn value_within(&self, radius: f32) -> f32 {
        if radius < self.lo {
            f32::INFINITY
        } else if self.denom == 0.0 {
            1.0
        } else {
            1.0 - (radius - self.lo) / self.denom
        }
    }
}

/// `landmark`: whether a landmark was asked for and aligned (its cells carry [`LANDMARK`] in
/// `flags`). Returns the scale used, `None` when the map is all zero. `written`: see [`Written`].
#[allow(clippy::too_many_arguments)]
pub fn compute(
    spec: &GridSpec,
    win: Window,
    landmark: bool,
    cutoff: Option<f32>,
    flags: &[u8],
    nav: &[bool],
    edt: &mut EdtScratch,
    dist: &mut [f32],
    out: &mut [f32],
    written: &mut Written,
) -> Option<SemanticScale> {
    let seeds = Seeds {
        flags,
        mask: LANDMARK,
    };
    let range = if landmark {
        squared_edt(spec, win, edt, dist, seeds, nav).and_then(|r| metres(r, spec))
    } else {
        None
    };
    let Some((lo, hi)) = range else {
        written.zero(out, spec);
        return None;
    };
    // Every cell of the window is written below, and the window holds what was written before.
    written.0 = win;
    let span = hi - lo;
    let denom = match cutoff {
        Some(cut) => {
            let denom = span + 1e-6;
            map_navigable(spec, win, dist, nav, out, |d| {
                let v = 1.0 - (d - lo) / denom;
                if d > cut {
                    0.0
                } else {
                    v
                }
            });
            denom
        }
        None if span == 0.0 => {
            map_navigable(spec, win, dist, nav, out, |_| 1.0);
            0.0
        }
        None => {
            map_navigable(spec, win, dist, nav, out, |d| 1.0 - (d - lo) / span);
            span
        }
    };
    Some(SemanticScale { lo, denom })
}
