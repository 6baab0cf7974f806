//! Recorded-stream replay: determinism, budgets, command limits, the stop at a gap, and fault
//! injection (each fault: a clear, counted outcome, no panic, nothing already processed lost).

use instructnav_agent::config::AgentConfig;
use instructnav_agent::dcon::planner::LlmPlanner;
use instructnav_agent::io::mcap::bag::{BagMessage, Damage};
use instructnav_agent::io::ros::cdr;
use instructnav_agent::io::ros::msgs::{Image, Odometry, StringMsg, TwistStamped};
use instructnav_hil_tests::*;
use std::path::Path;
use std::sync::Arc;

const DEPTH: &str = "/oakd/stereo/image_raw";
const ODOM: &str = "/odom";

fn objnav() -> std::path::PathBuf {
    fixture("objnav-000.mcap")
}

fn t(m: &BagMessage) -> f64 {
    m.log_time as f64 * 1e-9
}

/// Rewrites the fixture through `f` into `dir/name`.
fn inject(
    dir: &Path,
    name: &str,
    f: impl FnOnce(Vec<BagMessage>) -> Vec<BagMessage>,
) -> std::path::PathBuf {
    let (m, d) = read_all(&objnav());
    assert!(d.is_empty());
    let p = dir.join(name);
    write_all(&p, &f(m));
    p
}

fn with_data(m: &BagMessage, data: Vec<u8>) -> BagMessage {
    BagMessage { data, ..m.clone() }
}

#[test]
fn cassette_replay_is_byte_identical_and_matches_the_live_run() {
    let dir = scratch("cassette");
    let server = HeuristicLlmServer::start();
    let remote = dir.join("remote.toml");
    std::fs::write(
        &remote,
        format!(
            "kind = \"remote\"\nrecord = \"run.jsonl\"\n[remote]\nflavour = \"openai\"\nbase_url = \"{}\"\nmodel = \"heuristic-behind-http\"\ntimeout_s = 10.0\n",
            server.base_url
        ),
    )
    .unwrap();
    let cassette = dir.join("cassette.toml");
    std::fs::write(&cassette, "kind = \"cassette\"\ncassette = \"run.jsonl\"\n").unwrap();
    let input = objnav();
    let cfg = config_for(&input);
    let run = |backend: &Path, out: &str| {
        let b = instructnav_models::build_backend(backend).unwrap();
        let p = LlmPlanner::new(b, "llm");
        let s = replay_with(&cfg, &input, &dir.join(out), Box::new(p));
        (s, std::fs::read(dir.join(out)).unwrap())
    };
    let (live, live_bytes) = run(&remote, "live.mcap");
    let served = server.stop();
    assert!(live.session.decisions >= 1 && served as u64 >= live.session.decisions);
    let (a, a_bytes) = run(&cassette, "a.mcap");
    let (_, b_bytes) = run(&cassette, "b.mcap");
    assert_eq!(a_bytes, b_bytes, "two cassette replays differ");
    assert_eq!(
        a_bytes, live_bytes,
        "the cassette replay differs from the live run"
    );
    assert_eq!(a.session.decisions, live.session.decisions);
    assert_eq!(a.session.fallbacks, 0);
    let d = decisions(&dir.join("a.mcap"));
    assert_eq!(d.len() as u64, a.session.decisions);
    assert!(
        d[0].get("latency_ms").is_none(),
        "wall-clock latency leaked into the outputs"
    );
}

