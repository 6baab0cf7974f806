//! The agent node soaked over DDS: a recorded fixture played into it at 1x again and again
//! (stamps moved onto the system clock each pass; the robot jumps back to its start at each), whole
//! passes until `INSTRUCTNAV_SOAK_NODE_S` seconds have gone by (30 by default, as CI runs it; `scripts/soak` runs 600).
//! Resident memory must stay flat after the warm-up, every command within the robot's limits,
//! no gap between commands past [`MAX_CMD_GAP_PERIODS`] control periods, the tick schedule slipping
//! at most once per [`TICKS_PER_SLIP`] ticks, every decision answered or fallen back.
//!
//! Inside a loopback-only network namespace (`scripts/dds-tests`), like `ros2_loopback.rs`.
#![cfg(feature = "ros2")]

use instructnav_agent::dcon::planner::HeuristicPlanner;
use instructnav_agent::io::process::rss_mib;
use instructnav_agent::io::ros2::{context, node, now_s, NodeOptions2};
use instructnav_agent::runtime::Answerer;
use instructnav_hil_tests::dds::*;
use instructnav_hil_tests::*;
use std::sync::atomic::Ordering;

/// Resident memory may move this much (MiB) between its lowest and highest sample after the
/// warm-up (the first fifth of the run): allocator noise and the node's fixed rings, not growth.
const RSS_BAND_MIB: f64 = 8.0;

/// The robot-facing contract: the base never goes this many control periods without a command.
/// A late tick still publishes (then the schedule restarts from it), so the gap bounds what the
/// robot sees; 2.5 periods leaves room for one scheduler stall on a loaded 2-core CI machine.
const MAX_CMD_GAP_PERIODS: f64 = 2.5;

/// The schedule may slip (a tick a whole period late, counted as missed) this rarely: lateness
/// accumulates over a few slow wake-ups when the machine is shared, which is not a loop defect
/// while the gap above holds; a loop that misses ticks regularly fails.
const TICKS_PER_SLIP: u64 = 400;

#[test]
#[ignore = "DDS: run inside a loopback-only network namespace via scripts/dds-tests"]
fn the_node_soaks_with_flat_memory_and_every_tick() {
    require_loopback_namespace();
    let seconds: f64 = std::env::var("INSTRUCTNAV_SOAK_NODE_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(30.0);
    let input = fixture("objnav-000.mcap");
    let cfg = fixture_node_config(&input, 55, 2.0);
    let (agent, stop) = spawn_node(
        &cfg,
        Box::new(|| Ok(Answerer::new(Box::new(HeuristicPlanner::default())))),
        |s| NodeOptions2::new(None, s),
    );
    let ctx = context(&cfg).unwrap();
    let mut n = node(&ctx, "/", "soak_robot").unwrap();
    let player = Player::new(&mut n, &cfg).unwrap();
    let mut listener = Listener::new(&mut n, &cfg).unwrap();
    let (v_max, w_max) = (cfg.robot.max_linear_mps, cfg.robot.max_angular_rps);
    let t0 = now_s();
    let (mut cmds, mut outside, mut decisions, mut passes) = (0u64, 0u64, 0usize, 0u32);
    let mut rss: Vec<(f64, f64)> = Vec::new();
    let mut next_sample = t0;
    while now_s() - t0 < seconds {
        passes += 1;
        player.play(&input, f64::INFINITY, now_s() + 0.05, || {
            listener.drain();
            // Counted, not kept: the test's own memory must not grow either.
            for (_, c) in listener.cmds.drain(..) {
                cmds += 1;
                let (v, w) = (c.linear.x as f32, c.angular.z as f32);
                outside += (v.abs() > v_max * 1.0001 || w.abs() > w_max * 1.0001) as u64;
            }
            decisions += listener.decisions.drain(..).count();
            let now = now_s();
            if now >= next_sample {
                rss.extend(rss_mib().map(|m| (now - t0, m)));
                next_sample = now + 1.0;
            }
        });
    }
    stop.store(true, Ordering::SeqCst);
    let (report, timings) = agent.join().unwrap().unwrap();
    let after: Vec<f64> = rss
        .iter()
        .filter(|(t, _)| *t >= seconds * 0.2)
        .map(|(_, m)| *m)
        .collect();
    let (lo, hi) = instructnav_agent::io::process::band(&after).expect("memory samples");
    eprintln!(
        "node soak: {:.0} s, {passes} passes, {cmds} cmd_vel heard ({outside} outside the limits), {} ticks ({} missed), {decisions} decisions heard ({} made, {} fell back), longest cmd gap {:.0} ms, RSS after warm-up {lo:.1}–{hi:.1} MiB (max − min {:.2}), {} input errors",
        now_s() - t0,
        report.ticks,
        timings.missed_ticks,
        report.decisions,
        report.fallbacks,
        timings.cmd_gap_ms.summary().max,
        hi - lo,
        report.errors.len(),
    );
    assert_eq!(outside, 0, "commands outside the limits");
    let period_ms = 1e3 / cfg.robot.control_rate_hz as f64;
    assert!(
        timings.cmd_gap_ms.summary().max <= MAX_CMD_GAP_PERIODS * period_ms,
        "a {:.0} ms gap between commands (period {period_ms:.0} ms): {timings:?}",
        timings.cmd_gap_ms.summary().max
    );
    assert!(
        timings.missed_ticks <= 1 + report.ticks / TICKS_PER_SLIP,
        "{} of {} control ticks missed: {timings:?}",
        timings.missed_ticks,
        report.ticks
    );
    assert!(
        cmds as f64 >= seconds * 15.0,
        "{cmds} cmd_vel in {seconds} s"
    );
    assert!(report.decisions >= 1, "{report:?}");
    assert!(report.errors.is_empty(), "{:?}", report.errors);
    assert!(after.len() >= 3, "too few memory samples: {rss:?}");
    assert!(
        hi - lo <= RSS_BAND_MIB,
        "resident memory grew {lo:.1} → {hi:.1} MiB after the warm-up: {rss:?}"
    );
}
