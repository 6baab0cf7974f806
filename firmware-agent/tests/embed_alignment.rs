//! MiniLM in the loop: the heuristic planner aligns a goal word that no keyword or synonym table knows
//! ("dresser") to the observed `wardrobe`, and not to unrelated objects.
#![cfg(feature = "local-models")]

use instructnav_agent::dcon::parse::parse_dcon;
use instructnav_agent::dcon::planner::{HeuristicPlanner, Planner};
use instructnav_agent::dcon::prompt::DecisionRequest;
use instructnav_agent::dcon::NavAction;
use instructnav_models::embed::Embedder;
use std::cell::RefCell;
use std::rc::Rc;

fn req(observed: &[&str], instruction: &str) -> DecisionRequest {
    DecisionRequest {
        instruction: instruction.into(),
        previous: vec![],
        observed: observed.iter().map(|s| s.to_string()).collect(),
    }
}

#[test]
fn heuristic_with_minilm_aligns_unknown_words() {
    let e = Embedder::load(&Embedder::default_dir()).unwrap_or_else(|err| panic!("{err}"));
    let e = Rc::new(RefCell::new(e));
    let instruction = "Find the dresser.";
    let mut with = HeuristicPlanner::with_embedder(Some(e.clone()));
    with.reset(instruction);
    let a = parse_dcon(
        &with
            .answer(&req(&["toilet", "wardrobe"], instruction), "")
            .unwrap(),
    )
    .unwrap();
    assert_eq!(
        (a.action, a.landmark.as_deref()),
        (NavAction::Approach, Some("wardrobe")),
        "{a:?}"
    );
    let a = parse_dcon(
        &with
            .answer(&req(&["toilet", "bathtub"], instruction), "")
            .unwrap(),
    )
    .unwrap();
    assert_eq!(a.action, NavAction::Explore, "{a:?}");
    // Without the embedder the word is unknown: explore.
    let mut without = HeuristicPlanner::default();
    without.reset(instruction);
    let a = parse_dcon(
        &without
            .answer(&req(&["toilet", "wardrobe"], instruction), "")
            .unwrap(),
    )
    .unwrap();
    assert_eq!(a.action, NavAction::Explore);
}

/// The navigator aligns a model's landmark through the embedder too (an LLM may say "dresser").
#[test]
fn navigator_aligns_a_models_landmark_with_minilm() {
    use instructnav_agent::config::AgentConfig;
    use instructnav_agent::runtime::{Navigator, PendingDecision, Trigger};
    let e = Embedder::load(&Embedder::default_dir()).unwrap_or_else(|err| panic!("{err}"));
    let answer = r#"{"Reason": "r", "Action": "Approach", "Landmark": "dresser", "Flag": true}"#;
    let aligned = |embedder| {
        let agent = instructnav_agent::Agent::new(&AgentConfig::embedded()).unwrap();
        let mut nav = Navigator::new(agent);
        nav.embedder = embedder;
        nav.reset("t", "Find the dresser.", Default::default());
        let p = PendingDecision {
            trigger: Trigger::Start,
            step: 0,
            time_s: 0.0,
            request: req(&["toilet", "wardrobe"], "Find the dresser."),
            prompt: String::new(),
        };
        let who = ("llm".to_string(), false);
        nav.complete(p, Ok(answer.into()), 0.0, who, None)
            .aligned_landmark
            .clone()
    };
    assert_eq!(
        aligned(Some(Rc::new(RefCell::new(e)))).as_deref(),
        Some("wardrobe")
    );
    assert_eq!(
        aligned(None),
        None,
        "without the embedder no table knows dresser"
    );
}
