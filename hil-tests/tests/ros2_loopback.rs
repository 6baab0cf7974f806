//! The agent as a real ROS 2 node over DDS: a test publisher node plays a recorded fixture (stamps
//! moved onto the system clock, as a live robot's would be) into the agent node, and the test
//! subscribes to `/cmd_vel` and the decision topic.
//!
//! DDS discovery multicasts, so this must run inside a network namespace that has only `lo`:
//! `scripts/dds-tests` creates one, runs the ignored tests in it and deletes it. Run directly,
//! the test refuses (it checks the interfaces first).
#![cfg(feature = "ros2")]

use instructnav_agent::config::AgentConfig;
use instructnav_agent::dcon::planner::{HeuristicPlanner, Planner, PlannerError};
use instructnav_agent::dcon::prompt::DecisionRequest;
use instructnav_agent::io::ros::msgs::*;
use instructnav_agent::io::ros2::{
    advertise, context, node, now_s, sensor_qos, subscribe, NodeOptions2,
};
use instructnav_agent::runtime::Answerer;
use instructnav_hil_tests::dds::*;
use instructnav_hil_tests::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The agent node with the heuristic planner on its own thread, until the flag is set.
fn heuristic_node(cfg: &AgentConfig) -> (NodeThread, Arc<AtomicBool>) {
    spawn_node(
        cfg,
        Box::new(|| Ok(Answerer::new(Box::new(HeuristicPlanner::default())))),
        |stop| NodeOptions2::new(None, stop),
    )
}

/// The heuristic planner, stuck for 1.5 s on its first answer (a slow model, a network stall).
struct SlowFirst {
    inner: HeuristicPlanner,
    answered: usize,
}

impl Planner for SlowFirst {
    fn name(&self) -> String {
        "slow-first-heuristic".into()
    }
    fn reset(&mut self, instruction: &str) {
        self.inner.reset(instruction);
    }
    fn answer(&mut self, req: &DecisionRequest, prompt: &str) -> Result<String, PlannerError> {
        if self.answered == 0 {
            std::thread::sleep(Duration::from_millis(1500));
        }
        self.answered += 1;
        self.inner.answer(req, prompt)
    }
}

/// The fault-injected delay of each plan on the node's planning thread.
const PLAN_DELAY_MS: u64 = 1200;

#[test]
#[ignore = "DDS: run inside a loopback-only network namespace via scripts/dds-tests"]
fn fixture_played_over_dds_drives_the_agent_node() {
    require_loopback_namespace();
    let input = fixture("objnav-000.mcap");
    // The first answer takes 1.5 s: past this 0.5 s deadline it falls back, and control must not
    // wait.
    let cfg = fixture_node_config(&input, 37, 0.5);
    let played = play_fixture_into_node(
        &cfg,
        &cfg,
        &input,
        10.0,
        Box::new(|| {
            Ok(Answerer::new(Box::new(SlowFirst {
                inner: HeuristicPlanner::default(),
                answered: 0,
            })))
        }),
        |stop| {
            // Every plan (value maps + A*) takes 1.2 s more: a slow decision that control
            // must not wait for either.
            let mut o = NodeOptions2::new(None, stop);
            o.plan_delay = Duration::from_millis(PLAN_DELAY_MS);
            o
        },
    );
    let during = played.during(&cfg);
    let Played {
        cmds,
        t_end,
        decisions,
        report,
        timings,
        ..
    } = &played;
    let t_end = *t_end;
    // 20 Hz for 10 s, less discovery and camera start-up.
    assert!(
        during.len() >= 120,
        "{} commands while playing",
        during.len()
    );
    assert!(
        during.iter().any(|(_, c)| c.linear.x.abs() > 0.01),
        "the agent never drove"
    );
    assert!(
        decisions.len() >= 2,
        "{} decisions published",
        decisions.len()
    );
    let d = played.decision_records();
    // The stuck first answer missed its deadline and fell back to Explore...
    assert!(
        d[0]["fallback"].as_str().unwrap_or("").contains("deadline"),
        "{}",
        d[0]
    );
    assert_eq!(d[0]["action"], "Explore");
    // ...and a later decision was answered by the planner.
    assert!(d[1..]
        .iter()
        .any(|r| r["fallback"].is_null() && r["planner"] == "slow-first-heuristic"));
    // Control did not wait for the stuck planner: a blocked loop would leave a gap of the stall
    // (1.5 s) in the commands; scheduling on a loaded machine leaves a few hundred ms at most.
    let gaps = longest_gap(&during);
    assert!(gaps < 1.0, "longest gap between commands {gaps:.3} s");
    for (t, c) in cmds.iter().filter(|(t, _)| *t > t_end + 1.0) {
        assert!(
            c.linear.x == 0.0 && c.angular.z == 0.0,
            "command {c:?} {:.2} s after the stream stopped",
            t - t_end
        );
    }
    let moving = during
        .iter()
        .filter(|(_, c)| c.linear.x.abs() > 0.01)
        .count();
    eprintln!(
        "over DDS: {} cmd_vel while playing ({moving} moving), {} decisions, {} frames observed",
        during.len(),
        decisions.len(),
        report.frames_observed
    );
    assert!(report.frames_observed >= 50, "{report:?}");
    assert!(report.decisions >= 1);
    // Every decision was planned on the planning thread, on a snapshot of the map, and took the
    // injected 1.2 s; meanwhile the node's own 20 Hz cmd_vel never paused that long (a loop that
    // planned itself would leave a gap of at least the delay).
    assert_eq!(timings.plan_ms.count(), report.decisions, "{timings:?}");
    assert_eq!(timings.snapshot_ms.count(), report.decisions);
    assert!(timings
        .decision_ms
        .values()
        .iter()
        .all(|&ms| ms >= PLAN_DELAY_MS as f64));
    eprintln!(
        "node loop ms: tick {}; cmd_vel gap {}; snapshot {}; plan (planning thread, the injected delay left out) {}; observe {}",
        timings.tick_ms.summary(),
        timings.cmd_gap_ms.summary(),
        timings.snapshot_ms.summary(),
        timings.plan_ms.summary(),
        timings.observe_ms.summary()
    );
    let node_gap = timings.cmd_gap_ms.summary().max;
    assert!(
        node_gap < PLAN_DELAY_MS as f64 * 0.8,
        "longest gap between the node's commands {node_gap:.0} ms"
    );
}

