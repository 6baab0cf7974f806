//! The Nav2-velocity-smoother-equivalent mode: each axis clamped to the acceleration limit around the
//! last command, then to the velocity limit. No look-ahead; kept to compare against the QP.

use super::{Limits, Twist};

/// `v = clamp(clamp(v_ref, v_prev ± a·dt), ±v_max)`, the same for ω.
pub fn clamp_step(reference: Twist, prev: Twist, l: &Limits) -> Twist {
    let r = l.sanitize(reference);
    let p = l.sanitize(prev);
    l.sanitize(Twist {
        v: r.v.clamp(p.v - l.dv(), p.v + l.dv()),
        w: r.w.clamp(p.w - l.dw(), p.w + l.dw()),
    })
}
