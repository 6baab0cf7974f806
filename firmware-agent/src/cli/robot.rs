//! `instructnav run --robot FILE.toml --instruction "..."`: the ROS 2 node.

use crate::cli::planner::PlannerArgs;
use anyhow::Result;
use instructnav_agent::config::AgentConfig;
use std::path::PathBuf;

#[cfg(feature = "ros2")]
pub fn run_cmd(
    cfg: &AgentConfig,
    instruction: Option<String>,
    planner: &PlannerArgs,
    record: Option<PathBuf>,
    duration_s: Option<f64>,
) -> Result<()> {
    use instructnav_agent::io::ros2::{run_node, NodeOptions2};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    planner.check()?;
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))?;
    if let Some(d) = duration_s {
        let s = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_secs_f64(d.max(0.0)));
            s.store(true, Ordering::SeqCst);
        });
    }
    let args = planner.clone();
    let factory = Box::new(move || args.answerer().map_err(|e| format!("{e:#}")));
    eprintln!(
        "instructnav: ROS 2 ({}), domain {}, cmd_vel on {}; Ctrl-C stops the robot",
        ros2_client::COMPILED_ROS_DISTRO,
        cfg.ros.effective_domain_id(),
        cfg.ros.resolve(&cfg.ros.topics.cmd_vel)
    );
    let mut opts = NodeOptions2::new(instruction, stop);
    opts.record = record;
    opts.intuition_views = planner.views();
    let (report, timings) = run_node(cfg, factory, opts)?;
    // Each loop timing as its count, median, p99 and max (ms).
    let summary = serde_json::json!({ "report": report, "loop_ms": timings });
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}

#[cfg(not(feature = "ros2"))]
pub fn run_cmd(
    _cfg: &AgentConfig,
    _instruction: Option<String>,
    _planner: &PlannerArgs,
    _record: Option<PathBuf>,
    _duration_s: Option<f64>,
) -> Result<()> {
    anyhow::bail!(
        "this build has no ROS 2 support: build with `--features jazzy` or `--features humble`"
    )
}
