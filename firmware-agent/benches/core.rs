//! Core benchmark: `observe` on a 640x480 depth frame and one decision (all value maps + fusion +
//! A*) on the 800x800 x 0.05 m grid. One thread. Prints medians and p90 over many runs.
//!
//! `cargo bench -p instructnav-agent --bench core`

#[path = "../tests/support/mod.rs"]
mod support;

use instructnav_agent::config::AgentConfig;
use instructnav_agent::dcon::NavAction;
use instructnav_agent::geom::Pose2;
use instructnav_agent::map::CellClass;
use instructnav_agent::plan::AStar;
use instructnav_agent::values::{IntuitionCone, ValueQuery, Weights};
use instructnav_agent::{Agent, Decision};
use std::time::Instant;

fn stats(name: &str, mut us: Vec<f64>) {
    us.sort_by(f64::total_cmp);
    let q = |p: f64| us[((us.len() - 1) as f64 * p).round() as usize];
    println!(
        "{name:<48} n={:<4} median {:>9.3} ms   p90 {:>9.3} ms   max {:>9.3} ms",
        us.len(),
        q(0.5) / 1e3,
        q(0.9) / 1e3,
        us[us.len() - 1] / 1e3
    );
}

fn time<R>(f: impl FnOnce() -> R) -> (R, f64) {
    let t = Instant::now();
    let r = f();
    (r, t.elapsed().as_secs_f64() * 1e6)
}

fn main() {
    let cfg = AgentConfig::embedded();
    let mut agent = Agent::new(&cfg).unwrap();
    println!(
        "grid {}x{} at {} m, pixel stride {}",
        cfg.map.rows, cfg.map.cols, cfg.map.resolution_m, cfg.perception.pixel_stride
    );
    let poses: Vec<Pose2> = (0..24)
        .map(|k| Pose2 {
            x: 0.5 + 0.1 * (k % 6) as f32,
            y: -0.5 + 0.05 * k as f32,
            yaw: k as f32 * std::f32::consts::TAU / 12.0,
        })
        .collect();
    let frames: Vec<(Vec<f32>, Vec<u16>)> =
        poses.iter().map(|p| support::render(&cfg, *p)).collect();
    let frame = |k: usize| support::frame(&cfg, k as f64, poses[k], &frames[k].0, &frames[k].1);
    let mut obs = Vec::new();
    for round in 0..10 {
        for k in 0..poses.len() {
            let (_, t) = time(|| agent.observe(&frame(k)).unwrap());
            if round > 0 {
                obs.push(t);
            }
        }
    }
    stats("observe 640x480 depth + labels (stride 4)", obs);

    let decisions = [
        Decision {
            action: NavAction::Approach,
            landmark: Some("sofa"),
            intuition_yaw: Some(0.5),
        },
        Decision {
            action: NavAction::Explore,
            landmark: None,
            intuition_yaw: Some(-0.5),
        },
    ];
    let w = agent.map.bounds();
    let mut dec = Vec::new();
    for k in 0..60 {
        let (out, t) = time(|| agent.apply(&decisions[k % 2]));
        assert!(out.waypoint.is_some());
        dec.push(t);
    }
    stats(
        &format!("decision, explored window {}x{} cells", w.rows(), w.cols()),
        dec,
    );

    // Fully known areas: a 16 m x 16 m house (320 x 320 cells) and the whole 40 m x 40 m arena
    // (800 x 800), about 18 % obstacle cells in furniture blocks, a trajectory across. The second is the worst case.
    for (n, lawnmower) in [(320, false), (800, false), (800, true)] {
        fill_known(&mut agent, n);
        if lawnmower {
            // A whole-arena exploration leaves a long trajectory that crosses every column: rows
            // 1 m apart, joined at alternate ends (the slow case for the trajectory map).
            let spec = agent.map.spec;
            for (k, r) in (20..spec.rows - 20).step_by(20).enumerate() {
                let cols: Vec<usize> = (20..spec.cols - 20).collect();
                let order: Box<dyn Iterator<Item = &usize>> = if k % 2 == 0 {
                    Box::new(cols.iter())
                } else {
                    Box::new(cols.iter().rev())
                };
                for &c in order {
                    let [x, y] = spec.center(r, c);
                    agent.map.push_pose(x, y, 0.0);
                }
            }
            println!("with a lawnmower trajectory over the arena:");
        }
        let w = agent.map.bounds();
        let spec = agent.map.spec;
        // Baseline first (the clearance transform over the whole window at every decision, as
        // before it was kept), then the kept field; the same kind of changes between decisions.
        for (what, recompute) in [("clearance recomputed", true), ("clearance kept", false)] {
            let mut dec = Vec::new();
            let mut rows = 0;
            for k in 0..30 {
                // The robot moved since the last decision: a few newly visited cells each time,
                // and the frames since changed a few obstacle cells within 3 m ahead (60 rows).
                for j in 0..3 {
                    let [x, y] = spec.center(spec.rows / 2 + 10 + k, spec.cols / 2 + 3 * k + j);
                    agent.map.push_pose(x, y, 0.0);
                }
                // Cells of the furniture blocks there (a chair moved, a new view of a table), so
                // the edits do not wall the robot in.
                for j in 0..12 {
                    let Some((br, bc)) = block_origin(
                        (spec.rows / 2 - 50 + (k * 7 + j * 5) % 60) / 20,
                        (spec.cols / 2 + (k * 13 + j * 29) % 100) / 20,
                    ) else {
                        continue;
                    };
                    let cell = (br + (k + j) % 9, bc + (k * j) % 9);
                    let class = if (k + j + recompute as usize).is_multiple_of(2) {
                        CellClass::Obstacle
                    } else {
                        CellClass::Navigable
                    };
                    agent.map.set_class(cell, class);
                }
                dec.push(decide(&mut agent, &decisions[k % 2], recompute));
                rows += agent.planning.values.clearance_field.last_rows;
            }
            stats(
                &format!(
                    "decision, fully known {}x{} cells, {what} ({} rows per decision)",
                    w.rows(),
                    w.cols(),
                    rows / 30
                ),
                dec,
            );
        }
        split(&agent, &cfg, NavAction::Approach);
        split(&agent, &cfg, NavAction::Explore);
        if n == 320 {
            growing(&mut agent, &decisions);
        }
    }
}

