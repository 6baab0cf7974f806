//! `instructnav`: the onboard agent's command line.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use instructnav_agent::config::AgentConfig;
use instructnav_agent::inspect::scenario::Scenario;
use instructnav_agent::Agent;
use std::path::PathBuf;

mod cli;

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
    /// Log filter (tracing EnvFilter syntax), e.g. `info` or `instructnav_agent=debug`. RustDDS
    /// warns about every datagram over 1500 bytes (each camera frame), so its sender is quiet by
    /// default.
    #[arg(
        long,
        global = true,
        default_value = "warn,rustdds::network::udp_sender=error"
    )]
    log: String,
    /// Prompt templates: DIR/dcon.txt and DIR/intuition.txt (each optional; the shipped
    /// `prompts/` otherwise). A file without its placeholders is an error naming it.
    #[arg(long, global = true)]
    prompts: Option<PathBuf>,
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
    /// Drives the robot over ROS 2 (no ROS installation needed): subscribes to the robot file's
    /// sensor topics, publishes cmd_vel at 20 Hz, value maps, paths and decisions. Ctrl-C stops
    /// the robot and exits.
    Run {
        /// Robot file: topics, namespace, domain id, camera, limits.
        #[arg(long)]
        robot: Option<PathBuf>,
        /// The instruction; otherwise the node waits for one on the instruction topic.
        #[arg(long)]
        instruction: Option<String>,
        #[command(flatten)]
        planner: cli::planner::PlannerArgs,
        /// Record inputs and outputs to this MCAP (replayable with `instructnav replay`).
        #[arg(long)]
        record: Option<PathBuf>,
        /// Stop after this many seconds (unattended tests).
        #[arg(long)]
        duration_s: Option<f64>,
    },
    /// Runs the agent open-loop on a recorded MCAP stream, writing its outputs to another MCAP.
    Replay {
        /// Input recording (ROS 2 MCAP: `ros2 bag record -s mcap`, `sim run --record`, `run --record`).
        input: PathBuf,
        /// Output MCAP: cmd_vel, decisions, value maps, paths.
        #[arg(long)]
        out: PathBuf,
        /// Robot file: topics, camera, limits (config/robots/turtlebot4.toml when omitted).
        #[arg(long)]
        robot: Option<PathBuf>,
        /// The instruction; taken from the recording's instruction topic when omitted.
        #[arg(long)]
        instruction: Option<String>,
        #[command(flatten)]
        planner: cli::planner::PlannerArgs,
        /// `max` (as fast as possible) or a factor of the recorded clock (1.0 = real time).
        #[arg(long, default_value = "max")]
        speed: String,
        /// Where to write the run summary (JSON); next to --out when omitted.
        #[arg(long)]
        summary: Option<PathBuf>,
        /// Also write each decision's value maps as PNGs into this directory.
        #[arg(long)]
        maps: Option<PathBuf>,
        /// With --maps: fused (the fused map with path and waypoint) or all (also the four sources).
        #[arg(long, default_value = "fused")]
        maps_which: String,
        /// Play the file this many times in one session, each pass after the one before (a soak:
        /// hours of recorded time from a short file; `scripts/soak`).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
        loops: u32,
    },
    /// The CPU detector (YOLOv8 on candle) for robots whose camera runs none: every image on the
    /// robot file's rgb topic gets a `vision_msgs/Detection2DArray` on its detections topic, same
    /// stamp; the agent reads them with `semantics = "detections"`. On a recording (INPUT --out
    /// OUT: a copy with the detections added) or live over ROS 2 (`--live`, until Ctrl-C).
    #[cfg(feature = "local-models")]
    Detect {
        /// The recording to annotate (not with --live).
        input: Option<PathBuf>,
        #[arg(long)]
        out: Option<PathBuf>,
        /// Run as a ROS 2 node instead.
        #[arg(long)]
        live: bool,
        /// YOLOv8 weights: an Ultralytics state_dict as safetensors (docs/deploy-turtlebot4.md).
        #[arg(long)]
        weights: PathBuf,
        /// Network input side, a multiple of 32.
        #[arg(long, default_value_t = 320)]
        input_size: usize,
        /// Minimum class score.
        #[arg(long, default_value_t = 0.25)]
        conf: f32,
        /// Robot file: the rgb and detections topics.
        #[arg(long)]
        robot: Option<PathBuf>,
    },
    /// DDS Security: an SROS2-style keystore (CA, governance) and its enclaves, whose permissions
    /// come from the robot file's topics (the `security` feature, on by default).
    Keystore {
        /// Robot file: the topics the enclaves' permissions name.
        #[arg(long, global = true)]
        robot: Option<PathBuf>,
        #[command(subcommand)]
        what: cli::keystore::KeystoreCmd,
    },
    /// Benchmarks: a plan of suites x planners x intuition x ablations x perception x seeds, run
    /// in parallel, sharded and restartable, and reported in the paper's table layouts.
    #[cfg(feature = "sim")]
    Bench {
        #[command(subcommand)]
        what: cli::bench::BenchCmd,
    },
    /// Distillation of the privileged expert's DCoN decisions into a local model: `collect`
    /// (train suites only) and `train` (a LoRA adapter on the CPU).
    #[cfg(feature = "sim")]
    Distil {
        #[command(subcommand)]
        what: cli::distil::DistilCmd,
    },
    /// The simulator: procedural houses, episodes, baselines.
    #[cfg(feature = "sim")]
    Sim {
        /// Simulator config (TOML); `config/sim/objectnav.toml`'s values when omitted.
        #[arg(long, global = true)]
        sim_config: Option<PathBuf>,
        /// Robot file for the agent and for what `--record` and `serve` publish: its topics and
        /// `[ros] semantics` (labels, detections, detections_3d); the agent config's otherwise.
        #[arg(long, global = true)]
        robot_file: Option<PathBuf>,
        #[command(subcommand)]
        what: cli::sim::SimCmd,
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
    /// Sends one prompt to a text backend (config/backends/*.toml) and prints the answer.
    Llm {
        #[arg(long)]
        backend: PathBuf,
        #[arg(long)]
        prompt: String,
        #[arg(long, default_value_t = 200)]
        max_tokens: u32,
    },
    /// Measures a local backend (kind = "local") on a DCoN prompt; prints one JSON line:
    /// load_s, prompt_tok_s, gen_tok_s, constrained_overhead, prefix-cached prompt time,
    /// peak_rss_mib, threads.
    LlmBench {
        #[arg(long)]
        backend: PathBuf,
        /// Print only the JSON line.
        #[arg(long)]
        json: bool,
        /// Unconstrained tokens to generate for the generation rate.
        #[arg(long, default_value_t = 48)]
        gen_tokens: u32,
        /// Also write the measured prompt and its token ids here (JSON), to run the same prompt
        /// through another engine (scripts/llama-cpp-bench.py).
        #[arg(long)]
        prompt_out: Option<PathBuf>,
    },
    /// Checks the configuration and prints the bytes of every arena `Agent::new` allocates.
    Memory {
        /// Robot config (TOML), overriding the one the agent config names.
        #[arg(long)]
        robot: Option<PathBuf>,
    },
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
        /// Robot config (TOML) whose limits apply, overriding the one the agent config names.
        #[arg(long)]
        robot: Option<PathBuf>,
    },
}

