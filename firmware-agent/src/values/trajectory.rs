//! Trajectory value map `m_t` (paper Eq. 3-4): prefer places not visited yet.
//!
//! `d(p)` = Euclidean distance from navigable cell `p` to the nearest visited cell and
//! `C(p) = (d(p) - min d) / (max d - min d)` over navigable cells. No visited cell, or
//! `max d = min d`, gives 0. The reference-code profile adds the authors' `+1e-6` to the denominator.

use super::cells::VISITED;
use super::edt::{squared_edt, EdtScratch, Seeds};
use super::{fill_window, map_navigable, metres};
use crate::map::{GridSpec, Window};

#[allow(clippy::too_many_arguments)]
pub fn compute(
    spec: &GridSpec,
    win: Window,
    reference: bool,
    flags: &[u8],
    nav: &[bool],
    edt: &mut EdtScratch,
    dist: &mut [f32],
    out: &mut [f32],
) {
    let seeds = Seeds {
        flags,
        mask: VISITED,
    };
    let range = squared_edt(spec, win, edt, dist, seeds, nav).and_then(|r| metres(r, spec));
    let (lo, span) = match range {
        Some((lo, hi)) if reference => (lo, hi - lo + 1e-6),
        Some((lo, hi)) if hi > lo => (lo, hi - lo),
        _ => {
            fill_window(out, spec, win, 0.0);
            return;
        }
    };
    map_navigable(spec, win, dist, nav, out, |d| (d - lo) / span);
}