/// One timed decision (µs); `recompute`: the clearance field is forgotten first (the baseline).
fn decide(agent: &mut Agent, d: &Decision, recompute: bool) -> f64 {
    if recompute {
        agent.planning.values.clearance_field.invalidate();
    }
    let (out, t) = time(|| agent.apply(d));
    assert!(out.waypoint.is_some());
    t
}

/// Exploration: every decision sees a new strip of the house (3 columns on the right, 3 rows on
/// top, [`furniture`]), so the window grows each time. Baseline: the clearance transform over the
/// whole window (as before growth was folded in), then bands along the new cells only. The
/// trajectory field is recomputed in both (a grown window changes its domain).
fn growing(agent: &mut Agent, decisions: &[Decision]) {
    for (what, recompute) in [("clearance recomputed", true), ("clearance kept", false)] {
        let mut dec = Vec::new();
        let (mut rows, mut cols) = (0, 0);
        for k in 0..16 {
            let w = agent.map.bounds();
            let new_cols = (w.r0..w.r1).flat_map(|r| (w.c1..w.c1 + 3).map(move |c| (r, c)));
            let new_rows = (w.r0 - 3..w.r0).flat_map(|r| (w.c0..w.c1 + 3).map(move |c| (r, c)));
            let cells: Vec<_> = new_cols.chain(new_rows).collect();
            for cell in cells {
                let class = if furniture(cell.0, cell.1) {
                    CellClass::Obstacle
                } else {
                    CellClass::Navigable
                };
                agent.map.set_class(cell, class);
            }
            dec.push(decide(agent, &decisions[k % 2], recompute));
            rows += agent.planning.values.clearance_field.last_rows;
            cols += agent.planning.values.clearance_field.last_cols;
        }
        let w = agent.map.bounds();
        stats(
            &format!(
                "decision, window growing to {}x{}, {what} ({} rows + {} cols per decision)",
                w.rows(),
                w.cols(),
                rows / 16,
                cols / 16
            ),
            dec,
        );
    }
}

