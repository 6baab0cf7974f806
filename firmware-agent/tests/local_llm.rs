//! The agent's LLM planner on the real local Gemma 3 270M (candle, CPU, offline): one DCoN decision
//! whose grammar-constrained answer parses, names a DCoN action and an allowed landmark.
#![cfg(feature = "local-models")]

use instructnav_agent::dcon::parse::parse_dcon;
use instructnav_agent::dcon::planner::{LlmPlanner, Planner};
use instructnav_agent::dcon::prompt::{DecisionRequest, Templates};
use std::path::Path;

#[test]
fn gemma_answers_a_dcon_request_that_parses() {
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/backends/gemma3-270m.toml");
    let backend = instructnav_models::build_backend(&cfg)
        .unwrap_or_else(|e| panic!("{e} (run models/fetch-weights to install Gemma 3 270M)"));
    let mut p = LlmPlanner::new(backend, "local");
    let req = DecisionRequest {
        instruction: "Find the sofa.".into(),
        previous: vec![],
        observed: vec!["chair".into(), "sofa".into(), "plant".into()],
    };
    p.reset(&req.instruction);
    let prompt = req.render(&Templates::default().dcon);
    let answer = p.answer(&req, &prompt).unwrap();
    let a = parse_dcon(&answer).unwrap_or_else(|e| panic!("{e}: {answer}"));
    if let Some(l) = &a.landmark {
        assert!(
            ["chair", "sofa", "plant", "doorway", ""].contains(&l.as_str()),
            "landmark {l:?} is not an allowed one: {answer}"
        );
    }
    eprintln!("gemma3-270m: {answer}");
}
