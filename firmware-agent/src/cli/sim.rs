//! `instructnav sim ...`: render a house, write a suite, run a policy over a suite.

pub use super::planner::build_planner;
use super::planner::Loader;
use anyhow::{Context, Result};
use clap::Subcommand;
use indicatif::{ProgressBar, ProgressStyle};
use instructnav_agent::config::AgentConfig;
use instructnav_agent::io::mcap::bag::BagWriter;
use instructnav_agent::io::sim::doorway_score::DoorwayScore;
use instructnav_agent::io::sim::export::SimRecorder;
use instructnav_agent::io::sim::policy::{Ablation, AgentPolicy, IntuitionSource, MapPictures};
use instructnav_agent::viz::{write_gray16_png, write_rgb_png};
use instructnav_sim::categories::CATEGORIES;
use instructnav_sim::detector::PerceptionMode;
use instructnav_sim::house::House;
use instructnav_sim::metrics::EpisodeResult;
use instructnav_sim::policy::{Policy, RandomPolicy, RobotMode, ShortestPath};
use instructnav_sim::render::{render, Frame, CAT_CEILING, CAT_DOORWAY, CAT_FLOOR, CAT_WALL};
use instructnav_sim::runner::{run_episode, HouseCache};
use instructnav_sim::scene::Scene;
use instructnav_sim::topdown::{render_topdown, Overlay};
use instructnav_sim::{SimConfig, Suite};
use std::path::Path;
use std::path::PathBuf;

pub fn load_sim_config(file: Option<&Path>) -> Result<SimConfig> {
    Ok(match file {
        Some(f) => SimConfig::load(f)?,
        None => SimConfig::default(),
    })
}

/// Colour of a category id in `labels.png`.
fn label_colour(k: u16) -> [u8; 3] {
    match k {
        0 => [0, 0, 0],
        k if (k as usize) <= CATEGORIES.len() => CATEGORIES[k as usize - 1].color,
        k if k == CAT_DOORWAY => [140, 90, 40],
        k if k == CAT_WALL => [200, 200, 200],
        k if k == CAT_FLOOR => [110, 90, 70],
        k if k == CAT_CEILING => [250, 250, 250],
        _ => [255, 0, 255],
    }
}

/// `sim render`: rgb.png, depth.png (16-bit mm), labels.png, topdown.png.
pub fn render_cmd(seed: u64, out: &Path, cfg: &SimConfig, pose: Option<[f32; 3]>) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let house = House::generate(seed, &cfg.house, cfg.robot.radius_m);
    let scene = Scene::new(&house);
    let pose = match pose {
        Some(p) => p,
        None => {
            // The living room's centre (nearest free cell), facing +x.
            let living = house
                .rooms
                .iter()
                .find(|r| r.kind == instructnav_sim::house::RoomType::LivingRoom)
                .unwrap_or(&house.rooms[0]);
            let [x, y] = living.center();
            let i = house
                .nav
                .nearest_free(x, y, 3.0)
                .context("the living room has no free floor")?;
            let (r, c) = house.grid.cell(i);
            let [x, y] = house.grid.center(r, c);
            [x, y, 0.0]
        }
    };
    let mut frame = Frame::new(cfg.camera.width, cfg.camera.height);
    render(&scene, &house, &cfg.camera, pose, 0, &mut frame);
    let (w, h) = (frame.width, frame.height);
    write_rgb_png(&out.join("rgb.png"), w, h, &frame.rgb)?;
    let mm: Vec<u16> = frame
        .depth
        .iter()
        .map(|d| (d * 1000.0).round().clamp(0.0, 65535.0) as u16)
        .collect();
    write_gray16_png(&out.join("depth.png"), w, h, &mm)?;
    let labels: Vec<u8> = frame
        .category
        .iter()
        .flat_map(|&k| label_colour(k))
        .collect();
    write_rgb_png(&out.join("labels.png"), w, h, &labels)?;
    let path = [
        [pose[0], pose[1]],
        [pose[0] + 0.6 * pose[2].cos(), pose[1] + 0.6 * pose[2].sin()],
    ];
    let (tw, th, top) = render_topdown(
        &house,
        2,
        Some(&Overlay {
            path: &path,
            goals: &[],
            goal_point: None,
            marks: &[],
        }),
    );
    write_rgb_png(&out.join("topdown.png"), tw, th, &top)?;
    println!(
        "house {seed}: {:.1} m x {:.1} m, {} rooms ({}), {} doors, {} objects; camera at ({:.2}, {:.2}, yaw {:.2})",
        house.size[0],
        house.size[1],
        house.rooms.len(),
        house.rooms.iter().map(|r| r.kind.name()).collect::<Vec<_>>().join(", "),
        house.doors.len(),
        house.objects.len(),
        pose[0],
        pose[1],
        pose[2]
    );
    println!(
        "wrote rgb.png, depth.png (16-bit, mm), labels.png, topdown.png to {}",
        out.display()
    );
    Ok(())
}

