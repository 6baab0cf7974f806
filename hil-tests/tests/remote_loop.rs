//! The agent planning through the remote backend, closed loop in the simulator: a real HTTP server
//! on 127.0.0.1 speaks the OpenAI chat-completions wire format and answers each DCoN prompt (the
//! heuristic planner's logic reads the prompt's instruction and observed objects, standing in for a
//! model; every 5th answer is unparsable prose, to exercise the re-ask). The run is recorded to a
//! cassette, then replayed with no server at all: the decisions must be identical.
//!
//! (Here rather than in the agent's own tests: the agent no longer dev-depends on this crate.)

use instructnav_agent::dcon::planner::LlmPlanner;
use instructnav_hil_tests::{objnav_mini_with, scratch, HeuristicLlmServer};
use std::path::Path;

/// objnav-mini on the discrete robot with the planner behind `backend`; the decisions (latency and
/// planner name left out) one per line.
fn run(backend: &Path) -> String {
    let planner = LlmPlanner::new(instructnav_models::build_backend(backend).unwrap(), "llm");
    let mut policy = objnav_mini_with(Box::new(planner), None);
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
