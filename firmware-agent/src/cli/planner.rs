//! The planner behind `--dcon` for every command that runs the agent.

use anyhow::{Context, Result};
use instructnav_agent::dcon::planner::{HeuristicPlanner, OraclePlanner, Planner, SharedEmbedder};
use std::path::Path;

/// The planner for `--dcon` (and the embedder it and alignment share, when given).
pub fn build_planner(
    dcon: &str,
    backend: Option<&Path>,
    embedder: Option<&Path>,
) -> Result<(Box<dyn Planner>, Option<SharedEmbedder>)> {
    let embedder = match embedder {
        Some(dir) => Some(std::rc::Rc::new(std::cell::RefCell::new(
            instructnav_models::embed::Embedder::load(dir)?,
        ))),
        None => None,
    };
    let planner: Box<dyn Planner> = match dcon {
        "heuristic" => Box::new(HeuristicPlanner::with_embedder(embedder.clone())),
        "oracle" => Box::new(OraclePlanner::default()),
        "remote" | "cassette" | "local" => {
            let file = backend.with_context(|| format!("--dcon {dcon} needs --backend FILE.toml (see config/backends/; local: gemma3-270m.toml)"))?;
            let b = instructnav_models::build_backend(file)?;
            Box::new(instructnav_agent::dcon::planner::LlmPlanner::new(b, dcon))
        }
        other => anyhow::bail!(
            "unknown --dcon `{other}` (expected heuristic, oracle, remote, cassette or local)"
        ),
    };
    Ok((planner, embedder))
}