pub fn episodes_cmd(suite: &str, seed: u64, out: &Path, cfg: &SimConfig) -> Result<()> {
    let s = Suite::generate(suite, seed, cfg)?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    std::fs::write(out, serde_json::to_string_pretty(&s)? + "\n")
        .with_context(|| format!("cannot write {}", out.display()))?;
    println!(
        "{} episodes of {suite} (seed {seed}) -> {}",
        s.episodes.len(),
        out.display()
    );
    Ok(())
}

/// A policy `sim run` can drive, with what it reports besides the metrics.
pub trait RunnablePolicy: Policy {
    /// Points to mark on the episode's top-down picture (the agent's waypoints).
    fn marks(&self) -> Vec<[f32; 2]> {
        Vec::new()
    }
    /// Decision records of the last episode, for `decisions.jsonl`.
    fn take_records(&mut self) -> Vec<serde_json::Value> {
        Vec::new()
    }
    /// The agent's map at the end of the last episode: instances made, capacity events.
    fn map_report(&self) -> Option<MapReport> {
        None
    }
    /// The agent's map doorways at the end of the last episode against `house`'s doors.
    fn doorway_score(&self, _house: &House) -> Option<DoorwayScore> {
        None
    }
}

/// What an episode's `map` entry says: how full the object arena got and what was refused.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct MapReport {
    /// Instances owning at least one cell at the end.
    pub objects: usize,
    pub max_objects: usize,
    #[serde(flatten)]
    pub overflow: instructnav_agent::map::MapOverflow,
}

impl RunnablePolicy for ShortestPath {}
impl RunnablePolicy for RandomPolicy {}
#[cfg(feature = "ros2")]
impl RunnablePolicy for instructnav_agent::io::sim::serve::DdsDriven {}

impl RunnablePolicy for instructnav_agent::io::sim::policy::AgentPolicy {
    fn marks(&self) -> Vec<[f32; 2]> {
        self.waypoints.clone()
    }
    fn take_records(&mut self) -> Vec<serde_json::Value> {
        self.records_mut()
            .drain(..)
            .map(|r| serde_json::to_value(r).expect("records serialise"))
            .collect()
    }
    fn map_report(&self) -> Option<MapReport> {
        let map = &self.agent().map;
        Some(MapReport {
            objects: map.live_objects(),
            max_objects: map.max_objects(),
            overflow: map.overflow,
        })
    }
    fn doorway_score(&self, house: &House) -> Option<DoorwayScore> {
        let a = self.agent();
        Some(instructnav_agent::io::sim::doorway_score::score(
            &a.map,
            &a.config().perception.doorways,
            house,
        ))
    }
}

/// The baselines `--policy` names.
pub const BASELINES: [&str; 2] = ["shortest-path", "random"];
/// What `--without` can leave out (paper Table 4).
pub const ABLATIONS: [&str; 5] = ["dcon", "semantic", "action", "trajectory", "intuition"];

