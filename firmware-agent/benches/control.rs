//! Control benchmark: QP solve time per tick for N = 5, 10, 20, and how the QP differs from the
//! clamp (Nav2-style) smoother on ramps and reversals.
//!
//! `cargo bench -p instructnav-agent --bench control`

use instructnav_agent::control::clamp::clamp_step;
use instructnav_agent::control::qp::{QpParams, QpSmoother, SmoothStatus};
use instructnav_agent::control::{Limits, Twist};

/// The shipped TurtleBot 4 limits (0.31 m/s, 1.9 rad/s, 0.9 m/s², 3.2 rad/s², 20 Hz).
fn limits() -> Limits {
    Limits::from_robot(&instructnav_agent::config::AgentConfig::embedded().robot)
}

fn params(n: usize) -> QpParams {
    QpParams {
        horizon: n,
        w_track_v: 1.0,
        w_track_w: 0.3,
        w_smooth_v: 2.0,
        w_smooth_w: 0.5,
        deadband_v: 0.005,
        deadband_w: 0.01,
    }
}

/// The reference at tick k of a profile: ramps up and down, reversals, and a turn pattern.
fn profile(kind: &str, k: usize) -> Twist {
    match kind {
        "ramp" => {
            let phase = (k % 120) as f32 / 120.0;
            let v = if phase < 0.5 {
                0.31 * phase * 2.0
            } else {
                0.31 * (1.0 - phase) * 2.0
            };
            Twist { v, w: 0.5 * v }
        }
        _ => {
            let s = if (k / 40).is_multiple_of(2) {
                1.0
            } else {
                -1.0
            };
            Twist {
                v: 0.3 * s,
                w: -1.5 * s,
            }
        }
    }
}

fn main() {
    let l = limits();
    for n in [5usize, 10, 20] {
        let mut qp = QpSmoother::new(params(n), l).unwrap();
        let mut prev = Twist::ZERO;
        let mut us = Vec::new();
        let mut refs = vec![Twist::ZERO; n];
        let mut failed = 0;
        for k in 0..6000 {
            let kind = if (k / 600) % 2 == 0 {
                "ramp"
            } else {
                "reversal"
            };
            for (j, r) in refs.iter_mut().enumerate() {
                *r = profile(kind, k + j);
            }
            let (t, s, solve) = qp.step(&refs, prev);
            if s == SmoothStatus::Fallback {
                failed += 1;
            }
            prev = t;
            if k >= 100 {
                us.push(solve);
            }
        }
        us.sort_by(f32::total_cmp);
        let q = |p: f32| us[((us.len() - 1) as f32 * p).round() as usize];
        println!(
            "QP N={n:<3} solve per tick: p50 {:>6.1} us  p99 {:>6.1} us  max {:>7.1} us  ({} ticks, {} fallbacks)",
            q(0.5),
            q(0.99),
            us[us.len() - 1],
            us.len(),
            failed
        );
    }
    // QP (N = 10) vs clamp on the same references, both fed their own last command.
    for kind in ["ramp", "reversal"] {
        let mut qp = QpSmoother::new(params(10), l).unwrap();
        let (mut pq, mut pc) = (Twist::ZERO, Twist::ZERO);
        let (mut differ, mut max_dv, mut sum_jerk_q, mut sum_jerk_c, mut err_q, mut err_c) =
            (0, 0.0f32, 0.0f32, 0.0f32, 0.0f32, 0.0f32);
        let (mut last_dq, mut last_dc) = (0.0f32, 0.0f32);
        let ticks = 2400;
        let mut refs = [Twist::ZERO; 10];
        for k in 0..ticks {
            for (j, r) in refs.iter_mut().enumerate() {
                *r = profile(kind, k + j);
            }
            let (q, _, _) = qp.step(&refs, pq);
            let c = clamp_step(refs[0], pc, &l);
            let d = (q.v - c.v).abs();
            if d > 1e-3 {
                differ += 1;
            }
            max_dv = max_dv.max(d);
            let (dq, dc) = (q.v - pq.v, c.v - pc.v);
            sum_jerk_q += (dq - last_dq).abs();
            sum_jerk_c += (dc - last_dc).abs();
            err_q += (q.v - refs[0].v).abs();
            err_c += (c.v - refs[0].v).abs();
            (last_dq, last_dc) = (dq, dc);
            (pq, pc) = (q, c);
        }
        println!(
            "{kind:<9} QP vs clamp: v differs by > 1e-3 m/s on {:>5.1} % of ticks, by {:.3} m/s at most; mean |v - v_ref| QP {:.4} clamp {:.4} m/s; mean |Δ²v| QP {:.5} clamp {:.5} m/s",
            100.0 * differ as f32 / ticks as f32,
            max_dv,
            err_q / ticks as f32,
            err_c / ticks as f32,
            sum_jerk_q / ticks as f32,
            sum_jerk_c / ticks as f32
        );
    }
}