#[test]
fn frames_within_budget_and_commands_within_limits() {
    let dir = scratch("limits");
    let out = dir.join("out.mcap");
    let s = replay_heuristic(&objnav(), &out);
    let cfg = AgentConfig::embedded();
    assert!(s.session.frames_observed > 100, "{s:?}");
    assert_eq!(s.session.ingest.frames, s.session.frames_observed);
    assert_eq!(s.session.ingest.frames_without_semantics, 0);
    assert!(s.session.decisions >= 1);
    // Budget: one control period (50 ms at 20 Hz) per frame, at the 99th percentile. Measured
    // figures are in docs/benchmarks.md; this only catches an order-of-magnitude regression.
    let budget_ms = 1e3 / cfg.robot.control_rate_hz as f64;
    assert!(s.observe_ms_p99 < budget_ms, "p99 {} ms", s.observe_ms_p99);
    let cmds = commands(&out);
    assert_eq!(cmds.len() as u64, s.session.ticks);
    let dt = 1.0 / cfg.robot.control_rate_hz as f64;
    let (vmax, wmax) = (
        cfg.robot.max_linear_mps as f64,
        cfg.robot.max_angular_rps as f64,
    );
    let (amax, alphamax) = (
        cfg.robot.max_linear_accel as f64,
        cfg.robot.max_angular_accel as f64,
    );
    let mut moving = 0;
    for (k, &(tk, v, w)) in cmds.iter().enumerate() {
        assert!(v.is_finite() && w.is_finite());
        assert!(
            v.abs() <= vmax + 1e-6 && w.abs() <= wmax + 1e-6,
            "t {tk}: ({v}, {w})"
        );
        // The smoother's limits bind every change except a stop to exactly zero, which the safety
        // layer (obstacle within the braking distance) and the watchdog may order at once.
        if k > 0 {
            let (_, pv, pw) = cmds[k - 1];
            assert!(
                v == 0.0 || (v - pv).abs() <= amax * dt + 1e-5,
                "t {tk}: dv {}",
                v - pv
            );
            assert!(
                w == 0.0 || (w - pw).abs() <= alphamax * dt + 1e-5,
                "t {tk}: dw {}",
                w - pw
            );
        }
        moving += (v.abs() > 0.01) as usize;
    }
    assert!(
        moving > 20,
        "the agent hardly drove: {moving} moving commands"
    );
}

#[test]
fn commands_are_zero_within_half_a_second_of_a_gap() {
    let dir = scratch("gap");
    let (gap0, gap1) = (8.0, 12.0);
    let t0 = read_all(&objnav()).0[0].log_time as f64 * 1e-9;
    let p = inject(&dir, "gap.mcap", |m| {
        m.into_iter()
            .filter(|m| !(t0 + gap0..t0 + gap1).contains(&t(m)))
            .collect()
    });
    let out = dir.join("out.mcap");
    let s = replay_heuristic(&p, &out);
    assert!(s.session.watchdog_trips > 0);
    let cmds = commands(&out);
    let last_before = read_all(&p)
        .0
        .iter()
        .map(t)
        .filter(|&x| x < t0 + gap0)
        .fold(f64::MIN, f64::max);
    let in_gap: Vec<_> = cmds
        .iter()
        .filter(|c| c.0 >= last_before + 0.5 + 1e-6 && c.0 < t0 + gap1)
        .collect();
    assert!(in_gap.len() >= 60, "{} ticks in the gap", in_gap.len());
    for c in in_gap {
        assert_eq!(
            (c.1, c.2),
            (0.0, 0.0),
            "command at t {} in the gap",
            c.0 - t0
        );
    }
    // It drives again after the gap.
    assert!(cmds
        .iter()
        .any(|c| c.0 > t0 + gap1 + 1.0 && c.1.abs() > 0.01));
}

#[test]
fn dropped_frames_are_simply_fewer_frames() {
    let dir = scratch("drop");
    let mut k = 0;
    let p = inject(&dir, "drop.mcap", |m| {
        m.into_iter()
            .filter(|m| {
                if m.topic() != DEPTH {
                    return true;
                }
                k += 1;
                k % 3 != 0
            })
            .collect()
    });
    let full = replay_heuristic(&objnav(), &dir.join("full.mcap"));
    let s = replay_heuristic(&p, &dir.join("out.mcap"));
    let dropped = full.session.frames_observed / 3;
    assert_eq!(
        s.session.frames_observed,
        full.session.frames_observed - dropped
    );
    assert!(s.session.errors.is_empty(), "{:?}", s.session.errors);
    assert!(s.session.decisions >= 1);
}