pub fn baseline_policy(name: &str, seed: u64) -> Result<Box<dyn RunnablePolicy>> {
    Ok(match name {
        "shortest-path" => Box::new(ShortestPath::default()),
        "random" => Box::new(RandomPolicy::new(seed)),
        other => anyhow::bail!(
            "unknown --policy `{other}` (expected one of {})",
            BASELINES.join(", ")
        ),
    })
}

pub fn parse_robot(name: &str) -> Result<RobotMode> {
    Ok(match name {
        "discrete" => RobotMode::Discrete,
        "continuous" => RobotMode::Continuous,
        other => anyhow::bail!("unknown --robot `{other}` (expected discrete or continuous)"),
    })
}

/// What decision records add up to (`sim run`'s summary, a bench line).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DecisionTally {
    pub decisions: usize,
    pub fallbacks: usize,
    pub parse_failures: usize,
    /// Each decision's wall-clock latency, ms.
    pub latency_ms: Vec<f64>,
}

impl DecisionTally {
    pub fn add(&mut self, rec: &serde_json::Value) {
        let present = |k: &str| rec.get(k).is_some_and(|v| !v.is_null());
        self.decisions += 1;
        self.fallbacks += present("fallback") as usize;
        self.parse_failures += present("parse_error") as usize;
        self.latency_ms
            .extend(rec.get("latency_ms").and_then(|l| l.as_f64()));
    }
}

