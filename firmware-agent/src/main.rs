//! `instructnav`: the onboard agent's command line.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use instructnav_agent::config::AgentConfig;
use instructnav_agent::inspect::scenario::Scenario;
use instructnav_agent::Agent;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "instructnav",
    version,
    about = "InstructNav onboard instruction-navigation agent"
)]
struct Cli {
    /// Agent config (TOML); the compiled-in defaults when omitted.
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    /// Robot config (TOML), overriding the one the agent config names.
    #[arg(long, global = true)]
    robot: Option<PathBuf>,
    /// Log filter (tracing EnvFilter syntax), e.g. `info` or `instructnav_agent=debug`.
    #[arg(long, global = true, default_value = "warn")]
    log: String,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Inspection tools.
    Debug {
        #[command(subcommand)]
        what: DebugCmd,
    },
}

#[derive(Subcommand)]
enum DebugCmd {
    /// Value maps, waypoint and A* path of one decision on a hand-drawn scenario (JSON).
    ValueMaps {
        #[arg(long)]
        scenario: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
    /// Checks the configuration and prints the bytes of every arena `Agent::new` allocates.
    Memory,
    /// Runs the velocity smoother over a CSV of references (`t,v_ref,w_ref` at the control rate) and
    /// writes `t,v,w,solve_us,status`.
    Smooth {
        #[arg(long)]
        refs: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// `qp` (default: the configured QP) or `clamp` (Nav2-style per-axis limits).
        #[arg(long, default_value = "qp")]
        smoother: String,
    },
}

fn load_config(cli: &Cli) -> Result<AgentConfig> {
    Ok(match (&cli.config, &cli.robot) {
        (Some(a), r) => AgentConfig::load(a, r.as_deref())?,
        (None, Some(r)) => {
            let robot = std::fs::read_to_string(r)
                .with_context(|| format!("cannot read {}", r.display()))?;
            AgentConfig::from_strs(
                instructnav_agent::config::EMBEDDED_AGENT_TOML,
                std::path::Path::new("<embedded>/config/agent.toml"),
                &robot,
                r,
            )?
        }
        (None, None) => AgentConfig::embedded(),
    })
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_new(&cli.log).context("bad --log filter")?,
        )
        .with_writer(std::io::stderr)
        .init();
    match &cli.cmd {
        Cmd::Debug { what } => match what {
            DebugCmd::ValueMaps { scenario, out } => {
                let s = Scenario::load(scenario)?;
                let files = s.write(out)?;
                let o = &s.outcome;
                match o.waypoint {
                    Some(w) => println!(
                        "action {} | landmark {} | waypoint row {} col {} (x {:.2}, y {:.2}, value {:.3}) | path {} cells{}",
                        o.action,
                        if o.landmark_found { "observed" } else { "not observed (semantic map is 0)" },
                        w.row,
                        w.col,
                        w.x,
                        w.y,
                        w.value,
                        s.path().len(),
                        o.error.map(|e| format!(" | planner: {e}")).unwrap_or_default()
                    ),
                    None => println!("no navigable cell: no waypoint"),
                }
                println!("wrote {} files to {}", files.len(), out.display());
            }
            DebugCmd::Smooth {
                refs,
                out,
                smoother,
            } => {
                use instructnav_agent::control::qp::{QpParams, QpSmoother};
                use instructnav_agent::control::Limits;
                use instructnav_agent::inspect::smooth::{parse_refs, smooth_rows};
                let cfg = load_config(&cli)?;
                let text = std::fs::read_to_string(refs)
                    .with_context(|| format!("cannot read {}", refs.display()))?;
                let (rows, bad) = parse_refs(&text);
                for b in &bad {
                    eprintln!(
                        "{}:{}: bad input line: {}",
                        refs.display(),
                        b.line,
                        b.reason
                    );
                }
                let limits = Limits::from_robot(&cfg.robot);
                let c = &cfg.control;
                let mut qp = match smoother.as_str() {
                    "qp" => Some(QpSmoother::new(
                        QpParams {
                            horizon: c.horizon,
                            w_track_v: c.w_track_v as f64,
                            w_track_w: c.w_track_w as f64,
                            w_smooth_v: c.w_smooth_v as f64,
                            w_smooth_w: c.w_smooth_w as f64,
                            deadband_v: c.deadband_v,
                            deadband_w: c.deadband_w,
                        },
                        limits,
                    )?),
                    "clamp" => None,
                    other => anyhow::bail!("unknown --smoother `{other}` (expected qp or clamp)"),
                };
                let csv = smooth_rows(&rows, qp.as_mut(), &limits, c.horizon);
                std::fs::write(out, csv)
                    .with_context(|| format!("cannot write {}", out.display()))?;
                println!(
                    "{} rows ({} bad input lines) smoothed with {} for {} -> {}",
                    rows.len(),
                    bad.len(),
                    smoother,
                    cfg.robot_name,
                    out.display()
                );
            }
            DebugCmd::Memory => {
                let cfg = load_config(&cli)?;
                let agent = Agent::new(&cfg)?;
                println!(
                    "config OK: {} + {}\narenas:\n{}",
                    cfg.agent_file.display(),
                    cfg.robot_file.display(),
                    agent.memory_report()
                );
            }
        },
    }
    Ok(())
}
