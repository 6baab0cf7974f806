//! Semantic value map `m_s` (paper Eq. 1-2).
//!
//! `d(p)` = Euclidean distance from navigable cell `p` to the nearest cell of the landmark, and
//! `C(p) = 1 - (d(p) - min d) / (max d - min d)`, min and max over navigable cells. No landmark cell
//! (absent or unobserved landmark) gives 0 everywhere; `max d = min d` gives 1 on every navigable cell.
//! With a `cutoff` (the reference-code profile) the denominator gets the authors' `+1e-6` and cells
//! farther than `cutoff` metres are set to 0.

use super::edt::{squared_edt, EdtScratch};
use super::{for_window, navigable_range};
use crate::map::{GridSpec, LabelId, Window, WorldMap};

#[allow(clippy::too_many_arguments)]
pub fn compute(
    map: &WorldMap,
    spec: &GridSpec,
    win: Window,
    landmark: Option<LabelId>,
    cutoff: Option<f32>,
    nav: &[bool],
    edt: &mut EdtScratch,
    dist: &mut [f32],
    out: &mut [f32],
) {
    let found = match landmark {
        Some(l) => squared_edt(spec, win, edt, dist, |i| map.object_label(i) == Some(l)),
        None => false,
    };
    let range = if found {
        for_window(win, spec, |i| dist[i] = dist[i].sqrt() * spec.resolution);
        navigable_range(dist, nav, spec, win)
    } else {
        None
    };
    let Some((lo, hi)) = range else {
        for_window(win, spec, |i| out[i] = 0.0);
        return;
    };
    let span = hi - lo;
    for_window(win, spec, |i| {
        out[i] = if !nav[i] {
            0.0
        } else if let Some(cut) = cutoff {
            if dist[i] > cut {
                0.0
            } else {
                1.0 - (dist[i] - lo) / (span + 1e-6)
            }
        } else if span == 0.0 {
            1.0
        } else {
            1.0 - (dist[i] - lo) / span
        };
    });
}