/// Runs `policy` over `suite`, writing `episodes/<id>.json`, `topdown/<id>.png`, `decisions.jsonl`
/// (agent policies) and `summary.json`; returns the summary as written.
pub fn run_cmd(
    suite: &Suite,
    policy: &mut dyn RunnablePolicy,
    mode: RobotMode,
    cfg: &SimConfig,
    out: &Path,
    extra: serde_json::Value,
    mut observe: Observe<'_>,
) -> Result<serde_json::Value> {
    use std::io::Write;
    let ep_dir = out.join("episodes");
    let top_dir = out.join("topdown");
    for d in [&ep_dir, &top_dir] {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let bar = ProgressBar::new(suite.episodes.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} episodes  {msg}  ETA {eta}")
            .expect("valid template"),
    );
    let mut cache = HouseCache::default();
    let mut results: Vec<EpisodeResult> = Vec::new();
    let log_path = out.join("decisions.jsonl");
    let mut log = std::io::BufWriter::new(
        std::fs::File::create(&log_path)
            .with_context(|| format!("cannot write {}", log_path.display()))?,
    );
    let mut tally = DecisionTally::default();
    let mut overflowed = 0usize;
    let mut doorways: Option<DoorwayScore> = None;
    for ep in &suite.episodes {
        let (house, scene) = cache.get(ep.house_seed, suite, cfg);
        let r = match &mut observe {
            Observe::Nothing => run_episode(ep, house, scene, policy, mode, cfg, &mut ())?,
            #[cfg(feature = "ros2")]
            Observe::Serve(sink, agent_cfg) => {
                let agent_cfg = instructnav_agent::io::sim::agent_config_for(cfg, agent_cfg);
                let mut rec = SimRecorder::new(&mut **sink, &agent_cfg, cfg, house);
                rec.commands = false;
                rec.base_s = instructnav_agent::io::ros2::now_s();
                let r = run_episode(ep, house, scene, policy, mode, cfg, &mut rec)?;
                if let Some(e) = rec.error {
                    anyhow::bail!("{}: publishing stopped: {e}", ep.id);
                }
                r
            }
            Observe::Record(opts, agent_cfg) => {
                let file = opts.file_for(&ep.id, suite.episodes.len());
                let bag = BagWriter::create(&file)?;
                let agent_cfg = instructnav_agent::io::sim::agent_config_for(cfg, agent_cfg);
                let mut rec = SimRecorder::new(bag, &agent_cfg, cfg, house);
                rec.rgb = opts.rgb;
                let r = run_episode(ep, house, scene, policy, mode, cfg, &mut rec)?;
                rec.finish()?;
                tracing::info!("recorded {}", file.display());
                r
            }
        };
        for rec in policy.take_records() {
            tally.add(&rec);
            writeln!(log, "{rec}")
                .with_context(|| format!("cannot write {}", log_path.display()))?;
        }
        log.flush()
            .with_context(|| format!("cannot write {}", log_path.display()))?;
        let marks = policy.marks();
        let mut episode = serde_json::to_value(&r)?;
        if let Some(m) = policy.map_report() {
            if m.overflow.objects_refused + m.overflow.labels_refused > 0 {
                overflowed += 1;
                tracing::warn!(
                    "{}: the map's arenas ran full ({} of {} object instances; {} new instances and {} new labels refused): raise [arena] max_objects / max_labels",
                    ep.id,
                    m.objects,
                    m.max_objects,
                    m.overflow.objects_refused,
                    m.overflow.labels_refused
                );
            }
            episode["map"] = serde_json::to_value(m)?;
        }
        if let Some(d) = policy.doorway_score(house) {
            doorways.get_or_insert_with(DoorwayScore::default).add(&d);
            episode["doorways"] = serde_json::to_value(d)?;
        }
        let file = ep_dir.join(format!("{}.json", ep.id));
        std::fs::write(&file, serde_json::to_string_pretty(&episode)? + "\n")
            .with_context(|| format!("cannot write {}", file.display()))?;
        let ov = Overlay {
            path: &r.path,
            goals: &ep.goal.instances,
            goal_point: ep.goal.point,
            marks: &marks,
        };
        let (w, h, px) = render_topdown(house, 2, Some(&ov));
        write_rgb_png(&top_dir.join(format!("{}.png", ep.id)), w, h, &px)?;
        results.push(r);
        let sr = results.iter().filter(|r| r.success).count() as f32 / results.len() as f32;
        bar.set_message(format!("SR so far {sr:.2}"));
        bar.inc(1);
    }
    bar.finish_and_clear();
    let summary = instructnav_sim::metrics::summarize(
        &suite.suite,
        suite.seed,
        &policy.name(),
        policy.privileged(),
        &results,
    );
    let mut value = serde_json::to_value(&summary)?;
    let mut latencies = tally.latency_ms;
    latencies.sort_by(f64::total_cmp);
    let obj = value.as_object_mut().expect("summary is an object");
    obj.insert("robot".into(), serde_json::to_value(mode)?);
    // A policy that takes no frames perceives nothing.
    let perception = if policy.wants_frames() {
        cfg.perception.mode.name()
    } else {
        "none"
    };
    obj.insert("perception".into(), perception.into());
    obj.insert("decisions".into(), tally.decisions.into());
    obj.insert("fallbacks".into(), tally.fallbacks.into());
    obj.insert("episodes_with_full_map_arenas".into(), overflowed.into());
    if let Some(d) = doorways {
        obj.insert(
            "doorways".into(),
            serde_json::json!({"precision": d.precision(), "recall": d.recall(), "counts": d}),
        );
    }
    obj.insert(
        "decision_latency_ms_median".into(),
        latencies.get(latencies.len() / 2).copied().into(),
    );
    if let serde_json::Value::Object(more) = extra {
        obj.extend(more);
    }
    let file = out.join("summary.json");
    std::fs::write(&file, serde_json::to_string_pretty(&value)? + "\n")
        .with_context(|| format!("cannot write {}", file.display()))?;
    Ok(value)
}

/// Which episodes: `--suite NAME` (generated with `--seed`) or `--episodes FILE`.
#[derive(clap::Args)]
pub struct EpisodeArgs {
    #[arg(long)]
    suite: Option<String>,
    /// A suite file written by `sim episodes` (instead of --suite).
    #[arg(long)]
    episodes: Option<PathBuf>,
    #[arg(long, default_value_t = 2024)]
    seed: u64,
}

