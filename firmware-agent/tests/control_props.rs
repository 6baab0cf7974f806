//! Property tests of the smoothers: over 10^5 random reference sequences (NaN, infinities, huge
//! values and sign flips included) every command is finite, within the velocity limits, and within
//! the acceleration limits of the previous one (tolerance 1e-6).

use instructnav_agent::control::clamp::clamp_step;
use instructnav_agent::control::qp::{QpParams, QpSmoother, SmoothStatus};
use instructnav_agent::control::{Limits, Twist};
use proptest::prelude::*;

const TOL: f32 = 1e-6;

/// The shipped TurtleBot 4 limits (0.31 m/s, 1.9 rad/s, 0.9 m/s², 3.2 rad/s², 20 Hz).
fn limits() -> Limits {
    Limits::from_robot(&instructnav_agent::config::AgentConfig::embedded().robot)
}

fn value() -> impl Strategy<Value = f32> {
    prop_oneof![
        6 => -0.5f32..0.5,
        3 => -3.0f32..3.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => prop_oneof![Just(1e30f32), Just(-1e30f32), Just(f32::MAX), Just(-0.0f32)],
    ]
}

/// A chain of ticks, each with its own horizon of references; sign flips come from the ranges.
fn chain() -> impl Strategy<Value = Vec<Vec<(f32, f32)>>> {
    proptest::collection::vec(proptest::collection::vec((value(), value()), 1..12), 200)
}

fn assert_step(prev: Twist, t: Twist, l: &Limits) -> Result<(), TestCaseError> {
    prop_assert!(t.v.is_finite() && t.w.is_finite(), "{t:?}");
    prop_assert!(
        t.v.abs() <= l.v_max + TOL && t.w.abs() <= l.w_max + TOL,
        "{t:?}"
    );
    prop_assert!((t.v - prev.v).abs() <= l.dv() + TOL, "dv {prev:?} -> {t:?}");
    prop_assert!((t.w - prev.w).abs() <= l.dw() + TOL, "dw {prev:?} -> {t:?}");
    Ok(())
}

proptest! {
    // 500 chains x 200 ticks = 10^5 reference sequences for each smoother.
    #![proptest_config(ProptestConfig { cases: 500, ..ProptestConfig::default() })]
    #[test]
    fn smoothers_stay_within_limits(ticks in chain()) {
        let l = limits();
        let mut qp = QpSmoother::new(
            QpParams { horizon: 10, w_track_v: 1.0, w_track_w: 0.3, w_smooth_v: 2.0, w_smooth_w: 0.5, deadband_v: 0.005, deadband_w: 0.01 },
            l,
        ).unwrap();
        let mut prev_q = Twist::ZERO;
        let mut prev_c = Twist::ZERO;
        let mut refs = Vec::with_capacity(12);
        for tick in &ticks {
            refs.clear();
            refs.extend(tick.iter().map(|&(v, w)| Twist { v, w }));
            let (t, status, _) = qp.step(&refs, prev_q);
            prop_assert!(status != SmoothStatus::Fallback, "solver failed on {refs:?}");
            assert_step(prev_q, t, &l)?;
            prev_q = t;
            let c = clamp_step(refs[0], prev_c, &l);
            assert_step(prev_c, c, &l)?;
            prev_c = c;
        }
    }
}