/// The node planning through a misbehaving endpoint (`instructnav_hil_tests::chaos`, on 127.0.0.1
/// in the namespace): every other request is a fault, through every class in turn. Control never
/// waits for the endpoint: `cmd_vel` keeps its rate and limits, and every decision is answered or
/// has fallen back by its deadline, the fallback saying why.
#[test]
#[ignore = "DDS: run inside a loopback-only network namespace via scripts/dds-tests"]
fn the_node_keeps_control_while_its_endpoint_misbehaves() {
    use instructnav_hil_tests::chaos::{ChaosServer, Fault};
    require_loopback_namespace();
    let input = fixture("objnav-000.mcap");
    let cfg = fixture_node_config(&input, 39, 1.0);
    let mut schedule = Vec::new();
    for f in Fault::ALL {
        schedule.push(f);
        schedule.push(Fault::None);
    }
    let server = ChaosServer::start(schedule);
    let dir = scratch("chaos-node");
    let backend = server.backend_file(&dir, 0.8, 2);
    let played = play_fixture_into_node(
        &cfg,
        &cfg,
        &input,
        30.0,
        Box::new(move || {
            let b = instructnav_models::build_backend(&backend).map_err(|e| e.to_string())?;
            Ok(Answerer::new(Box::new(
                instructnav_agent::dcon::planner::LlmPlanner::new(b, "chaos"),
            )))
        }),
        |stop| NodeOptions2::new(None, stop),
    );
    let during = played.during(&cfg);
    let (timings, report) = (&played.timings, &played.report);
    let seconds = played.t_end - played.t_play0;
    assert!(
        during.len() as f64 >= seconds * 20.0 * 0.6,
        "{} commands in {seconds:.1} s",
        during.len()
    );
    let gap = longest_gap(&during);
    assert!(gap < 1.0, "longest gap between commands {gap:.3} s");
    let node_gap = timings.cmd_gap_ms.summary().max;
    assert!(
        node_gap < 500.0,
        "the node's longest cmd_vel gap {node_gap:.0} ms"
    );
    let d = played.decision_records();
    let fell_back: Vec<&str> = d.iter().filter_map(|r| r["fallback"].as_str()).collect();
    eprintln!(
        "over DDS with a faulty endpoint: {} cmd_vel in {seconds:.1} s (node gap max {node_gap:.0} ms), {} decisions, {} fell back, {} requests: {fell_back:#?}",
        during.len(),
        d.len(),
        fell_back.len(),
        server.requests.load(std::sync::atomic::Ordering::SeqCst)
    );
    assert!(d.len() >= 2, "{} decisions", d.len());
    assert!(!fell_back.is_empty(), "no decision met a fault");
    assert!(
        d.iter().any(|r| r["fallback"].is_null()),
        "no decision was answered"
    );
    // Published records carry no wall-clock latency; the node's own timings do: dispatch to
    // adoption, the deadline plus planning at most.
    let slowest = timings.decision_ms.summary().max;
    assert!(
        slowest <= cfg.ros.decision_deadline_s as f64 * 1e3 + 1000.0,
        "a decision took {slowest:.0} ms"
    );
    assert!(report.decisions >= 2);
}

