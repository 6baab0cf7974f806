//! `instructnav run --robot FILE.toml --instruction "..."`: the ROS 2 node.

use anyhow::Result;
use instructnav_agent::config::AgentConfig;
use std::path::PathBuf;

#[cfg(feature = "ros2")]
pub fn run_cmd(
    cfg: &AgentConfig,
    instruction: Option<String>,
    dcon: &str,
    backend: Option<PathBuf>,
    embedder: Option<PathBuf>,
    record: Option<PathBuf>,
    duration_s: Option<f64>,
) -> Result<()> {
    use instructnav_agent::io::ros2::{run_node, NodeOptions2};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    if dcon == "oracle" {
        anyhow::bail!("--dcon oracle needs the simulator's ground truth; the robot has none");
    }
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
    let dcon = dcon.to_string();
    let factory = Box::new(move || {
        crate::cli::planner::build_planner(&dcon, backend.as_deref(), embedder.as_deref())
            .map(|(p, _)| p)
            .map_err(|e| format!("{e:#}"))
    });
    eprintln!(
        "instructnav: ROS 2 ({}), domain {}, cmd_vel on {}; Ctrl-C stops the robot",
        ros2_client::COMPILED_ROS_DISTRO,
        cfg.ros.effective_domain_id(),
        cfg.ros.resolve(&cfg.ros.topics.cmd_vel)
    );
    let report = run_node(
        cfg,
        factory,
        NodeOptions2 {
            instruction,
            record,
            stop,
        },
    )?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

#[cfg(not(feature = "ros2"))]
pub fn run_cmd(
    _cfg: &AgentConfig,
    _instruction: Option<String>,
    _dcon: &str,
    _backend: Option<PathBuf>,
    _embedder: Option<PathBuf>,
    _record: Option<PathBuf>,
    _duration_s: Option<f64>,
) -> Result<()> {
    anyhow::bail!(
        "this build has no ROS 2 support: build with `--features jazzy` or `--features humble`"
    )
}