#[test]
fn nan_depth_is_counted_invalid_not_mapped() {
    let dir = scratch("nan");
    let mut k = 0;
    let p = inject(&dir, "nan.mcap", |m| {
        m.into_iter()
            .map(|m| {
                if m.topic() != DEPTH {
                    return m;
                }
                k += 1;
                if k % 4 != 0 {
                    return m;
                }
                // The same frame as 32FC1 metres, all NaN.
                let mut img: Image = cdr::decode(&m.data).unwrap();
                img.encoding = "32FC1".into();
                img.step = img.width * 4;
                img.data =
                    std::iter::repeat_n(f32::NAN.to_le_bytes(), (img.width * img.height) as usize)
                        .flatten()
                        .collect();
                with_data(&m, cdr::encode(&img).unwrap())
            })
            .collect()
    });
    let full = replay_heuristic(&objnav(), &dir.join("full.mcap"));
    let s = replay_heuristic(&p, &dir.join("out.mcap"));
    assert_eq!(s.session.frames_observed, full.session.frames_observed);
    let nan_frames = full.session.frames_observed / 4;
    // What one all-NaN frame counts as invalid, from a fresh agent.
    let cfg = config_for(&objnav());
    let mut agent = instructnav_agent::Agent::new(&cfg).unwrap();
    let nan = vec![f32::NAN; cfg.camera.width * cfg.camera.height];
    agent
        .observe(&instructnav_agent::frame::Frame {
            stamp: 1.0,
            pose: Default::default(),
            width: cfg.camera.width,
            height: cfg.camera.height,
            depth: instructnav_agent::frame::DepthView::Metres(&nan),
            rgb: None,
            semantics: Default::default(),
        })
        .unwrap();
    let per_frame = agent.totals().depth_invalid;
    assert!(per_frame > 0);
    assert!(
        s.session.observe.depth_invalid >= nan_frames * per_frame,
        "{} < {nan_frames} x {per_frame}",
        s.session.observe.depth_invalid
    );
    assert!(s.session.observe.points_used < full.session.observe.points_used);
    assert!(s.session.errors.is_empty(), "{:?}", s.session.errors);
}

#[test]
fn a_pose_jump_is_reported_and_replanned() {
    let dir = scratch("jump");
    let mut k = 0;
    let p = inject(&dir, "jump.mcap", |m| {
        m.into_iter()
            .map(|m| {
                if m.topic() != ODOM {
                    return m;
                }
                k += 1;
                if k < 150 {
                    return m;
                }
                // From the 150th sample on, odometry is 2 m off (a relocalisation).
                let mut o: Odometry = cdr::decode(&m.data).unwrap();
                o.pose.pose.position.x += 2.0;
                with_data(&m, cdr::encode(&o).unwrap())
            })
            .collect()
    });
    let out = dir.join("out.mcap");
    let s = replay_heuristic(&p, &out);
    assert_eq!(s.session.pose_jumps, 1, "{:?}", s.session);
    let d = decisions(&out);
    assert!(
        d.iter().any(|r| r["trigger"] == "pose_jump"),
        "{:?}",
        d.iter().map(|r| r["trigger"].clone()).collect::<Vec<_>>()
    );
}

