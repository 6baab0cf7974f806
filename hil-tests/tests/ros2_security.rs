//! DDS Security over real DDS: the agent node secured with an SROS2-style keystore made at test
//! time (`instructnav_agent::io::ros2::keystore`; nothing committed), RustDDS's builtin plugins
//! (PKI-DH authentication, signed governance and permissions, AES-GCM), and peers with and
//! without credentials.
//!
//! Like `ros2_loopback.rs`, these run inside a loopback-only network namespace
//! (`scripts/dds-tests`) and refuse to run outside one.
#![cfg(feature = "security")]

use instructnav_agent::config::AgentConfig;
use instructnav_agent::dcon::planner::HeuristicPlanner;
use instructnav_agent::io::ros::msgs::*;
use instructnav_agent::io::ros::permissions::{Grant, Role};
use instructnav_agent::io::ros::security::SecurityConfig;
use instructnav_agent::io::ros2::keystore::Keystore;
use instructnav_agent::io::ros2::{
    advertise, context, latched_qos, node, now_s, sensor_qos, NodeOptions2,
};
use instructnav_agent::runtime::Answerer;
use instructnav_hil_tests::dds::*;
use instructnav_hil_tests::*;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;

/// Keystores for one test: the deployment's, with the node's enclave (`/instructnav`), the
/// robot's (`/robot`: its sensors and instruction, reads cmd_vel) and a viewer's (`/viewer`: the
/// robot's grant but for publishing the instruction); a rogue one from another CA whose
/// `/robot` enclave grants everything the real robot's does; and a forged `/viewer` enclave: the
/// deployment's certificate and key, with permissions signed by another CA that grant the
/// instruction.
struct Keystores {
    _dir: Scratch,
    deployment: PathBuf,
    rogue: PathBuf,
    forged: PathBuf,
}

fn keystores(test: &str, cfg: &AgentConfig) -> Keystores {
    let dir = scratch(test);
    let r = &cfg.ros;
    let deployment = dir.join("keystore");
    let ks = Keystore::create(&deployment, 2).unwrap();
    ks.create_enclave(&Grant::for_role(Role::Node, "/instructnav", r), 2)
        .unwrap();
    ks.create_enclave(&Grant::for_role(Role::Robot, "/robot", r), 2)
        .unwrap();
    let mut viewer = Grant::for_role(Role::Robot, "/viewer", r);
    viewer.deny_publish(&r.resolve(&r.topics.instruction));
    ks.create_enclave(&viewer, 2).unwrap();
    let rogue = dir.join("rogue");
    Keystore::create(&rogue, 2)
        .unwrap()
        .create_enclave(&Grant::for_role(Role::Robot, "/robot", r), 2)
        .unwrap();
    // A forger: the deployment's identity for /viewer (so it authenticates), but permissions
    // (and the CA that checks them locally) of its own making that grant the instruction.
    let forged = dir.join("forged");
    let fk = Keystore::create(&forged, 2).unwrap();
    let fdir = fk
        .create_enclave(&Grant::for_role(Role::Robot, "/viewer", r), 2)
        .unwrap();
    for f in ["identity_ca.cert.pem", "cert.pem", "key.pem"] {
        std::fs::copy(deployment.join("enclaves/viewer").join(f), fdir.join(f)).unwrap();
    }
    Keystores {
        _dir: dir,
        deployment,
        rogue,
        forged,
    }
}

/// One test at a time: each runs a handful of secured participants, and on two cores three tests'
/// handshakes at once starve each other (a test's first `cmd_vel` then misses its 20 s).
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// `cfg` secured with `enclave` of `keystore` (enforced: missing files are an error).
fn secured(cfg: &AgentConfig, keystore: &Path, enclave: &str) -> AgentConfig {
    let mut c = cfg.clone();
    c.ros.security = SecurityConfig {
        enable: true,
        keystore: keystore.to_str().unwrap().into(),
        enclave: enclave.into(),
        ..Default::default()
    };
    c
}

fn heuristic() -> instructnav_agent::io::ros2::AnswererFactory {
    Box::new(|| Ok(Answerer::new(Box::new(HeuristicPlanner::default()))))
}

