//! `instructnav bench`: plans of suites × planners × intuition sources × ablations × perception ×
//! seeds, run in parallel, sharded and restartable (`run`), merged into the paper's tables with
//! intervals and paired tests (`report`). See `docs/bench.md`.

pub mod html;
pub mod plan;
pub mod plots;
pub mod report;
pub mod results;
pub mod run;
pub mod stats;

use anyhow::Result;
use clap::Subcommand;
use instructnav_agent::config::AgentConfig;
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum BenchCmd {
    /// Runs a plan (bench/*.toml): one JSON line per episode in OUT/results.jsonl (a shard:
    /// results-I-of-N.jsonl), appended as each finishes, and OUT/*.run.json with the wall time,
    /// episodes per hour, peak RSS and the models loaded.
    Run {
        #[arg(long)]
        plan: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Episodes in parallel (default: the core count).
        #[arg(long)]
        jobs: Option<usize>,
        /// This process's share of the plan, `I/N`; else from SLURM_ARRAY_TASK_ID /
        /// SLURM_ARRAY_TASK_COUNT or JOB_COMPLETION_INDEX / INSTRUCTNAV_SHARDS when set.
        #[arg(long)]
        shard: Option<String>,
        /// Continue a run: episodes already in the results file are not run again.
        #[arg(long)]
        resume: bool,
    },
    /// Merges the results of one or more runs or shards and writes REPORT/report.md, table.csv
    /// and details.csv.
    Report {
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        #[arg(long)]
        out: PathBuf,
    },
}

/// `instructnav bench ...`; `agent_cfg` loads the agent config (with `--config` / `--prompts`).
pub fn bench_cmd(what: &BenchCmd, agent_cfg: impl Fn() -> Result<AgentConfig>) -> Result<()> {
    match what {
        BenchCmd::Run {
            plan,
            out,
            jobs,
            shard,
            resume,
        } => {
            let plan = plan::Plan::load(plan)?;
            let shard = plan::Shard::pick(shard.as_deref(), |k| std::env::var(k).ok())?;
            let mut sim = crate::cli::sim::load_sim_config(plan.sim_config.as_deref())?;
            if let Some(hz) = plan.camera_hz {
                crate::cli::sim::set_camera_hz(&mut sim, hz)?;
            }
            let jobs =
                jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            let opts = run::RunOptions {
                out: out.clone(),
                jobs: jobs.max(1),
                shard,
                resume: *resume,
            };
            run::bench_run(&plan, &agent_cfg()?, &sim, &opts)
        }
        BenchCmd::Report { dirs, out } => report::bench_report(dirs, out),
    }
}
