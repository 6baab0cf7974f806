//! The planner behind `--dcon` for every command that runs the agent, and the robot's answerer
//! (`run`, `replay`: the planner with the intuition model behind `--intuition`).

use anyhow::{Context, Result};
use instructnav_agent::dcon::planner::{HeuristicPlanner, OraclePlanner, Planner, SharedEmbedder};
use instructnav_agent::runtime::Answerer;
use instructnav_models::TextBackend;
use std::path::{Path, PathBuf};

/// The planners `--dcon` names.
pub const DCON: [&str; 6] = [
    "heuristic",
    "oracle",
    "expert",
    "local",
    "remote",
    "cassette",
];
/// The intuition sources `sim run --intuition` names (`oracle` only in the simulator).
#[cfg(feature = "sim")]
pub const INTUITION_SOURCES: [&str; 5] = ["none", "oracle", "local", "remote", "cassette"];
/// The planner kinds and intuition sources that need a backend file.
pub const MODEL_KINDS: [&str; 3] = ["local", "remote", "cassette"];

/// The planner and intuition model of `run` and `replay`.
#[derive(clap::Args, Clone)]
pub struct PlannerArgs {
    /// Planner: heuristic, local, remote or cassette (the last three need --backend).
    #[arg(long, default_value = "heuristic")]
    pub dcon: String,
    /// Backend config for --dcon local / remote / cassette (config/backends/*.toml).
    #[arg(long)]
    pub backend: Option<PathBuf>,
    /// Sentence-embedding model directory for the heuristic planner and landmark alignment.
    #[arg(long)]
    pub embedder: Option<PathBuf>,
    /// The intuition map's source: none, or a multimodal model (local, remote or cassette, from
    /// --intuition-backend) that picks one of the look-around's views given the DCoN step.
    #[arg(long, default_value = "none")]
    pub intuition: String,
    /// Backend config for --intuition local / remote / cassette (a vision model).
    #[arg(long)]
    pub intuition_backend: Option<PathBuf>,
    /// How many of the look-around's 12 views the intuition model sees: 4, 6 or 12.
    #[arg(long, default_value_t = instructnav_agent::intuition::DEFAULT_SHOWN)]
    pub intuition_views: usize,
}

impl PlannerArgs {
    /// Views shown to the intuition model, when there is one.
    pub fn views(&self) -> Option<usize> {
        (self.intuition != "none").then_some(self.intuition_views)
    }

    /// Checks the options without loading anything (before a node starts its threads).
    pub fn check(&self) -> Result<()> {
        if self.dcon == "oracle" || self.dcon == "expert" {
            anyhow::bail!(
                "--dcon {} needs the simulator's ground truth; the robot and recordings have none",
                self.dcon
            );
        }
        match self.intuition.as_str() {
            "none" => {}
            s if MODEL_KINDS.contains(&s) => {
                if self.intuition_backend.is_none() {
                    anyhow::bail!(
                        "--intuition {} needs --intuition-backend FILE.toml",
                        self.intuition
                    );
                }
                instructnav_agent::intuition::ViewSet::new(self.intuition_views)
                    .map_err(anyhow::Error::msg)?;
            }
            "oracle" => anyhow::bail!(
                "--intuition oracle needs the simulator's ground truth; the robot and recordings have none"
            ),
            other => anyhow::bail!(
                "unknown --intuition `{other}` (expected none, local, remote or cassette)"
            ),
        }
        Ok(())
    }

    /// The planner, the intuition model and the embedder, loaded.
    pub fn answerer(&self) -> Result<Answerer> {
        self.check()?;
        let (planner, embedder) = build_planner(
            &self.dcon,
            self.backend.as_deref(),
            self.embedder.as_deref(),
            &Fresh,
        )?;
        let mut a = Answerer::new(planner);
        a.embedder = embedder;
        if let Some(file) = self
            .intuition_backend
            .as_deref()
            .filter(|_| self.intuition != "none")
        {
            let b = instructnav_models::build_backend(file)?;
            a.intuition = Some(instructnav_agent::intuition::IntuitionModel::new(b));
        }
        Ok(a)
    }
}

/// Where the models behind the options come from: loaded afresh ([`Fresh`], one command, one
/// agent), or shared by the threads of a bench (`bench run`'s worker loader: one local model per
/// process, a bounded pool of clients per remote endpoint, token meters per worker).
pub trait Loader {
    /// The backend a `config/backends/*.toml` file describes.
    fn backend(&self, file: &Path) -> Result<Box<dyn TextBackend>>;
    /// The sentence-embedding model in `dir`.
    fn embedder(&self, dir: &Path) -> Result<SharedEmbedder>;
}

/// Every call loads its model.
pub struct Fresh;

impl Loader for Fresh {
    fn backend(&self, file: &Path) -> Result<Box<dyn TextBackend>> {
        Ok(instructnav_models::build_backend(file)?)
    }
    fn embedder(&self, dir: &Path) -> Result<SharedEmbedder> {
        load_embedder(dir)
    }
}

/// The MiniLM embedder in `dir`.
#[cfg(feature = "local-models")]
pub fn load_embedder(dir: &Path) -> Result<SharedEmbedder> {
    let e = instructnav_models::embed::Embedder::load(dir)?;
    Ok(std::rc::Rc::new(std::cell::RefCell::new(e)))
}

#[cfg(not(feature = "local-models"))]
pub fn load_embedder(dir: &Path) -> Result<SharedEmbedder> {
    anyhow::bail!(
        "--embedder {}: this build has no local models (rebuild with the `local-models` feature); \
         leave --embedder out to align labels by exact match and the synonym table",
        dir.display()
    )
}

/// The planner for `--dcon` (and the embedder it and alignment share, when given).
pub fn build_planner(
    dcon: &str,
    backend: Option<&Path>,
    embedder: Option<&Path>,
    loader: &dyn Loader,
) -> Result<(Box<dyn Planner>, Option<SharedEmbedder>)> {
    let embedder = match embedder {
        Some(dir) => Some(loader.embedder(dir)?),
        None => None,
    };
    let planner: Box<dyn Planner> = match dcon {
        "heuristic" => Box::new(HeuristicPlanner::with_embedder(embedder.clone())),
        "oracle" => Box::new(OraclePlanner::default()),
        "expert" => Box::new(instructnav_agent::dcon::expert::ExpertPlanner::default()),
        d if MODEL_KINDS.contains(&d) => {
            let file = backend.with_context(|| format!("--dcon {dcon} needs --backend FILE.toml (see config/backends/; local: gemma3-270m.toml)"))?;
            let b = loader.backend(file)?;
            Box::new(instructnav_agent::dcon::planner::LlmPlanner::new(b, dcon))
        }
        other => anyhow::bail!(
            "unknown --dcon `{other}` (expected one of {})",
            DCON.join(", ")
        ),
    };
    Ok((planner, embedder))
}
