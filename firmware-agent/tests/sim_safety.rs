//! In the simulator's continuous robot, driving at a wall at full speed stops before contact: the
//! agent maps the wall from rendered depth, the tracker is given a path straight through it, and
//! the safety layer alone (trusting neither planner nor path) must stop the robot.

use instructnav_agent::config::AgentConfig;
use instructnav_agent::io::sim::{agent_config_for, frame, pose_of};
use instructnav_agent::Agent;
use instructnav_sim::house::House;
use instructnav_sim::render::{instance_labels, render, Frame};
use instructnav_sim::robot::{step_continuous, RobotState};
use instructnav_sim::scene::{Scene, Surface};
use instructnav_sim::SimConfig;
use std::path::Path;

#[test]
fn continuous_robot_driving_at_a_wall_stops_before_contact() {
    let sim = SimConfig::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/sim/small.toml"
    )))
    .unwrap();
    let mut cfg = agent_config_for(&sim, &AgentConfig::embedded());
    // The safety layer alone: no back-up recovery, so the robot must come to rest and stay there.
    cfg.control.recovery.backup_m = 0.0;
    for seed in [3u64, 8, 21] {
        let house = House::generate(seed, &sim.house, sim.robot.radius_m);
        let scene = Scene::new(&house);
        let labels = instance_labels(&house);
        // A start and heading with a bare wall ahead: casts across the footprint's width (and a little
        // more) at several heights all hit a wall, 1.5-5 m away; searched over every room's centre.
        let bare_wall = |x: f32, y: f32| {
            (0..16)
                .filter_map(|k| {
                    let yaw = k as f32 * std::f32::consts::TAU / 16.0;
                    let (dx, dy) = (yaw.cos(), yaw.sin());
                    let mut ds = Vec::new();
                    for lateral in [-0.25f32, 0.0, 0.25] {
                        for z in [0.05f32, 0.4, 1.0, 1.6] {
                            let o = [x - dy * lateral, y + dx * lateral, z];
                            let hit = scene.cast(o, [dx, dy, 0.0], 50.0)?;
                            if hit.surface != Surface::Wall {
                                return None;
                            }
                            ds.push(hit.toi);
                        }
                    }
                    let lo = ds.iter().cloned().fold(f32::INFINITY, f32::min);
                    (1.5..5.0).contains(&lo).then_some((yaw, lo))
                })
                .min_by(|a, b| a.1.total_cmp(&b.1))
        };
        let (x, y, yaw, ahead) = house
            .rooms
            .iter()
            .filter_map(|room| {
                let i = house
                    .nav
                    .nearest_free(room.center()[0], room.center()[1], 3.0)?;
                let (r, c) = house.grid.cell(i);
                let [x, y] = house.grid.center(r, c);
                bare_wall(x, y).map(|(yaw, d)| (x, y, yaw, d))
            })
            .next()
            .expect("a room with a bare wall in view of its centre");
        let mut state = RobotState::new(x, y, yaw);
        let mut agent = Agent::new(&cfg).unwrap();
        agent.reset(pose_of(&state));
        // A path straight through the obstacle, 5 m long.
        agent.controller.tracker.set_path((0..=100).map(|k| {
            let d = k as f32 * 0.05;
            [x + d * yaw.cos(), y + d * yaw.sin()]
        }));
        let mut view = Frame::new(sim.camera.width, sim.camera.height);
        let mut v_max_seen = 0.0f32;
        let mut last_v = 1.0;
        for tick in 0..400 {
            let t = tick as f64 / sim.robot.rate_hz as f64;
            render(&scene, &house, &sim.camera, state.pose(), tick, &mut view);
            agent
                .observe(&frame(&view, &labels, &[], &state, t))
                .unwrap();
            let out = agent.control(t);
            assert!(out.watchdog.is_none(), "{out:?}");
            v_max_seen = v_max_seen.max(out.twist.v);
            if std::env::var("DEBUG_SAFETY").is_ok() && tick % 5 == 0 {
                eprintln!(
                    "t {t:.2} pos ({:.2},{:.2}) v {:.3} ref {:.3} clear {:.3} limited {} coll {}",
                    state.x,
                    state.y,
                    out.twist.v,
                    out.reference.v,
                    out.safety.clear_m,
                    out.safety.limited,
                    state.collisions
                );
            }
            last_v = out.twist.v;
            step_continuous(&mut state, &house.nav, &sim.robot, out.twist.v, out.twist.w);
        }
        let travelled = (state.x - x).hypot(state.y - y);
        assert!(
            v_max_seen > 0.3,
            "seed {seed}: reached full speed ({v_max_seen})"
        );
        assert_eq!(
            state.collisions, 0,
            "seed {seed}: the robot touched the obstacle {} m ahead after {travelled:.2} m",
            ahead
        );
        assert!(last_v.abs() < 1e-3, "seed {seed}: stopped ({last_v})");
        // Actual clearance of the footprint at the end: the nearest surface around it, minus the radius.
        let gap = (0..72)
            .filter_map(|k| {
                let a = k as f32 * std::f32::consts::TAU / 72.0;
                scene
                    .cast([state.x, state.y, 0.2], [a.cos(), a.sin(), 0.0], 10.0)
                    .map(|h| h.toi)
            })
            .fold(f32::INFINITY, f32::min)
            - sim.robot.radius_m;
        assert!(
            gap > 0.0 && gap < 0.3,
            "seed {seed}: stopped {gap:.3} m short of contact after {travelled:.2} m (wall {ahead:.2} m ahead)"
        );
    }
}
