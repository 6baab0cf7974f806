//! `instructnav replay`: the agent open-loop on a recorded stream, lock-step on the recorded clock.
//!
//! Messages are taken in file order. Before each message, control ticks run for every tick time up
//! to its log time (at `robot.control_rate_hz`), each through the one runtime the robot runs
//! (look-around, triggers, bump and stall handling); a decision that falls due at a tick is
//! answered at once by the planner and the intuition model (the stream waits for it, so a slow
//! model does not change the outcome); then the message is ingested. The recorded robot does not
//! obey our commands, so the look-around at the start usually ends on its timeout (recorded in the
//! summary's `session.runtime.looks`) unless the recording turned in place. `cmd_vel`, decisions, value maps and paths go to the output MCAP, stamped with the
//! recorded clock: with a deterministic planner (heuristic, cassette) the output file is the same
//! byte for byte on every run. After the last message the control loop runs one more second, so
//! the watchdog's stop at the end of a stream (or of a truncated file) is in the output.

use crate::config::AgentConfig;
use crate::io::mcap::bag::{Bag, BagError, BagItem, BagWriter};
use crate::io::mcap::outputs::{output_name, write_output};
use crate::io::ros::decode::{apply_camera_info, decode};
use crate::io::ros::topics::{Input, InputKind, TopicMap};
use crate::io::session::{Output, Session, SessionReport, Ticked};
use crate::runtime::{Answerer, IntuitionUse};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

/// How fast to replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// As fast as the agent runs.
    Max,
    /// Recorded time divided by this factor (1.0 = real time).
    Factor(f64),
}

impl std::str::FromStr for Speed {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "max" {
            return Ok(Speed::Max);
        }
        match s.parse::<f64>() {
            Ok(f) if f > 0.0 && f.is_finite() => Ok(Speed::Factor(f)),
            _ => Err(format!(
                "--speed {s}: expected `max` or a positive factor such as 1.0"
            )),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error(transparent)]
    Agent(#[from] crate::AgentError),
    #[error("{0}")]
    Camera(String),
}

/// The robot file's camera, replaced by the recording's first `CameraInfo` when it has one.
pub fn camera_from_recording(cfg: &AgentConfig, input: &Path) -> Result<AgentConfig, ReplayError> {
    let bag = Bag::open(input)?;
    let topics = TopicMap::from_config(&cfg.ros);
    let Some(topic) = topics.topic(InputKind::CameraInfo) else {
        return Ok(cfg.clone());
    };
    for item in bag.reader() {
        let BagItem::Message(m) = item else { continue };
        if m.topic() != topic {
            continue;
        }
        let info = match decode(InputKind::CameraInfo, topic, m.type_name(), &m.data) {
            Ok(Input::CameraInfo(info)) => info,
            Ok(_) => unreachable!("decode returns the kind asked for"),
            Err(e) => return Err(ReplayError::Camera(e.to_string())),
        };
        let c = apply_camera_info(cfg, topic, &info).map_err(ReplayError::Camera)?;
        tracing::info!(
            "camera from {topic}: {}x{}, fx {:.1}",
            c.camera.width,
            c.camera.height,
            c.camera.fx
        );
        return Ok(c);
    }
    tracing::warn!(
        "{}: no CameraInfo on {topic}; using the robot file's camera",
        input.display()
    );
    Ok(cfg.clone())
}

#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ReplaySummary {
    pub input: String,
    pub output: String,
    pub instruction: Option<String>,
    pub planner: String,
    pub messages: u64,
    /// Messages on topics the robot file does not map, by topic.
    pub unmapped_topics: BTreeMap<String, u64>,
    /// Damaged parts of the input file, as logged.
    pub damage: Vec<String>,
    pub stream_start_s: f64,
    pub stream_end_s: f64,
    pub wall_s: f64,
    pub observe_ms_median: f64,
    pub observe_ms_p99: f64,
    pub observe_ms_max: f64,
    pub outputs: BTreeMap<&'static str, u64>,
    /// `cmd_vel` outside `[robot]`'s speed limits (must stay 0).
    pub cmd_outside_limits: u64,
    /// Passes through the file (`--loops`), each later one shifted to follow the one before.
    pub loops: u32,
    /// This process's resident memory (MiB) after each pass (Linux; empty elsewhere).
    pub rss_mib: Vec<f64>,
    pub session: SessionReport,
}

/// How to replay.
#[derive(Clone)]
pub struct ReplayOptions<'a> {
    /// The instruction; `None` takes it from the recording's instruction topic.
    pub instruction: Option<String>,
    pub speed: Speed,
    pub progress: Option<&'a indicatif::ProgressBar>,
    /// Each decision's value maps as PNGs into this directory.
    pub maps: Option<(&'a Path, crate::viz::MapPictures)>,
    /// Views shown to the intuition model (4, 6 or 12), when the answerer has one.
    pub intuition_views: usize,
    /// Passes through the file in one session (a soak: hours of recorded time from a short
    /// file). Pass k's log times and stamps are shifted by k × (the file's span + one control
    /// period), so time only moves forward; the recorded robot jumps back to its start at each
    /// pass, as a robot carried back would.
    pub loops: u32,
}

impl Default for ReplayOptions<'_> {
    fn default() -> Self {
        ReplayOptions {
            instruction: None,
            speed: Speed::Max,
            progress: None,
            maps: None,
            intuition_views: crate::intuition::DEFAULT_SHOWN,
            loops: 1,
        }
    }
}