#[test]
fn out_of_order_and_duplicate_stamps_are_dropped_and_counted() {
    let dir = scratch("order");
    let p = inject(&dir, "order.mcap", |m| {
        let depth: Vec<usize> = (0..m.len()).filter(|&i| m[i].topic() == DEPTH).collect();
        let mut out = m.clone();
        // Frame 20's depth is written again right after it (duplicate stamp).
        let dup = out[depth[20]].clone();
        out.insert(depth[20] + 1, dup);
        // Frames 40 and 41 swap their depth images (41's stamp arrives first).
        let (a, b) = (depth[40] + 1, depth[41] + 1);
        let da = out[a].data.clone();
        out[a].data = out[b].data.clone();
        out[b].data = da;
        out
    });
    let full = replay_heuristic(&objnav(), &dir.join("full.mcap"));
    let s = replay_heuristic(&p, &dir.join("out.mcap"));
    let i = &s.session.ingest;
    assert_eq!(i.frames_duplicate, 1, "{i:?}");
    assert!(i.frames_out_of_order >= 1, "{i:?}");
    assert!(s.session.frames_observed >= full.session.frames_observed - 2);
}

#[test]
fn a_truncated_file_replays_up_to_its_last_complete_record() {
    let dir = scratch("trunc");
    let bytes = std::fs::read(objnav()).unwrap();
    let p = dir.join("trunc.mcap");
    std::fs::write(&p, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let full_out = dir.join("full.mcap");
    let full = replay_heuristic(&objnav(), &full_out);
    let out = dir.join("out.mcap");
    let s = replay_heuristic(&p, &out);
    assert!(
        s.damage.iter().any(|d| d.contains("truncated")),
        "{:?}",
        s.damage
    );
    assert!(s.session.frames_observed > 20);
    assert!(s.session.frames_observed < full.session.frames_observed);
    // Nothing processed is lost: every command up to the cut is the full run's.
    let a = commands(&out);
    let b = commands(&full_out);
    let cut = s.stream_end_s;
    let before: Vec<_> = a.iter().filter(|c| c.0 <= cut).collect();
    assert!(before.len() > 40);
    for (x, y) in before.iter().zip(&b) {
        assert_eq!(*x, y);
    }
    // And the robot is stopped by the watchdog after the end.
    assert!(a
        .iter()
        .filter(|c| c.0 > cut + 0.55)
        .all(|c| c.1 == 0.0 && c.2 == 0.0));
}

#[test]
fn a_corrupt_chunk_is_skipped_and_the_rest_replays() {
    let dir = scratch("corrupt");
    let mut bytes = std::fs::read(objnav()).unwrap();
    let mid = bytes.len() / 3;
    for b in &mut bytes[mid..mid + 32] {
        *b ^= 0xa5;
    }
    let p = dir.join("corrupt.mcap");
    std::fs::write(&p, &bytes).unwrap();
    let full = replay_heuristic(&objnav(), &dir.join("full.mcap"));
    let s = replay_heuristic(&p, &dir.join("out.mcap"));
    assert_eq!(s.damage.len(), 1, "{:?}", s.damage);
    assert!(s.damage[0].contains("corrupt"), "{:?}", s.damage);
    assert!(s.session.frames_observed > 20);
    assert!(s.session.frames_observed < full.session.frames_observed);
    // Messages after the bad chunk were used: the stream ends where the full one does.
    assert_eq!(s.stream_end_s, full.stream_end_s);
    let (_, d) = read_all(&p);
    assert!(matches!(d[0], Damage::CorruptChunk { .. }));
}

#[test]
fn bad_messages_name_their_topic_and_do_not_stop_the_replay() {
    let dir = scratch("bad");
    let mut k = 0;
    let p = inject(&dir, "bad.mcap", |m| {
        let mut out = Vec::new();
        for x in m {
            if x.topic() == DEPTH {
                k += 1;
                let mut img: Image = cdr::decode(&x.data).unwrap();
                match k {
                    // Wrong encoding.
                    10 => img.encoding = "rgb8".into(),
                    // Not the CameraInfo size.
                    11 => {
                        img.width = 80;
                        img.step = 160;
                        img.data.truncate(80 * 120 * 2);
                    }
                    // Data shorter than the image.
                    12 => img.data.truncate(100),
                    _ => {}
                }
                out.push(with_data(&x, cdr::encode(&img).unwrap()));
                if k == 13 {
                    // A message of the wrong type on the depth topic.
                    let ch = Arc::new(instructnav_agent::io::mcap::bag::ChannelInfo {
                        topic: DEPTH.into(),
                        type_name: "std_msgs/msg/String".into(),
                        schema_encoding: "ros2msg".into(),
                        schema: b"string data\n".to_vec(),
                        message_encoding: "cdr".into(),
                    });
                    out.push(BagMessage {
                        channel: ch,
                        data: cdr::encode(&StringMsg {
                            data: "hello".into(),
                        })
                        .unwrap(),
                        ..x.clone()
                    });
                }
                continue;
            }
            out.push(x);
        }
        out
    });
    let full = replay_heuristic(&objnav(), &dir.join("full.mcap"));
    let s = replay_heuristic(&p, &dir.join("out.mcap"));
    let e = &s.session.errors;
    assert_eq!(e.len(), 4, "{e:#?}");
    for msg in e {
        assert!(msg.contains(DEPTH), "{msg}");
    }
    assert!(e.iter().any(|m| m.contains("encoding `rgb8`")));
    assert!(e
        .iter()
        .any(|m| m.contains("80x120") && m.contains("CameraInfo")));
    assert!(e.iter().any(|m| m.contains("data bytes")));
    assert!(e.iter().any(|m| m.contains("std_msgs/msg/String")));
    assert_eq!(s.session.frames_observed, full.session.frames_observed - 3);
}

#[test]
fn a_recording_with_other_topic_and_type_names_replays_through_the_topic_map() {
    let dir = scratch("mapping");
    // Another tool's recording: depth on /camera/depth/image_rect_raw, odometry on
    // /robot/odom, type names in the `pkg/Type` spelling.
    let p = inject(&dir, "other.mcap", |m| {
        m.into_iter()
            .map(|mut x| {
                let topic = match x.topic() {
                    DEPTH => "/camera/depth/image_rect_raw",
                    ODOM => "/robot/odom",
                    other => other,
                }
                .to_string();
                let mut ch = (*x.channel).clone();
                ch.type_name = ch.type_name.replace("/msg/", "/");
                ch.topic = topic;
                x.channel = Arc::new(ch);
                x
            })
            .collect()
    });
    let robot = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/robots/turtlebot4.toml"
    ))
    .unwrap()
    .replace(
        "depth = \"oakd/stereo/image_raw\"",
        "depth = \"/camera/depth/image_rect_raw\"",
    )
    .replace("odom = \"odom\"", "odom = \"/robot/odom\"");
    let cfg = AgentConfig::from_strs(
        instructnav_agent::config::EMBEDDED_AGENT_TOML,
        Path::new("agent.toml"),
        &robot,
        Path::new("other-robot.toml"),
    )
    .unwrap();
    let cfg = instructnav_agent::io::mcap::replay::camera_from_recording(&cfg, &p).unwrap();
    let a = replay_heuristic(&objnav(), &dir.join("a.mcap"));
    let b = replay_with(
        &cfg,
        &p,
        &dir.join("b.mcap"),
        Box::new(instructnav_agent::dcon::planner::HeuristicPlanner::default()),
    );
    assert_eq!(b.session.frames_observed, a.session.frames_observed);
    assert_eq!(commands(&dir.join("a.mcap")), commands(&dir.join("b.mcap")));
}

