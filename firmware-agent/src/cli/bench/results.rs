//! The results file: one JSON line per episode, everything a report needs (the cell's columns, the
//! episode's metrics, its decisions' counts and latencies, tokens and cost), so reports need
//! nothing but the files.

use super::plan::{Cell, Plan};
use crate::cli::sim::{DecisionTally, RunnablePolicy};
use anyhow::{Context, Result};
use instructnav_models::pool::Usage;
use instructnav_sim::detector::PerceptionMode;
use instructnav_sim::metrics::EpisodeResult;
use instructnav_sim::policy::RobotMode;
use instructnav_sim::EpisodeKind;
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeLine {
    /// The report layout the plan asked for.
    pub table: String,
    pub cell: String,
    /// The row label within its suite ([`Cell::row`]).
    pub row: String,
    pub suite: String,
    pub task: EpisodeKind,
    pub seed: u64,
    pub planner: String,
    pub intuition: String,
    pub without: Vec<String>,
    /// What the agent perceived (`gt` or `detector`).
    pub perception: PerceptionMode,
    pub robot: RobotMode,
    /// Reads simulator state: an upper bound, not a result.
    pub privileged: bool,
    pub episode: String,
    pub success: bool,
    pub spl: f32,
    pub soft_spl: f32,
    pub ne: f32,
    pub tl: f32,
    pub osr: bool,
    pub ndtw: Option<f32>,
    pub sdtw: Option<f32>,
    pub steps: usize,
    pub collisions: u32,
    pub failure: Option<String>,
    pub decisions: usize,
    pub fallbacks: usize,
    pub parse_failures: usize,
    /// Wall-clock latency of each decision, ms (not deterministic).
    pub latency_ms: Vec<f64>,
    pub requests: u64,
    pub prompt_tokens: u64,
    pub completion_tokens: u64,
    pub backend_errors: u64,
    /// From the backend files' `[price]`; `None` when no backend of the cell has one.
    pub cost_usd: Option<f64>,
    /// Wall-clock time of the episode, s (not deterministic).
    pub wall_s: f64,
}

impl EpisodeLine {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        plan: &Plan,
        cell: &Cell,
        policy: &dyn RunnablePolicy,
        r: &EpisodeResult,
        tally: DecisionTally,
        usage: Usage,
        cost_usd: Option<f64>,
        wall_s: f64,
    ) -> Self {
        EpisodeLine {
            table: plan.table.clone(),
            cell: cell.id.clone(),
            row: cell.row(),
            suite: cell.suite.clone(),
            task: r.kind,
            seed: cell.seed,
            planner: cell.planner.name.clone(),
            intuition: cell.intuition.name.clone(),
            without: cell.without.clone(),
            perception: r.perception,
            robot: cell.robot,
            privileged: policy.privileged(),
            episode: r.id.clone(),
            success: r.success,
            spl: r.spl,
            soft_spl: r.soft_spl,
            ne: r.ne,
            tl: r.tl,
            osr: r.osr,
            ndtw: r.ndtw,
            sdtw: r.sdtw,
            steps: r.steps,
            collisions: r.collisions,
            failure: r.failure.map(|f| f.name().to_string()),
            decisions: tally.decisions,
            fallbacks: tally.fallbacks,
            parse_failures: tally.parse_failures,
            latency_ms: tally.latency_ms,
            requests: usage.requests,
            prompt_tokens: usage.prompt_tokens,
            completion_tokens: usage.completion_tokens,
            backend_errors: usage.errors,
            cost_usd,
            wall_s,
        }
    }
}

/// A results file as read: the good lines with their numbers, and one message per bad line (file
/// and line number).
#[derive(Debug, Default)]
pub struct ReadResults {
    pub lines: Vec<(usize, EpisodeLine)>,
    pub bad: Vec<String>,
}

/// Reads `file`; a corrupt or cut line is reported by number and the rest is kept.
pub fn read_results(file: &Path) -> Result<ReadResults> {
    let text = std::fs::read_to_string(file)
        .with_context(|| format!("cannot read results {}", file.display()))?;
    let mut out = ReadResults::default();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<EpisodeLine>(line) {
            Ok(l) => out.lines.push((i + 1, l)),
            Err(e) => out.bad.push(format!(
                "{} line {}: not an episode result: {e}",
                file.display(),
                i + 1
            )),
        }
    }
    Ok(out)
}