/// The closed loop over real DDS: the simulator serves objnav-mini as a ROS 2 robot (sensor topics
/// at their rates, the continuous robot stepped in real time by `cmd_vel`) and the unmodified
/// agent node drives it, one episode after another; the episodes are scored as in process.
#[test]
#[ignore = "DDS: run inside a loopback-only network namespace via scripts/dds-tests"]
fn the_agent_node_drives_the_simulator_over_dds() {
    use instructnav_agent::io::sim::export::SimRecorder;
    use instructnav_agent::io::sim::serve::{DdsDriven, DdsSink};
    use instructnav_sim::policy::RobotMode;
    use instructnav_sim::runner::{run_episode, HouseCache};
    require_loopback_namespace();
    let mut sim = instructnav_sim::SimConfig::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/sim/small.toml"
    )))
    .unwrap();
    sim.robot.max_seconds = 45.0;
    let suite = instructnav_sim::Suite::generate("objnav-mini", 2024, &sim).unwrap();
    let mut cfg = instructnav_agent::io::sim::agent_config_for(&sim, &AgentConfig::embedded());
    cfg.ros.domain_id = 38;
    cfg.ros.only_loopback = true;
    let (agent, stop) = heuristic_node(&cfg);
    let ctx = context(&cfg).unwrap();
    let mut sink = DdsSink::new(node(&ctx, "/", "instructnav_sim").unwrap(), &cfg.ros);
    let mut policy = DdsDriven::new(sink.node_mut(), &cfg.ros).unwrap();
    let mut cache = HouseCache::default();
    let mut results = Vec::new();
    for ep in &suite.episodes {
        let (house, scene) = cache.get(ep.house_seed, &suite, &sim);
        let mut rec = SimRecorder::new(&mut sink, &cfg, &sim, house);
        rec.commands = false;
        rec.base_s = now_s();
        let r = run_episode(
            ep,
            house,
            scene,
            &mut policy,
            RobotMode::Continuous,
            &sim,
            &mut rec,
        )
        .unwrap();
        assert!(
            rec.error.is_none(),
            "{:?}",
            rec.error.map(|e| e.to_string())
        );
        eprintln!(
            "over DDS: {} success {} SPL {:.3} TL {:.2} m in {:.1} s",
            ep.id,
            r.success,
            r.spl,
            r.tl,
            r.steps as f32 / sim.robot.rate_hz
        );
        results.push(r);
    }
    stop.store(true, Ordering::SeqCst);
    let (report, _) = agent.join().unwrap().unwrap();
    assert_eq!(
        policy.handshake_failures, 0,
        "the node took up every instruction"
    );
    assert!(
        report.decisions >= suite.episodes.len() as u64,
        "{} decisions for {} episodes",
        report.decisions,
        suite.episodes.len()
    );
    assert!(
        results.iter().any(|r| r.tl > 1.0),
        "the node's cmd_vel drove the simulated robot"
    );
    let sr = results.iter().filter(|r| r.success).count() as f32 / results.len() as f32;
    eprintln!(
        "over DDS: objnav-mini SR {sr:.3} ({} decisions)",
        report.decisions
    );
}

