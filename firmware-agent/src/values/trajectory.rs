//! Trajectory value map `m_t` (paper Eq. 3-4): prefer places not visited yet.
//!
//! `d(p)` = Euclidean distance from navigable cell `p` to the nearest visited cell and
//! `C(p) = (d(p) - min d) / (max d - min d)` over navigable cells. No visited cell, or
//! `max d = min d`, gives 0. The reference-code profile adds the authors' `+1e-6` to the denominator.

use super::edt::{squared_edt, EdtScratch};
use super::{for_window, navigable_range};
use crate::map::{GridSpec, Window, WorldMap};

#[allow(clippy::too_many_arguments)]
pub fn compute(
    map: &WorldMap,
    spec: &GridSpec,
    win: Window,
    reference: bool,
    nav: &[bool],
    edt: &mut EdtScratch,
    dist: &mut [f32],
    out: &mut [f32],
) {
    let found = squared_edt(spec, win, edt, dist, |i| map.is_visited(i));
    let range = if found {
        for_window(win, spec, |i| dist[i] = dist[i].sqrt() * spec.resolution);
        navigable_range(dist, nav, spec, win)
    } else {
        None
    };
    let (lo, span) = match range {
        Some((lo, hi)) if reference => (lo, hi - lo + 1e-6),
        Some((lo, hi)) if hi > lo => (lo, hi - lo),
        _ => {
            for_window(win, spec, |i| out[i] = 0.0);
            return;
        }
    };
    for_window(win, spec, |i| {
        out[i] = if nav[i] { (dist[i] - lo) / span } else { 0.0 };
    });
}