impl EpisodeArgs {
    /// The episodes, checked against the simulator config.
    fn load(&self, cfg: &SimConfig) -> Result<instructnav_sim::Suite> {
        let s = match (&self.suite, &self.episodes) {
            (_, Some(f)) => instructnav_sim::Suite::load(f)?,
            (Some(name), None) => instructnav_sim::Suite::generate(name, self.seed, cfg)?,
            (None, None) => anyhow::bail!("give --suite NAME or --episodes FILE.json"),
        };
        s.validate(cfg)?;
        Ok(s)
    }
}

/// What watches the episodes besides the policy.
pub enum Observe<'a> {
    Nothing,
    /// `sim run --record`: each episode exported to MCAP.
    Record(&'a RecordOptions, &'a AgentConfig),
    /// `sim serve`: each episode published over DDS.
    #[cfg(feature = "ros2")]
    Serve(
        &'a mut instructnav_agent::io::sim::serve::DdsSink,
        &'a AgentConfig,
    ),
}

/// `--camera-hz`: the continuous robot's camera rate, over the simulator config's `[camera]
/// rate_hz`.
#[derive(clap::Args)]
pub struct CameraRate {
    /// Camera frames per second on the continuous robot (default: the simulator config's
    /// `[camera] rate_hz`, 10 Hz like the OAK-D preview; the control rate is `[robot] rate_hz`).
    #[arg(long = "camera-hz", value_name = "HZ")]
    pub hz: Option<f32>,
}

impl CameraRate {
    pub fn apply(&self, cfg: &mut SimConfig) -> Result<()> {
        if let Some(hz) = self.hz {
            set_camera_hz(cfg, hz).context("--camera-hz")?;
        }
        Ok(())
    }
}

/// Sets `[camera] rate_hz`, with the range the config file is held to.
pub fn set_camera_hz(cfg: &mut SimConfig, hz: f32) -> Result<()> {
    cfg.camera.rate_hz =
        instructnav_sim::config::CameraSpec::check_rate(hz).map_err(anyhow::Error::msg)?;
    Ok(())
}

/// Where and how `sim run --record` writes MCAP.
pub struct RecordOptions {
    pub file: PathBuf,
    pub rgb: bool,
}

impl RecordOptions {
    /// The file for `ep`: the given name for a one-episode run, else `<stem>-<episode>.mcap`.
    pub fn file_for(&self, ep: &str, episodes: usize) -> PathBuf {
        if episodes == 1 {
            return self.file.clone();
        }
        let stem = self
            .file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into());
        self.file.with_file_name(format!("{stem}-{ep}.mcap"))
    }
}

/// The agent as a policy: `--dcon ...`, `--intuition none|oracle|local|remote|cassette`, `--without ...`.
#[allow(clippy::too_many_arguments)]
pub fn agent_policy(
    base: &AgentConfig,
    sim: &SimConfig,
    dcon: &str,
    backend: Option<&Path>,
    embedder: Option<&Path>,
    intuition: &str,
    intuition_backend: Option<&Path>,
    intuition_views: usize,
    without: &[String],
    maps: &str,
    out: &Path,
    loader: &dyn Loader,
) -> Result<Box<dyn RunnablePolicy>> {
    let (planner, embedder) = build_planner(dcon, backend, embedder, loader)?;
    let (intuition, vlm) = match intuition {
        "none" => (IntuitionSource::None, None),
        "oracle" => (IntuitionSource::Oracle, None),
        s if super::planner::MODEL_KINDS.contains(&s) => {
            let file = intuition_backend.with_context(|| {
                format!("--intuition {intuition} needs --intuition-backend FILE.toml")
            })?;
            let b = loader.backend(file)?;
            let v = instructnav_agent::intuition::IntuitionModel::new(b);
            (IntuitionSource::Vlm, Some(v))
        }
        other => anyhow::bail!(
            "unknown --intuition `{other}` (expected one of {})",
            super::planner::INTUITION_SOURCES.join(", ")
        ),
    };
    let mut ablation = Ablation::default();
    for w in without {
        match w.as_str() {
            "dcon" => ablation.dcon = true,
            "semantic" => ablation.semantic = true,
            "action" => ablation.action = true,
            "trajectory" => ablation.trajectory = true,
            "intuition" => ablation.intuition = true,
            other => anyhow::bail!(
                "unknown --without `{other}` (expected one of {})",
                ABLATIONS.join(", ")
            ),
        }
    }
    let maps = match maps {
        "none" => MapPictures::None,
        "fused" => MapPictures::Fused,
        "all" => MapPictures::All,
        other => anyhow::bail!("unknown --maps `{other}` (expected none, fused or all)"),
    };
    let cfg = instructnav_agent::io::sim::agent_config_for(sim, base);
    let policy = AgentPolicy::new(
        &cfg,
        planner,
        intuition,
        ablation,
        maps,
        Some(out.join("maps")),
    )?
    .with_embedder(embedder);
    let policy = match vlm {
        Some(v) => policy
            .with_vlm(v, intuition_views)
            .map_err(|e| anyhow::anyhow!(e))?,
        None => policy,
    };
    Ok(Box::new(policy))
}