/// (a) Two secured participants with valid permissions: the robot's streams the fixture's
/// sensors and instruction, the node maps, decides and drives, and the robot reads `cmd_vel`.
#[test]
#[ignore = "DDS: run inside a loopback-only network namespace via scripts/dds-tests"]
fn secured_participants_exchange_sensor_data_and_cmd_vel() {
    require_loopback_namespace();
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let input = fixture("objnav-000.mcap");
    let cfg = fixture_node_config(&input, 50, 2.0);
    let ks = keystores("security-a", &cfg);
    let node_cfg = secured(&cfg, &ks.deployment, "/instructnav");
    let robot_cfg = secured(&cfg, &ks.deployment, "/robot");
    let played = play_fixture_into_node(&node_cfg, &robot_cfg, &input, 10.0, heuristic(), |s| {
        NodeOptions2::new(None, s)
    });
    let during = played.during(&cfg);
    let moving = during
        .iter()
        .filter(|(_, c)| c.linear.x.abs() > 0.01)
        .count();
    eprintln!(
        "secured: {} cmd_vel while playing ({moving} moving), {} decisions, {} frames observed, node cmd_vel gap max {:.0} ms",
        during.len(),
        played.decisions.len(),
        played.report.frames_observed,
        played.timings.cmd_gap_ms.summary().max
    );
    assert!(
        during.len() >= 120,
        "{} commands while playing",
        during.len()
    );
    assert!(
        moving > 0,
        "the secured node never drove: {:?}",
        played.report
    );
    assert!(played.report.frames_observed >= 50, "{:?}", played.report);
    assert!(
        !played.decisions.is_empty(),
        "no decision reached the robot"
    );
    let gap = longest_gap(&during);
    assert!(gap < 1.0, "longest gap between commands {gap:.3} s");
}

/// A peer configured by `cfg` that plays 8 s of `input` from `t_play0` and listens for the
/// node's outputs until 2 s after; on its own thread. Returns the commands and decisions it heard.
fn intruder(
    cfg: AgentConfig,
    name: &'static str,
    input: PathBuf,
    t_play0: f64,
) -> std::thread::JoinHandle<(usize, usize)> {
    std::thread::spawn(move || {
        let ctx = context(&cfg).unwrap();
        let mut n = node(&ctx, "/", name).unwrap();
        let mut listener = Listener::new(&mut n, &cfg).unwrap();
        let player = Player::new(&mut n, &cfg).unwrap();
        player.play(&input, 8.0, t_play0, || listener.drain());
        listener.listen(2.0);
        (listener.cmds.len(), listener.decisions.len())
    })
}

/// The trusted robot's listener (`/robot`) for `seconds`, and then on (the node still runs)
/// until a second of commands has arrived, at most 30 s more: what the node published. Secured
/// discovery and key exchange with the node took longer than the intruders' 12 s once in CI on
/// two busy cores (0 commands; the test passed alone and in three full runs after), so the
/// first command may come late; a node that never answers still fails.
fn trusted_listen(cfg: &AgentConfig, seconds: f64) -> Listener {
    let ctx = context(cfg).unwrap();
    let mut n = node(&ctx, "/", "robot").unwrap();
    let mut robot = Listener::new(&mut n, cfg).unwrap();
    robot.listen(seconds);
    let t_end = now_s() + 30.0;
    while robot.cmds.len() < 20 && now_s() < t_end {
        robot.listen(0.1);
    }
    robot
}

/// Checks the node was alive (zero commands while it waits for a camera it never gets) and was
/// never driven.
fn assert_alive_and_still(robot: &Listener) {
    // A second of commands: secured discovery and key exchange take from under one to several
    // seconds on two busy cores, so the listener's first command comes that much later.
    assert!(
        robot.cmds.len() >= 20,
        "the trusted robot got {} commands",
        robot.cmds.len()
    );
    assert!(
        robot
            .cmds
            .iter()
            .all(|(_, c)| c.linear.x == 0.0 && c.angular.z == 0.0),
        "the node moved"
    );
    assert!(robot.decisions.is_empty(), "{:?}", robot.decisions);
}