fn load_config(cli: &Cli, robot: Option<&PathBuf>) -> Result<AgentConfig> {
    let mut cfg = load_config_files(cli, robot)?;
    if let Some(dir) = &cli.prompts {
        cfg.prompts = instructnav_agent::dcon::prompt::Templates::load(dir)?;
    }
    Ok(cfg)
}

fn load_config_files(cli: &Cli, robot: Option<&PathBuf>) -> Result<AgentConfig> {
    Ok(match (&cli.config, robot) {
        (Some(a), r) => AgentConfig::load(a, r.map(|p| p.as_path()))?,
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

/// User errors (bad files, unknown flags, unreachable endpoints) print as one `error:` line with their
/// causes and exit 1; no stack trace, whatever RUST_BACKTRACE says.
fn main() -> std::process::ExitCode {
    // Rust ignores SIGPIPE, so printing into a closed pipe (`instructnav ... | head -1`) made
    // `println!` panic; the default disposition ends the process quietly, as for other tools.
    #[cfg(unix)]
    // SAFETY: called first in `main`, before any thread exists; SIG_DFL is a valid disposition.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    // Before any thread exists: candle re-counts cores from /proc/cpuinfo at every operation
    // unless the count is in the environment (instructnav_models::threads).
    #[cfg(feature = "local-models")]
    instructnav_models::threads::pin();
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_new(&cli.log).context("bad --log filter")?,
        )
        .with_writer(std::io::stderr)
        .init();
    match &cli.cmd {
        Cmd::Run {
            robot,
            instruction,
            planner,
            record,
            duration_s,
        } => {
            let cfg = load_config(&cli, robot.as_ref())?;
            cli::robot::run_cmd(
                &cfg,
                instruction.clone(),
                planner,
                record.clone(),
                *duration_s,
            )?;
        }
        Cmd::Keystore { robot, what } => {
            let cfg = load_config(&cli, robot.as_ref())?;
            cli::keystore::keystore_cmd(&cfg, what)?;
        }
        Cmd::Replay {
            input,
            out,
            robot,
            instruction,
            planner,
            speed,
            summary,
            maps,
            maps_which,
            loops,
        } => {
            let cfg = load_config(&cli, robot.as_ref())?;
            let speed: instructnav_agent::io::mcap::replay::Speed =
                speed.parse().map_err(anyhow::Error::msg)?;
            cli::replay::replay_cmd(
                &cfg,
                input,
                out,
                summary.as_deref(),
                instruction.clone(),
                planner,
                speed,
                maps.as_deref(),
                maps_which,
                *loops,
            )?;
        }
        #[cfg(feature = "local-models")]
        Cmd::Detect {
            input,
            out,
            live,
            weights,
            input_size,
            conf,
            robot,
        } => {
            let cfg = load_config(&cli, robot.as_ref())?;
            let det = instructnav_models::detect::YoloDetector::load(
                &instructnav_models::detect::YoloConfig {
                    weights: weights.clone(),
                    input: *input_size,
                    conf: *conf,
                    ..Default::default()
                },
            )?;
            let (rgb, dets) = (
                cfg.ros.resolve(&cfg.ros.topics.rgb),
                cfg.ros.resolve(&cfg.ros.topics.detections),
            );
            if *live {
                #[cfg(feature = "ros2")]
                {
                    use std::sync::atomic::{AtomicBool, Ordering};
                    let stop = std::sync::Arc::new(AtomicBool::new(false));
                    let s = stop.clone();
                    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))?;
                    let ctx = instructnav_agent::io::ros2::context(&cfg)?;
                    eprintln!("instructnav detect: {rgb} -> {dets} (Ctrl-C stops)");
                    let s = instructnav_agent::io::ros2::detector::run_detector_node(
                        &ctx, &cfg, &det, &stop,
                    )?;
                    println!("{}", serde_json::to_string(&s)?);
                    return Ok(());
                }
                #[cfg(not(feature = "ros2"))]
                anyhow::bail!("--live needs a build with ROS 2 (feature jazzy or humble)");
            }
            let (Some(input), Some(out)) = (input, out) else {
                anyhow::bail!("give INPUT.mcap --out OUT.mcap, or --live");
            };
            let bar = indicatif::ProgressBar::new_spinner();
            let s =
                instructnav_agent::io::detect::annotate(input, out, &rgb, &dets, &det, |i, m| {
                    bar.set_message(format!("{i} images, {m} messages"));
                    bar.tick();
                })?;
            bar.finish_and_clear();
            println!(
                "{}: {} images on {rgb} ({} skipped), {} detections on {dets} ({:.0} ms per image median); wrote {}",
                input.display(),
                s.images,
                s.images_skipped,
                s.detections,
                s.ms_per_image_median,
                out.display()
            );
        }
        #[cfg(feature = "sim")]
        Cmd::Bench { what } => cli::bench::bench_cmd(what, || load_config(&cli, None))?,
        #[cfg(feature = "sim")]
        Cmd::Distil { what } => cli::distil::distil_cmd(what, || load_config(&cli, None))?,
        #[cfg(feature = "sim")]
        Cmd::Sim {
            sim_config,
            robot_file,
            what,
        } => {
            let cfg = cli::sim::load_sim_config(sim_config.as_deref())?;
            cli::sim::sim_cmd(what, cfg, || load_config(&cli, robot_file.as_ref()))?;
        }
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
                robot,
            } => {
                use instructnav_agent::control::qp::QpSmoother;
                use instructnav_agent::control::Limits;
                use instructnav_agent::inspect::smooth::{parse_refs, smooth_rows};
                let cfg = load_config(&cli, robot.as_ref())?;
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
                    "qp" => Some(QpSmoother::new(c.qp, limits)?),
                    "clamp" => None,
                    other => anyhow::bail!("unknown --smoother `{other}` (expected qp or clamp)"),
                };
                let csv = smooth_rows(&rows, qp.as_mut(), &limits, c.qp.horizon);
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
            DebugCmd::Llm {
                backend,
                prompt,
                max_tokens,
            } => {
                use instructnav_models::{ChatMessage, ChatRequest, GenerateOptions, Role};
                let mut b = instructnav_models::build_backend(backend)?;
                let t0 = std::time::Instant::now();
                let c = b.generate(&ChatRequest {
                    messages: vec![ChatMessage::text(Role::User, prompt.clone())],
                    options: GenerateOptions {
                        max_tokens: *max_tokens,
                        ..GenerateOptions::default()
                    },
                })?;
                println!("{}", c.text);
                eprintln!(
                    "[{}: {:.2} s, prompt tokens {:?}, completion tokens {:?}]",
                    b.name(),
                    t0.elapsed().as_secs_f64(),
                    c.prompt_tokens,
                    c.completion_tokens
                );
            }
            #[cfg(feature = "local-models")]
            DebugCmd::LlmBench {
                backend,
                json,
                gen_tokens,
                prompt_out,
            } => cli::llm_bench::llm_bench(
                backend,
                &load_config(&cli, None)?.prompts,
                *json,
                *gen_tokens,
                prompt_out.as_deref(),
            )?,
            #[cfg(not(feature = "local-models"))]
            DebugCmd::LlmBench { backend, .. } => anyhow::bail!(
                "{}: debug llm-bench measures a local model, and this build has none \
                 (rebuild with the `local-models` feature)",
                backend.display()
            ),
            DebugCmd::Memory { robot } => {
                let cfg = load_config(&cli, robot.as_ref())?;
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