/// The last decision's parts, timed alone: value maps + fusion + argmax (with each stage), then A*.
fn split(agent: &Agent, cfg: &AgentConfig, action: NavAction) {
    let spec = agent.map.spec;
    let q = ValueQuery {
        robot: agent.pose(),
        action,
        landmark: (action == NavAction::Approach)
            .then(|| agent.map.labels.find("sofa"))
            .flatten(),
        intuition: Some(IntuitionCone {
            yaw: 0.5,
            hfov: cfg.camera.hfov(),
            range: 5.0,
        }),
        profile: cfg.values.profile,
        weights: Weights::ONES,
        footprint: agent.footprint(),
        approach_radius_m: cfg.values.approach_radius_m,
    };
    let mut values = agent.planning.values.clone();
    let mut wp = None;
    // Full: as after the window grew (the trajectory and clearance fields are recomputed). Kept:
    // the usual case between decisions, both fields kept and the (here: no) changes folded in.
    for (what, full) in [("full", true), ("fields kept", false)] {
        let mut vm = Vec::new();
        let mut stages = Vec::new();
        for _ in 0..20 {
            if full {
                values.trajectory_field.invalidate();
                values.clearance_field.invalidate();
            }
            let (w, t) = time(|| values.compute(&agent.map, &q));
            wp = w;
            vm.push(t);
            stages.push(values.times);
        }
        stats(
            &format!("  {action:?}: value maps + fusion + argmax, {what}"),
            vm,
        );
        for k in 0..stages[0].named().len() {
            let name = stages[0].named()[k].0;
            let us = stages.iter().map(|s| s.named()[k].1 as f64).collect();
            stats(&format!("    stage {name}"), us);
        }
    }
    let wp = wp.unwrap();
    let start = spec.cell_of(q.robot.x, q.robot.y).unwrap();
    let params = agent.plan_params();
    let mut planner = AStar::new(
        spec,
        cfg.arena.astar_open_capacity,
        cfg.arena.max_path_cells,
    );
    let mut pl = Vec::new();
    for _ in 0..20 {
        let (r, t) = time(|| {
            planner
                .plan(values.plan_grid(), start, (wp.row, wp.col), &params)
                .map(|p| p.len())
        });
        assert!(r.is_ok(), "{r:?}");
        pl.push(t);
    }
    stats(
        &format!(
            "  {action:?}: A* ({} cells, {} expansions)",
            planner.path().len(),
            planner.expanded
        ),
        pl,
    );
}

/// Furniture: in each 1 m tile (20 x 20 cells), a 0.45 m block (9 x 9 cells) at a pseudo-random
/// offset of 0-2 cells, in 9 tiles of 10: about 18 % obstacle cells, with gaps of at least 0.45 m
/// the robot fits through (random single obstacle cells would leave no cell it fits on).
fn furniture(r: usize, c: usize) -> bool {
    block_origin(r / 20, c / 20)
        .is_some_and(|(br, bc)| (br..br + 9).contains(&r) && (bc..bc + 9).contains(&c))
}

/// The top-left cell of tile `(tr, tc)`'s furniture block, if it has one.
fn block_origin(tr: usize, tc: usize) -> Option<(usize, usize)> {
    let mut h = (tr as u32).wrapping_mul(0x9E37_79B9) ^ (tc as u32).wrapping_mul(0x85EB_CA6B);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^= h >> 12;
    let (dr, dc) = ((h % 3) as usize, ((h >> 8) % 3) as usize);
    (!(h >> 16).is_multiple_of(10)).then_some((tr * 20 + dr, tc * 20 + dc))
}

/// Marks a centred `n x n` block of the grid known: [`furniture`] obstacles, the rest navigable,
/// with a straight trajectory through the middle.
fn fill_known(agent: &mut Agent, n: usize) {
    let spec = agent.map.spec;
    let (r0, c0) = ((spec.rows - n) / 2, (spec.cols - n) / 2);
    let (rc, cc) = spec.cell_of(agent.pose().x, agent.pose().y).unwrap();
    for r in r0..r0 + n {
        for c in c0..c0 + n {
            let near_robot = r.abs_diff(rc) <= 8 && c.abs_diff(cc) <= 8;
            let class = if furniture(r, c) && !near_robot {
                CellClass::Obstacle
            } else {
                CellClass::Navigable
            };
            agent.map.set_class((r, c), class);
        }
    }
    for k in 0..n / 4 {
        let [x, y] = spec.center(spec.rows / 2, c0 + n / 4 + k);
        agent.map.push_pose(x, y, 0.0);
    }
}