#[test]
fn outputs_are_standard_ros2_mcap() {
    let dir = scratch("standard");
    let out = dir.join("out.mcap");
    replay_heuristic(&fixture("vln-000.mcap"), &out);
    let bytes = std::fs::read(&out).unwrap();
    // The mcap crate's own reader (not ours) reads every message, with ROS 2 schemas.
    let summary = mcap::read::Summary::read(&bytes)
        .unwrap()
        .expect("a summary section");
    let mut topics: Vec<_> = summary
        .channels
        .values()
        .map(|c| {
            let s = c.schema.as_ref().unwrap();
            assert_eq!(s.encoding, "ros2msg");
            assert_eq!(c.message_encoding, "cdr");
            (c.topic.clone(), s.name.clone())
        })
        .collect();
    topics.sort();
    assert_eq!(
        topics,
        [
            (
                "/cmd_vel".to_string(),
                "geometry_msgs/msg/Twist".to_string()
            ),
            ("/instructnav/decision".into(), "std_msgs/msg/String".into()),
            ("/instructnav/path".into(), "nav_msgs/msg/Path".into()),
            ("/instructnav/status".into(), "std_msgs/msg/String".into()),
            (
                "/instructnav/value_map".into(),
                "nav_msgs/msg/OccupancyGrid".into()
            ),
        ]
    );
    let n = mcap::MessageStream::new(&bytes).unwrap().count();
    assert_eq!(n as u64, summary.stats.unwrap().message_count);
}