/// Interop with a second DDS vendor: a ROS 2 peer on Eclipse Cyclone DDS (`hil-tests/
/// cyclone_peer.py`, PyPI `cyclonedds`, installed by `scripts/dds-tests`) streams the sensor topics
/// and the instruction; our node (RustDDS) maps them, looks around and drives, and the peer reads
/// its `cmd_vel`.
#[test]
#[ignore = "DDS: run inside a loopback-only network namespace via scripts/dds-tests"]
fn a_cyclone_dds_peer_streams_sensors_and_reads_our_cmd_vel() {
    require_loopback_namespace();
    let python = std::env::var("INSTRUCTNAV_CYCLONE_PYTHON")
        .unwrap_or_else(|_| "/var/tmp/instructnav-venv/bin/python".into());
    let mut cfg = AgentConfig::embedded();
    cfg.ros.domain_id = 39;
    cfg.ros.only_loopback = true;
    cfg.ros.semantics = instructnav_agent::config::SemanticsSource::None;
    let (agent, stop) = heuristic_node(&cfg);
    let peer = std::process::Command::new(&python)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/cyclone_peer.py"))
        .args(["--domain", "39", "--seconds", "10"])
        .env(
            "CYCLONEDDS_URI",
            "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name=\"lo\" multicast=\"true\"/></Interfaces></General></Domain></CycloneDDS>",
        )
        .output()
        .unwrap_or_else(|e| panic!("{python}: {e} (scripts/dds-tests installs cyclonedds there)"));
    stop.store(true, Ordering::SeqCst);
    let (report, _) = agent.join().unwrap().unwrap();
    let stderr = String::from_utf8_lossy(&peer.stderr);
    assert!(peer.status.success(), "the Cyclone peer failed: {stderr}");
    let out: serde_json::Value = serde_json::from_slice(&peer.stdout).unwrap_or_else(|e| {
        panic!(
            "peer output: {e}: {}",
            String::from_utf8_lossy(&peer.stdout)
        )
    });
    eprintln!(
        "Cyclone DDS peer: {out}; our node: {} frames, {} poses, {} decisions",
        report.frames_observed, report.ingest.poses, report.decisions
    );
    // Our node decoded what Cyclone wrote...
    assert!(report.frames_observed >= 20, "{report:?}");
    assert!(report.ingest.poses >= 40, "{report:?}");
    assert!(report.decisions >= 1, "{report:?}");
    // ...and Cyclone read what our node published: 20 Hz commands, the look-around's turn among them.
    assert!(out["cmd_vel"].as_u64().unwrap() >= 100, "{out}");
    assert!(out["max_w"].as_f64().unwrap() > 0.3, "{out}");
}

/// The CPU detector node over DDS: a test node publishes RGB images (a fixture's frames, a tiny
/// random YOLOv8 written here), the detector node answers each it gets with a
/// `Detection2DArray` carrying that image's stamp.
#[test]
#[ignore = "DDS: run inside a loopback-only network namespace via scripts/dds-tests"]
fn the_cpu_detector_node_answers_images_with_detections() {
    use instructnav_agent::io::ros2::detector::run_detector_node;
    require_loopback_namespace();
    let dir = scratch("detector-node");
    let input = fixture("ddn-001-rgb.mcap");
    let mut cfg = config_for(&input);
    cfg.ros.domain_id = 41;
    cfg.ros.only_loopback = true;
    let stop = Arc::new(AtomicBool::new(false));
    let detector = {
        let (cfg, stop) = (cfg.clone(), stop.clone());
        let det = tiny_yolo(&dir, 5);
        std::thread::spawn(move || {
            let ctx = context(&cfg).unwrap();
            run_detector_node(&ctx, &cfg, &det, &stop)
        })
    };
    let r = &cfg.ros;
    let ctx = context(&cfg).unwrap();
    let mut n = node(&ctx, "/", "image_player").unwrap();
    let rgb_topic = r.resolve(&r.topics.rgb);
    let p = advertise::<Image>(&mut n, &rgb_topic, sensor_qos()).unwrap();
    let sub = subscribe::<Detection2DArray>(&mut n, &r.resolve(&r.topics.detections), sensor_qos())
        .unwrap();
    let images: Vec<Image> = read_all(&input)
        .0
        .iter()
        .filter(|m| m.topic() == rgb_topic)
        .map(|m| instructnav_agent::io::ros::cdr::decode(&m.data).unwrap())
        .collect();
    assert!(images.len() > 10);
    let mut sent = Vec::new();
    let mut got = Vec::new();
    let t_end = std::time::Instant::now() + Duration::from_secs(20);
    let mut k = 0;
    while std::time::Instant::now() < t_end && got.len() < 5 {
        let mut img = images[k % images.len()].clone();
        img.header = Header::new(now_s(), "oakd_rgb_camera_optical_frame");
        sent.push(img.header.stamp);
        p.publish(img).unwrap();
        k += 1;
        std::thread::sleep(Duration::from_millis(100));
        while let Ok(Some((m, _))) = sub.take() {
            got.push(m);
        }
    }
    stop.store(true, Ordering::SeqCst);
    let stats = detector.join().unwrap().unwrap();
    assert!(
        got.len() >= 5,
        "{} detections messages for {} images; {stats:?}",
        got.len(),
        k
    );
    for m in &got {
        assert!(
            sent.contains(&m.header.stamp),
            "a detections stamp no image had"
        );
        assert_eq!(m.header.frame_id, "oakd_rgb_camera_optical_frame");
    }
    assert!(
        stats.images >= got.len() as u64 && stats.images_bad == 0,
        "{stats:?}"
    );
}
