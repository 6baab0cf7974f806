//! The robot runs what the simulator measures: replay drives the same runtime as the simulator
//! (look-around, view capture, intuition given the DCoN step, bump and stall handling).
//!
//! A continuous-robot episode of the agent itself is recorded from the simulator with RGB (its
//! recorded robot turns in place at the start, as the agent's look-around does); replaying it,
//! the replayed agent's own look-around measures that turn, keeps a view per 30° and asks a vision
//! model behind a real HTTP server on 127.0.0.1 given the DCoN step. A recording whose robot does
//! not turn in place (the shortest-path fixture) ends the look-around as held, records it, and the
//! decisions go ahead.

use instructnav_agent::config::AgentConfig;
use instructnav_agent::dcon::planner::HeuristicPlanner;
use instructnav_agent::intuition::IntuitionModel;
use instructnav_agent::io::mcap::bag::BagWriter;
use instructnav_agent::io::mcap::replay::{replay, ReplayOptions};
use instructnav_agent::io::sim::export::SimRecorder;
use instructnav_agent::io::sim::policy::{Ablation, AgentPolicy, IntuitionSource, MapPictures};
use instructnav_agent::runtime::Answerer;
use instructnav_hil_tests::*;
use instructnav_sim::policy::RobotMode;
use instructnav_sim::runner::{run_episode, HouseCache};
use instructnav_sim::{SimConfig, Suite};
use std::path::Path;

/// One objnav-mini episode of the heuristic agent on the continuous robot (at most `seconds`),
/// recorded with RGB at 10 Hz.
fn record_agent_episode(file: &Path, seconds: f32) {
    let mut cfg = SimConfig::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/sim/small.toml"
    )))
    .unwrap();
    cfg.robot.max_seconds = seconds;
    let suite = Suite::generate("objnav-mini", 2024, &cfg).unwrap();
    let ep = &suite.episodes[0];
    let mut cache = HouseCache::default();
    let (house, scene) = cache.get(ep.house_seed, &suite, &cfg);
    let agent_cfg = instructnav_agent::io::sim::agent_config_for(&cfg, &AgentConfig::embedded());
    let mut policy = AgentPolicy::new(
        &agent_cfg,
        Box::new(HeuristicPlanner::default()),
        IntuitionSource::None,
        Ablation::default(),
        MapPictures::None,
        None,
    )
    .unwrap();
    let mut rec = SimRecorder::new(BagWriter::create(file).unwrap(), &agent_cfg, &cfg, house);
    run_episode(
        ep,
        house,
        scene,
        &mut policy,
        RobotMode::Continuous,
        &cfg,
        &mut rec,
    )
    .unwrap();
    rec.finish().unwrap();
}

fn direction_1(_: &str) -> String {
    "Thinking process: the doorway is to the left.\nJudgement: Direction 1".into()
}

#[test]
fn replay_looks_around_and_asks_the_vision_model_with_the_dcon_step() {
    let dir = scratch("runtime-vision");
    let input = dir.join("agent.mcap");
    record_agent_episode(&input, 25.0);
    let vision = VisionServer::start(&dir.join("vision"), direction_1);
    let cfg = config_for(&input);
    let mut answerer = Answerer::new(Box::new(HeuristicPlanner::default()));
    answerer.intuition = Some(IntuitionModel::new(
        instructnav_models::build_backend(&vision.backend).unwrap(),
    ));
    let out = dir.join("out.mcap");
    let s = replay(&cfg, &input, &out, &mut answerer, ReplayOptions::default()).unwrap();
    let looks = &s.session.runtime.looks;
    assert!(!looks.is_empty(), "{s:?}");
    let first = serde_json::to_value(&looks[0]).unwrap();
    assert_eq!(first["end"], "complete", "{first}");
    assert_eq!(first["views"], 12, "{first}");
    assert!(s.session.decisions >= 1);
    // The model saw six 160 x 120 views tiled 3 x 2, and the DCoN step of the decision.
    let seen = vision.seen.lock().unwrap();
    assert!(!seen.is_empty(), "the vision model was asked");
    for (size, prompt) in seen.iter() {
        assert_eq!(*size, (480, 240));
        assert!(prompt.contains("The robot's current step: "), "{prompt}");
    }
    let d = decisions(&out);
    assert!(
        d.iter().any(|r| r["intuition_yaw"].is_number()
            && r["intuition"]["answers"][0]
                .as_str()
                .is_some_and(|a| a.ends_with("Direction 1"))),
        "{d:?}"
    );
}

#[test]
fn a_recording_that_does_not_turn_ends_the_look_around_as_held() {
    let dir = scratch("runtime-held");
    let out = dir.join("out.mcap");
    let s = replay_heuristic(&fixture("objnav-000.mcap"), &out);
    let looks = serde_json::to_value(&s.session.runtime.looks).unwrap();
    assert_eq!(looks[0]["end"], "held", "{looks}");
    assert!(
        s.session.decisions >= 1,
        "decisions go ahead after the cut look-around"
    );
    // The cut came about 2 s after the turn began (the held test), well before the timeout.
    let dt = looks[0]["end_s"].as_f64().unwrap() - looks[0]["start_s"].as_f64().unwrap();
    assert!((2.0..4.0).contains(&dt), "{looks}");
}