/// Replays `input` through the agent and writes its outputs to `output`; `answerer` answers the
/// decisions (its intuition model, when it has one, picks from the look-around's views).
pub fn replay(
    cfg: &AgentConfig,
    input: &Path,
    output: &Path,
    answerer: &mut Answerer,
    opts: ReplayOptions,
) -> Result<ReplaySummary, ReplayError> {
    let ReplayOptions {
        instruction,
        speed,
        progress,
        maps,
        intuition_views,
        loops,
    } = opts;
    let bag = Bag::open(input)?;
    let mut out = BagWriter::create(output)?;
    let mut session = Session::new(cfg, instruction)?;
    if answerer.intuition.is_some() {
        session
            .set_intuition(IntuitionUse::Model, intuition_views)
            .map_err(ReplayError::Camera)?;
    }
    let period = 1.0 / cfg.robot.control_rate_hz as f64;
    let mut summary = ReplaySummary {
        input: input.display().to_string(),
        output: output.display().to_string(),
        planner: answerer.planner.name(),
        loops: loops.max(1),
        ..Default::default()
    };
    let (v_max, w_max) = (cfg.robot.max_linear_mps, cfg.robot.max_angular_rps);
    let wall0 = Instant::now();
    let mut first: Option<f64> = None;
    let mut last = 0.0f64;
    let mut next_tick: Option<f64> = None;
    let emit = |out: &mut BagWriter, o: Output, s: &mut ReplaySummary| {
        *s.outputs.entry(output_name(&o)).or_default() += 1;
        if let Output::CmdVel { v, w, .. } = o {
            // A hair of slack for f32 rounding at the limit itself.
            if v.abs() > v_max * 1.0001
                || w.abs() > w_max * 1.0001
                || !(v.is_finite() && w.is_finite())
            {
                s.cmd_outside_limits += 1;
            }
        }
        write_output(out, &cfg.ros, &o)
    };
    // One control tick; a decision due at it is answered and applied before its command.
    let mut tick = |session: &mut Session,
                    out: &mut BagWriter,
                    s: &mut ReplaySummary,
                    now: f64|
     -> Result<(), BagError> {
        let r = match session.tick(now) {
            Ticked::Cmd(o) => emit(out, o, s),
            Ticked::Decide(job) => {
                let a = answerer.answer(&job);
                for o in session.complete(*job, a, now) {
                    emit(out, o, s)?;
                }
                if let Some((dir, which)) = maps {
                    let k = session.report.decisions as usize - 1;
                    crate::viz::write_decision_maps(&session.nav().agent, dir, k, which);
                }
                let o = session.follow(now);
                emit(out, o, s)
            }
        };
        match session.status_change(now) {
            Some(o) => r.and_then(|_| emit(out, o, s)),
            None => r,
        }
    };
    // The file's span, known after the first pass.
    let mut span = 0.0;
    for pass in 0..summary.loops {
        if pass == 1 {
            span = last - first.unwrap_or(last);
        }
        // Each pass starts one control period after the one before ended.
        let shift = f64::from(pass) * (span + period);
        for item in bag.reader() {
            let m = match item {
                BagItem::Message(m) => m,
                BagItem::Damaged(d) => {
                    if pass == 0 {
                        tracing::warn!("{}: {d}", input.display());
                        summary.damage.push(d.to_string());
                    }
                    continue;
                }
            };
            summary.messages += 1;
            let t = m.log_time as f64 * 1e-9 + shift;
            let t0 = *first.get_or_insert(t);
            last = last.max(t);
            if let Speed::Factor(f) = speed {
                let due = Duration::from_secs_f64(((t - t0) / f).max(0.0));
                if let Some(wait) = due.checked_sub(wall0.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
            if let Some(nt) = next_tick.as_mut() {
                while *nt <= t {
                    tick(&mut session, &mut out, &mut summary, *nt)?;
                    *nt += period;
                }
            }
            if session.ingest.topics().kind(m.topic()).is_none() {
                *summary
                    .unmapped_topics
                    .entry(m.topic().to_string())
                    .or_default() += 1;
                continue;
            }
            if pass == 0 {
                session.input_serialized(m.topic(), m.type_name(), &m.data);
            } else {
                let kind = session.ingest.topics().kind(m.topic());
                match kind.map(|k| decode(k, m.topic(), m.type_name(), &m.data)) {
                    Some(Ok(mut i)) => {
                        i.shift_stamps(shift);
                        session.input(m.topic(), i);
                    }
                    // Rejected as on the first pass, and counted the same way.
                    _ => session.input_serialized(m.topic(), m.type_name(), &m.data),
                }
            }
            if next_tick.is_none() && session.report.frames_observed > 0 {
                next_tick = Some(t);
            }
            if let Some(pb) = progress {
                pb.set_position(summary.messages);
                pb.set_message(format!("t = {:.1} s", t - t0));
            }
        }
        summary.rss_mib.extend(crate::io::process::rss_mib());
    }
    session.finish_inputs();
    if let Some(mut nt) = next_tick {
        while nt <= last + 1.0 {
            tick(&mut session, &mut out, &mut summary, nt)?;
            nt += period;
        }
    }
    out.finish()?;
    summary.instruction = session.instruction().map(str::to_string);
    summary.stream_start_s = first.unwrap_or(0.0);
    summary.stream_end_s = last;
    summary.wall_s = wall0.elapsed().as_secs_f64();
    let q = session.report.observe_ms.summary();
    summary.observe_ms_median = q.median;
    summary.observe_ms_p99 = q.p99;
    summary.observe_ms_max = q.max;
    summary.session = session.report().clone();
    Ok(summary)
}
