//! The agent planning through the remote backend, closed loop in the simulator: a real HTTP server
//! on 127.0.0.1 speaks the OpenAI chat-completions wire format and answers each DCoN prompt (the
//! heuristic planner's logic reads the prompt's instruction and observed objects, standing in for a
//! model; every 5th answer is unparsable prose, to exercise the re-ask). The run is recorded to a
//! cassette, then replayed with no server at all: the decisions must be identical.
//!
//! (Here rather than in the agent's own tests: the agent no longer dev-depends on this crate.)

use instructnav_agent::config::AgentConfig;
use instructnav_agent::dcon::planner::LlmPlanner;
use instructnav_agent::io::sim::policy::{Ablation, AgentPolicy, IntuitionSource, MapPictures};
use instructnav_hil_tests::{scratch, HeuristicLlmServer};
use instructnav_sim::policy::RobotMode;
use instructnav_sim::runner::{run_episode, HouseCache};
use instructnav_sim::{SimConfig, Suite};
use std::path::Path;

/// objnav-mini on the discrete robot with the planner behind `backend`; the decisions (latency and
/// planner name left out) one per line.
fn run(backend: &Path) -> String {
    let cfg = SimConfig::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/sim/small.toml"
    )))
    .unwrap();
    let suite = Suite::generate("objnav-mini", 2024, &cfg).unwrap();
    let agent_cfg = instructnav_agent::io::sim::agent_config_for(&cfg, &AgentConfig::embedded());
    let planner = LlmPlanner::new(instructnav_models::build_backend(backend).unwrap(), "llm");
    let mut policy = AgentPolicy::new(
        &agent_cfg,
        Box::new(planner),
        IntuitionSource::None,
        Ablation::default(),
        MapPictures::None,
        None,
    )
    .unwrap();
    let mut cache = HouseCache::default();
    for ep in &suite.episodes {
        let (house, scene) = cache.get(ep.house_seed, &suite, &cfg);
        run_episode(
            ep,
            house,
            scene,
            &mut policy,
            RobotMode::Discrete,
            &cfg,
            &mut (),
        )
        .unwrap();
    }
    policy
        .records_mut()
        .iter()
        .map(|r| {
            let mut v = serde_json::to_value(r).unwrap();
            let o = v.as_object_mut().unwrap();
            o.remove("latency_ms");
            o.remove("planner");
            v.to_string()
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn remote_planning_records_a_cassette_that_replays_identically() {
    let dir = scratch("remote-loop");
    let server = HeuristicLlmServer::start_with(Some(5));
    let base = server.base_url.clone();
    let remote = dir.join("remote.toml");
    std::fs::write(&remote, format!("kind = \"remote\"\nrecord = \"run.jsonl\"\n[remote]\nflavour = \"openai\"\nbase_url = \"{base}\"\nmodel = \"heuristic-behind-http\"\ntimeout_s = 10.0\n")).unwrap();
    let live = run(&remote);
    let served = server.stop();
    assert!(served >= 3, "the server answered {served} requests");
    assert!(live.lines().count() >= 3, "{live}");
    let cassette = dir.join("cassette.toml");
    std::fs::write(&cassette, "kind = \"cassette\"\ncassette = \"run.jsonl\"\n").unwrap();
    let replayed = run(&cassette);
    assert_eq!(
        live, replayed,
        "the cassette replay differs from the live run"
    );
    // The unparsable answers were re-asked, so no decision fell back for a parse error.
    assert!(!live.contains("unparsable answer"), "{live}");
}
