//! Semantic value map `m_s` (paper Eq. 1-2).
//!
//! `d(p)` = Euclidean distance from navigable cell `p` to the nearest cell of the landmark, and
//! `C(p) = 1 - (d(p) - min d) / (max d - min d)`, min and max over navigable cells. No landmark cell
//! (absent or unobserved landmark) gives 0 everywhere; `max d = min d` gives 1 on every navigable cell.
//! With a `cutoff` (the reference-code profile) the denominator gets the authors' `+1e-6` and cells
//! farther than `cutoff` metres are set to 0.

use super::cells::LANDMARK;
use super::edt::{squared_edt, EdtScratch, Seeds};
use super::{fill_window, map_navigable, metres};
use crate::map::{GridSpec, Window};

/// `landmark`: whether a landmark was asked for and aligned (its cells carry [`LANDMARK`] in `flags`).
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
) {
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
        fill_window(out, spec, win, 0.0);
        return;
    };
    let span = hi - lo;
    match cutoff {
        Some(cut) => map_navigable(spec, win, dist, nav, out, |d| {
            let v = 1.0 - (d - lo) / (span + 1e-6);
            if d > cut {
                0.0
            } else {
                v
            }
        }),
        None if span == 0.0 => map_navigable(spec, win, dist, nav, out, |_| 1.0),
        None => map_navigable(spec, win, dist, nav, out, |d| 1.0 - (d - lo) / span),
    }
}