#[test]
fn pose_from_tf_and_stamped_commands_by_config() {
    let dir = scratch("tf");
    let robot = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/robots/turtlebot4.toml"
    ))
    .unwrap()
    .replace("pose_source = \"odom\"", "pose_source = \"tf\"")
    .replace("twist_stamped = false", "twist_stamped = true");
    let cfg = AgentConfig::from_strs(
        instructnav_agent::config::EMBEDDED_AGENT_TOML,
        Path::new("agent.toml"),
        &robot,
        Path::new("tf-robot.toml"),
    )
    .unwrap();
    let input = objnav();
    let cfg = instructnav_agent::io::mcap::replay::camera_from_recording(&cfg, &input).unwrap();
    let a = replay_heuristic(&input, &dir.join("a.mcap"));
    let out = dir.join("b.mcap");
    let b = replay_with(
        &cfg,
        &input,
        &out,
        Box::new(instructnav_agent::dcon::planner::HeuristicPlanner::default()),
    );
    // The recording's TF carries the same poses as its odometry.
    assert_eq!(b.session.frames_observed, a.session.frames_observed);
    assert_eq!(b.session.ingest.poses, a.session.ingest.poses);
    assert_eq!(
        b.unmapped_topics.get("/odom"),
        Some(&(a.session.ingest.poses))
    );
    let (msgs, _) = read_all(&out);
    let stamped: Vec<_> = msgs
        .iter()
        .filter(|m| m.topic() == "/cmd_vel")
        .map(|m| {
            assert_eq!(m.type_name(), "geometry_msgs/msg/TwistStamped");
            let ts: TwistStamped = cdr::decode(&m.data).unwrap();
            assert_eq!(ts.header.frame_id, "base_link");
            assert!((ts.header.stamp.secs() - t(m)).abs() < 1e-6);
            (ts.twist.linear.x, ts.twist.angular.z)
        })
        .collect();
    let plain: Vec<_> = commands(&dir.join("a.mcap"))
        .into_iter()
        .map(|c| (c.1, c.2))
        .collect();
    assert_eq!(stamped, plain);
}

#[test]
fn replay_writes_each_decisions_value_maps_as_png() {
    use instructnav_agent::io::mcap::replay::{replay, ReplayOptions};
    use instructnav_agent::viz::MapPictures;
    let dir = scratch("maps");
    let input = objnav();
    let cfg = config_for(&input);
    let maps = dir.join("maps");
    let s = replay(
        &cfg,
        &input,
        &dir.join("out.mcap"),
        &mut instructnav_agent::runtime::Answerer::new(Box::new(
            instructnav_agent::dcon::planner::HeuristicPlanner::default(),
        )),
        ReplayOptions {
            maps: Some((&maps, MapPictures::All)),
            ..Default::default()
        },
    )
    .unwrap();
    for k in 0..s.session.decisions {
        for name in ["fused", "semantic", "action", "trajectory", "intuition"] {
            let f = maps.join(format!("{k:03}-{name}.png"));
            let b = std::fs::read(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{}", f.display());
        }
    }
}