/// (b) Participants without valid credentials — none at all, a full robot grant from another
/// CA, or the deployment's own `/viewer` identity with permissions it signed itself (its stack
/// accepts them; the node checks them against the deployment's CA) — stream the sensors and an
/// instruction and listen for `cmd_vel`: the node never sees them (no frame, no pose, no
/// decision, not one moving command to the trusted robot) and they hear nothing.
#[test]
#[ignore = "DDS: run inside a loopback-only network namespace via scripts/dds-tests"]
fn participants_without_credentials_cannot_drive_or_listen() {
    require_loopback_namespace();
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let input = fixture("objnav-000.mcap");
    let cfg = fixture_node_config(&input, 51, 2.0);
    let ks = keystores("security-b", &cfg);
    let (agent, stop) = spawn_node(
        &secured(&cfg, &ks.deployment, "/instructnav"),
        heuristic(),
        |s| NodeOptions2::new(None, s),
    );
    let t_play0 = now_s() + 1.5;
    let open = intruder(cfg.clone(), "unsecured_intruder", input.clone(), t_play0);
    let rogue = intruder(
        secured(&cfg, &ks.rogue, "/robot"),
        "rogue_ca_intruder",
        input.clone(),
        t_play0,
    );
    let forger = intruder(
        secured(&cfg, &ks.forged, "/viewer"),
        "forged_permissions_intruder",
        input.clone(),
        t_play0,
    );
    let robot = trusted_listen(&secured(&cfg, &ks.deployment, "/robot"), 12.0);
    let (open, rogue, forger) = (
        open.join().unwrap(),
        rogue.join().unwrap(),
        forger.join().unwrap(),
    );
    stop.store(true, Ordering::SeqCst);
    let (report, _) = agent.join().unwrap().unwrap();
    eprintln!(
        "unsecured, rogue-CA and forged-permissions intruders: the node saw {} frames, {} poses, {} decisions; the trusted robot got {} cmd_vel; the intruders heard (cmd_vel, decisions) {open:?}, {rogue:?}, {forger:?}",
        report.ingest.frames,
        report.ingest.poses,
        report.decisions,
        robot.cmds.len(),
    );
    assert_alive_and_still(&robot);
    assert_eq!(report.ingest.frames + report.ingest.poses, 0, "{report:?}");
    assert_eq!(report.decisions, 0);
    assert_eq!(open, (0, 0), "the unsecured intruder heard the node");
    assert_eq!(rogue, (0, 0), "the rogue-CA intruder heard the node");
    assert_eq!(
        forger,
        (0, 0),
        "the intruder with forged permissions heard the node"
    );
}

/// (c) A participant with a valid identity whose permissions deny publishing the instruction
/// topic: its instruction writer is refused, what it may do (publish odometry, read `cmd_vel`)
/// works, and the node gets no instruction from it.
#[test]
#[ignore = "DDS: run inside a loopback-only network namespace via scripts/dds-tests"]
fn a_participant_denied_the_instruction_topic_is_refused() {
    require_loopback_namespace();
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let input = fixture("objnav-000.mcap");
    let cfg = fixture_node_config(&input, 52, 2.0);
    let ks = keystores("security-c", &cfg);
    let (agent, stop) = spawn_node(
        &secured(&cfg, &ks.deployment, "/instructnav"),
        heuristic(),
        |s| NodeOptions2::new(None, s),
    );
    let viewer_cfg = secured(&cfg, &ks.deployment, "/viewer");
    let ctx = context(&viewer_cfg).unwrap();
    let mut n = node(&ctx, "/", "viewer").unwrap();
    let r = &cfg.ros;
    let refused = advertise::<StringMsg>(&mut n, &r.resolve(&r.topics.instruction), latched_qos())
        .err()
        .expect("the viewer may not publish the instruction")
        .to_string();
    eprintln!("the viewer's instruction writer: {refused}");
    assert!(
        refused.contains("security") && refused.contains("instruction"),
        "{refused}"
    );
    // What its grant allows still works: it publishes odometry and reads the node's cmd_vel.
    let odom = advertise::<Odometry>(&mut n, &r.resolve(&r.topics.odom), sensor_qos()).unwrap();
    let mut viewer = Listener::new(&mut n, &viewer_cfg).unwrap();
    let t_end = now_s() + 8.0;
    while now_s() < t_end {
        let mut o = Odometry {
            header: Header::new(now_s(), &r.odom_frame),
            child_frame_id: r.base_frame.clone(),
            ..Default::default()
        };
        o.pose.pose.orientation.w = 1.0;
        odom.publish(o).unwrap();
        viewer.listen(0.05);
    }
    stop.store(true, Ordering::SeqCst);
    let (report, _) = agent.join().unwrap().unwrap();
    eprintln!(
        "viewer: {} cmd_vel read; the node took {} poses from it, {} decisions",
        viewer.cmds.len(),
        report.ingest.poses,
        report.decisions
    );
    assert_alive_and_still(&viewer);
    assert!(report.ingest.poses >= 20, "{report:?}");
    assert_eq!(report.decisions, 0, "{report:?}");
}
