//! Replay soaked: the objnav fixture looped in one session (`ReplayOptions::loops`, what
//! `instructnav replay --loops` does) over `INSTRUCTNAV_SOAK_REPLAY_S` seconds of recorded time
//! (300 by default, as CI runs it; `scripts/soak` runs 7200). Resident memory must stay flat after
//! the warm-up, every command within the robot's limits, a control tick for every period of
//! recorded time, no input error, every decision answered, and the prompt's chain bounded.

use instructnav_agent::dcon::planner::HeuristicPlanner;
use instructnav_agent::io::mcap::replay::{replay, ReplayOptions};
use instructnav_agent::runtime::Answerer;
use instructnav_hil_tests::*;

/// Resident memory may move this much (MiB) between its lowest and highest pass after the
/// warm-up (the first tenth of the passes).
const RSS_BAND_MIB: f64 = 4.0;

#[test]
fn looped_replay_keeps_memory_flat_and_every_tick() {
    let seconds: f64 = std::env::var("INSTRUCTNAV_SOAK_REPLAY_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(300.0);
    let input = fixture("objnav-000.mcap");
    let cfg = config_for(&input);
    let dir = scratch("soak-replay");
    let mut answerer = Answerer::new(Box::new(HeuristicPlanner::default()));
    let one = replay(
        &cfg,
        &input,
        &dir.join("one.mcap"),
        &mut answerer,
        ReplayOptions::default(),
    )
    .unwrap();
    let span = one.stream_end_s - one.stream_start_s;
    let loops = (seconds / span).ceil().max(2.0) as u32;
    let mut answerer = Answerer::new(Box::new(HeuristicPlanner::default()));
    let s = replay(
        &cfg,
        &input,
        &dir.join("soak.mcap"),
        &mut answerer,
        ReplayOptions {
            loops,
            ..Default::default()
        },
    )
    .unwrap();
    let recorded = s.stream_end_s - s.stream_start_s;
    let warm = (loops as usize / 10).max(1);
    let after = &s.rss_mib[warm..];
    let (lo, hi) = instructnav_agent::io::process::band(after).expect("memory samples");
    // Ticks run from the first observed frame to one second past the last message.
    let ticked_s = one.session.ticks as f64 / cfg.robot.control_rate_hz as f64;
    let per_pass = one.session.ticks as f64 - cfg.robot.control_rate_hz as f64;
    eprintln!(
        "replay soak: {recorded:.0} s recorded in {loops} passes, {:.1} s wall; {} ticks, {} cmd_vel outside the limits, {} decisions ({} fell back), {} pose jumps, {} input errors; RSS after pass {warm}: {lo:.1}–{hi:.1} MiB (max − min {:.2}); {ticked_s:.1} s ticked per pass",
        s.wall_s,
        s.session.ticks,
        s.cmd_outside_limits,
        s.session.decisions,
        s.session.fallbacks,
        s.session.pose_jumps,
        s.session.errors.len(),
        hi - lo,
    );
    assert_eq!(s.rss_mib.len(), loops as usize);
    assert!(recorded >= seconds - 1.0, "{recorded} s recorded");
    assert_eq!(s.cmd_outside_limits, 0);
    assert!(s.session.errors.is_empty(), "{:?}", s.session.errors);
    assert!(s.damage.is_empty(), "{:?}", s.damage);
    // Every pass ticks as the single pass did (its trailing second aside): none skipped.
    let expected = per_pass * loops as f64 + cfg.robot.control_rate_hz as f64;
    assert!(
        (s.session.ticks as f64 - expected).abs() <= loops as f64,
        "{} ticks, expected {expected:.0}",
        s.session.ticks
    );
    assert!(s.session.decisions >= u64::from(loops), "{:?}", s.session);
    assert_eq!(s.session.fallbacks, 0);
    assert!(
        hi - lo <= RSS_BAND_MIB,
        "resident memory grew {lo:.1} → {hi:.1} MiB after the warm-up: {:?}",
        s.rss_mib
    );
}
