//! `instructnav replay FILE.mcap --out OUT.mcap`.

use anyhow::{Context, Result};
use instructnav_agent::config::AgentConfig;
use instructnav_agent::io::mcap::replay::{camera_from_recording, replay, ReplayOptions, Speed};
use instructnav_agent::viz::MapPictures;
use std::path::Path;

#[allow(clippy::too_many_arguments)]
pub fn replay_cmd(
    cfg: &AgentConfig,
    input: &Path,
    out: &Path,
    summary: Option<&Path>,
    instruction: Option<String>,
    planner: &crate::cli::planner::PlannerArgs,
    speed: Speed,
    maps: Option<&Path>,
    which: &str,
    loops: u32,
) -> Result<()> {
    planner.check()?;
    let cfg = camera_from_recording(cfg, input)?;
    let mut answerer = planner.answerer()?;
    let pb = indicatif::ProgressBar::new_spinner();
    pb.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {pos} messages  {msg}  {elapsed}")
            .expect("valid template"),
    );
    let which = match which {
        "none" => MapPictures::None,
        "fused" => MapPictures::Fused,
        "all" => MapPictures::All,
        other => anyhow::bail!("unknown --maps-which `{other}` (expected none, fused or all)"),
    };
    let opts = ReplayOptions {
        instruction,
        speed,
        progress: Some(&pb),
        maps: maps.map(|d| (d, which)),
        intuition_views: planner
            .views()
            .unwrap_or(instructnav_agent::intuition::DEFAULT_SHOWN),
        loops,
    };
    let s = replay(&cfg, input, out, &mut answerer, opts)?;
    pb.finish_and_clear();
    let file = match summary {
        Some(f) => f.to_path_buf(),
        None => out.with_extension("summary.json"),
    };
    std::fs::write(&file, serde_json::to_string_pretty(&s)? + "\n")
        .with_context(|| format!("cannot write {}", file.display()))?;
    println!(
        "{}: {} messages ({:.1} s of stream) in {:.1} s; {} frames observed (observe median {:.2} ms, p99 {:.2} ms); {} decisions ({} fallbacks); {} cmd_vel ({} zero); {} damaged parts; outputs in {}, summary in {}",
        input.display(),
        s.messages,
        s.stream_end_s - s.stream_start_s,
        s.wall_s,
        s.session.frames_observed,
        s.observe_ms_median,
        s.observe_ms_p99,
        s.session.decisions,
        s.session.fallbacks,
        s.session.ticks,
        s.session.zero_ticks,
        s.damage.len(),
        out.display(),
        file.display()
    );
    if s.cmd_outside_limits > 0 {
        eprintln!(
            "error: {} cmd_vel outside the robot's limits",
            s.cmd_outside_limits
        );
    }
    if let (true, Some((lo, hi))) = (loops > 1, instructnav_agent::io::process::band(&s.rss_mib)) {
        println!(
            "{loops} passes: resident memory {lo:.1}–{hi:.1} MiB over the passes (per pass in the summary's rss_mib)"
        );
    }
    if s.instruction.is_none() {
        eprintln!("warning: no instruction (none on the instruction topic and no --instruction): the agent mapped but never decided");
    }
    Ok(())
}