// Parsed once per process; boxing the large variant would only add noise.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
pub enum SimCmd {
    /// The simulator as a ROS 2 robot (feature `ros2`): each episode's camera, depth, camera
    /// info, odometry and TF go out on the robot file's topics at their rates, the continuous
    /// robot is stepped in real time by the `cmd_vel` it receives, and the episodes are scored
    /// as `sim run` scores them. Drive it with `instructnav run --robot config/robots/sim.toml`
    /// on the same domain. DDS discovery multicasts: run both inside a loopback-only network
    /// namespace (`scripts/dds-closed-loop`).
    #[cfg(feature = "ros2")]
    Serve {
        #[command(flatten)]
        episodes: EpisodeArgs,
        #[command(flatten)]
        camera: CameraRate,
        /// Output directory (episodes/, topdown/, summary.json).
        #[arg(long)]
        out: PathBuf,
    },
    /// Renders one view of a house: rgb.png, depth.png (16-bit mm), labels.png, topdown.png.
    Render {
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
        /// Camera pose `x,y,yaw` (metres, radians); the living room's centre when omitted.
        #[arg(long, value_delimiter = ',', num_args = 3)]
        pose: Option<Vec<f32>>,
    },
    /// Generates a named suite (objnav-mini, vln-mini, ddn-mini, objnav-val, vln-val, ddn-val) as JSON.
    Episodes {
        #[arg(long)]
        suite: String,
        #[arg(long, default_value_t = 2024)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
    },
    /// Runs a policy over a suite and writes per-episode JSON, top-down PNGs and summary.json.
    Run {
        #[command(flatten)]
        episodes: EpisodeArgs,
        /// A baseline instead of the agent: shortest-path (privileged upper bound) or random.
        #[arg(long)]
        policy: Option<String>,
        /// The agent's planner: heuristic (no model), oracle (privileged upper bound), remote or
        /// cassette (both need --backend).
        #[arg(long)]
        dcon: Option<String>,
        /// Backend config for --dcon remote / cassette (config/backends/*.toml).
        #[arg(long)]
        backend: Option<PathBuf>,
        /// Sentence-embedding model directory for landmark alignment and the heuristic planner
        /// (e.g. models/weights/all-minilm-l6-v2, installed by models/fetch-weights).
        #[arg(long)]
        embedder: Option<PathBuf>,
        /// The agent's intuition source: none, oracle (privileged), or local / remote / cassette
        /// (a multimodal model from --intuition-backend picks one of the look-around's views).
        #[arg(long, default_value = "none")]
        intuition: String,
        /// Backend config for --intuition local / remote / cassette (e.g. a `local-vision` LLaVA
        /// file or an OpenAI-compatible endpoint that takes images).
        #[arg(long)]
        intuition_backend: Option<PathBuf>,
        /// How many of the 12 look-around views the model sees: 4, 6 or 12.
        #[arg(long, default_value_t = 6)]
        intuition_views: usize,
        /// Ablations (paper Table 4): dcon, semantic, action, trajectory, intuition; comma-separated.
        #[arg(long, value_delimiter = ',')]
        without: Vec<String>,
        /// Value-map pictures per decision: none, fused or all.
        #[arg(long, default_value = "all")]
        maps: String,
        /// discrete (Habitat actions) or continuous (20 Hz unicycle).
        #[arg(long, default_value = "discrete")]
        robot: String,
        /// What the agent perceives: detector (the sim config's detector model through the robot's
        /// detections input, with stereo depth noise), gt (ground-truth labels: the oracle-perception
        /// ablation) or auto (detector for *-train / *-val, gt for *-mini / *-template).
        #[arg(long)]
        perception: Option<String>,
        #[arg(long)]
        out: PathBuf,
        /// Also export each episode as a ROS 2 MCAP on the robot file's topics (several
        /// episodes: FILE-<episode>.mcap).
        #[arg(long)]
        record: Option<PathBuf>,
        #[command(flatten)]
        camera: CameraRate,
        /// With --record: leave the RGB images out (smaller files; the agent maps from depth).
        #[arg(long)]
        record_no_rgb: bool,
    },
}

/// `instructnav sim ...`; `agent_cfg` loads the agent config (with `--config` / `--prompts`).
pub fn sim_cmd(
    what: &SimCmd,
    mut cfg: SimConfig,
    agent_cfg: impl Fn() -> Result<AgentConfig>,
) -> Result<()> {
    match what {
        SimCmd::Render { seed, out, pose } => {
            let pose = pose.as_ref().map(|p| [p[0], p[1], p[2]]);
            render_cmd(*seed, out, &cfg, pose)?;
        }
        SimCmd::Episodes { suite, seed, out } => episodes_cmd(suite, *seed, out, &cfg)?,
        #[cfg(feature = "ros2")]
        SimCmd::Serve {
            episodes,
            camera,
            out,
        } => {
            camera.apply(&mut cfg)?;
            use instructnav_agent::io::ros2::{context, node};
            use instructnav_agent::io::sim::serve::{DdsDriven, DdsSink};
            let s = episodes.load(&cfg)?;
            // Topics, namespace and domain: the agent config's robot file, as `run` reads it.
            let agent_cfg = agent_cfg()?;
            // What the robot node sees is what that robot publishes: ground-truth labels on the
            // label topic, or the simulator's detector model on the detections topic.
            use instructnav_agent::config::SemanticsSource;
            cfg.perception.mode = match agent_cfg.ros.semantics {
                SemanticsSource::Labels | SemanticsSource::None => PerceptionMode::Gt,
                SemanticsSource::Detections | SemanticsSource::Detections3d => {
                    PerceptionMode::Detector
                }
            };
            let ros = &agent_cfg.ros;
            let ctx = context(&agent_cfg)?;
            let mut sink = DdsSink::new(node(&ctx, &ros.namespace, "instructnav_sim")?, ros);
            let mut policy = DdsDriven::new(sink.node_mut(), ros)?;
            eprintln!(
                "instructnav sim serve: {} episodes of {} on domain {}; drive with `instructnav run`",
                s.episodes.len(),
                s.suite,
                ros.effective_domain_id()
            );
            let extra = serde_json::json!({"served_over": "dds"});
            let sum = run_cmd(
                &s,
                &mut policy,
                RobotMode::Continuous,
                &cfg,
                out,
                extra,
                Observe::Serve(&mut sink, &agent_cfg),
            )?;
            let f = |k: &str| sum[k].as_f64().unwrap_or(f64::NAN);
            println!(
                "{} ({} episodes over DDS, {} handshake failures): SR {:.3}  SPL {:.3}  NE {:.2} m; outputs in {}",
                sum["suite"].as_str().unwrap_or(""),
                s.episodes.len(),
                policy.handshake_failures,
                f("sr"),
                f("spl"),
                f("ne"),
                out.display()
            );
        }
        SimCmd::Run {
            episodes,
            policy,
            dcon,
            backend,
            embedder,
            intuition,
            intuition_backend,
            intuition_views,
            without,
            maps,
            robot,
            perception,
            out,
            record,
            camera,
            record_no_rgb,
        } => {
            camera.apply(&mut cfg)?;
            let s = episodes.load(&cfg)?;
            let asked = match perception.as_deref() {
                None => cfg.perception.mode,
                Some(p) => PerceptionMode::parse(p).with_context(|| {
                    format!("unknown --perception `{p}` (expected gt, detector or auto)")
                })?,
            };
            cfg.perception.mode = s.perception(asked);
            let mode = parse_robot(robot)?;
            let (mut p, extra) = match (policy, dcon) {
                (Some(_), Some(_)) => {
                    anyhow::bail!("give --policy (a baseline) or --dcon (the agent), not both")
                }
                (Some(name), None) => {
                    (baseline_policy(name, episodes.seed)?, serde_json::json!({}))
                }
                (None, d) => {
                    let d = d.as_deref().unwrap_or("heuristic");
                    let agent_cfg = agent_cfg()?;
                    let extra = serde_json::json!({"dcon": d, "intuition": intuition, "without": without, "embedder": embedder, "baseline": d == "heuristic"});
                    (
                        agent_policy(
                            &agent_cfg,
                            &cfg,
                            d,
                            backend.as_deref(),
                            embedder.as_deref(),
                            intuition,
                            intuition_backend.as_deref(),
                            *intuition_views,
                            without,
                            maps,
                            out,
                            &super::planner::Fresh,
                        )?,
                        extra,
                    )
                }
            };
            let rec_opts = record.as_ref().map(|f| RecordOptions {
                file: f.clone(),
                rgb: !*record_no_rgb,
            });
            let rec_cfg = agent_cfg()?;
            let rec = match &rec_opts {
                Some(o) => Observe::Record(o, &rec_cfg),
                None => Observe::Nothing,
            };
            let sum = run_cmd(&s, p.as_mut(), mode, &cfg, out, extra, rec)?;
            let f = |k: &str| sum[k].as_f64().unwrap_or(f64::NAN);
            println!(
                "{} ({} episodes, {}{}, perception {}): SR {:.3}  SPL {:.3}  NE {:.2} m  TL {:.2} m  OSR {:.3}  ({} decisions, {} fallbacks)",
                sum["suite"].as_str().unwrap_or(""),
                sum["episodes"],
                sum["policy"].as_str().unwrap_or(""),
                if sum["privileged"] == true {
                    ", privileged upper bound"
                } else if sum["baseline"] == true {
                    ", no-model baseline"
                } else {
                    ""
                },
                sum["perception"].as_str().unwrap_or(""),
                f("sr"),
                f("spl"),
                f("ne"),
                f("tl"),
                f("osr"),
                sum["decisions"],
                sum["fallbacks"]
            );
            let d = &sum["doorways"];
            if let Some(c) = d.get("counts") {
                let pct = |v: &serde_json::Value| {
                    v.as_f64().map_or("-".to_string(), |x| format!("{:.3}", x))
                };
                println!(
                    "doorways from the map's geometry: precision {} ({} of {} found), recall {} ({} of {} doors the map shows)",
                    pct(&d["precision"]),
                    c["matched_found"],
                    c["found"],
                    pct(&d["recall"]),
                    c["matched_true"],
                    c["true_seen"]
                );
            }
            println!("wrote {0}/summary.json, {0}/decisions.jsonl, episodes/*.json, topdown/*.png, maps/", out.display());
        }
    }
    Ok(())
}
