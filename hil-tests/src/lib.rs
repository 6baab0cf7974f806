//! Hardware-in-the-loop test helpers: the recorded fixtures, fault injection by rewriting a
//! recording, replay with a given planner, decoding the agent's outputs, and an OpenAI-compatible
//! HTTP server on 127.0.0.1 that answers DCoN prompts (the heuristic planner behind real HTTP,
//! standing in for a model) so cassettes can be recorded for real.

pub mod chaos;
#[cfg(feature = "ros2")]
pub mod dds;

use instructnav_agent::config::AgentConfig;
use instructnav_agent::dcon::planner::{HeuristicPlanner, Planner};
use instructnav_agent::dcon::prompt::DecisionRequest;
use instructnav_agent::io::mcap::bag::{Bag, BagItem, BagMessage, BagWriter, Damage};
use instructnav_agent::io::mcap::replay::{
    camera_from_recording, replay, ReplayOptions, ReplaySummary,
};
use instructnav_agent::io::ros::cdr;
use instructnav_agent::io::ros::msgs::{StringMsg, Twist};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// A recorded stream in `hil-tests/fixtures/`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

/// A scratch directory, removed when dropped (also after a failed assertion); it derefs to its
/// path.
pub struct Scratch(tempfile::TempDir);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        self.0.path()
    }
}

/// A fresh scratch directory for one test.
pub fn scratch(test: &str) -> Scratch {
    let dir = tempfile::Builder::new()
        .prefix(&format!("instructnav-hil-{test}-"))
        .tempdir()
        .expect("temp dir");
    Scratch(dir)
}

/// Every message and every damage report of a recording.
pub fn read_all(path: &Path) -> (Vec<BagMessage>, Vec<Damage>) {
    let bag = Bag::open(path).expect("open recording");
    let mut m = Vec::new();
    let mut d = Vec::new();
    for item in bag.reader() {
        match item {
            BagItem::Message(x) => m.push(x),
            BagItem::Damaged(x) => d.push(x),
        }
    }
    (m, d)
}

/// Writes `messages` as a new recording (schemas and encodings as they were).
pub fn write_all(path: &Path, messages: &[BagMessage]) {
    let mut w = BagWriter::create(path).expect("create recording");
    for m in messages {
        w.write_message(m).expect("write message");
    }
    w.finish().expect("finish recording");
}

/// The embedded agent config (TurtleBot 4 topics), camera taken from the recording.
pub fn config_for(recording: &Path) -> AgentConfig {
    camera_from_recording(&AgentConfig::embedded(), recording).expect("camera from recording")
}

/// Replays `input` into `out` with `planner` as fast as possible.
pub fn replay_with(
    cfg: &AgentConfig,
    input: &Path,
    out: &Path,
    planner: Box<dyn Planner>,
) -> ReplaySummary {
    let mut a = instructnav_agent::runtime::Answerer::new(planner);
    replay(cfg, input, out, &mut a, ReplayOptions::default()).expect("replay")
}

/// A CPU detector on a tiny random YOLOv8 (80 classes) written into `dir`, at a 64 x 64 input,
/// keeping boxes over 0.3.
pub fn tiny_yolo(dir: &Path, seed: u64) -> instructnav_models::detect::YoloDetector {
    use instructnav_models::detect::yolo::{write_random_checkpoint, Scale};
    let weights = dir.join(format!("tiny-yolo-{seed}.safetensors"));
    write_random_checkpoint(&weights, Scale::TINY, 80, seed).expect("write the checkpoint");
    instructnav_models::detect::YoloDetector::load(&instructnav_models::detect::YoloConfig {
        weights,
        input: 64,
        conf: 0.3,
        ..Default::default()
    })
    .expect("load the checkpoint")
}

/// Replays with the heuristic planner.
pub fn replay_heuristic(input: &Path, out: &Path) -> ReplaySummary {
    let cfg = config_for(input);
    replay_with(&cfg, input, out, Box::new(HeuristicPlanner::default()))
}

/// `(t, v, w)` of every `cmd_vel` in an output recording.
pub fn commands(out: &Path) -> Vec<(f64, f64, f64)> {
    read_all(out)
        .0
        .iter()
        .filter(|m| m.topic() == "/cmd_vel")
        .map(|m| {
            let t: Twist = cdr::decode(&m.data).expect("cmd_vel decodes");
            (m.log_time as f64 * 1e-9, t.linear.x, t.angular.z)
        })
        .collect()
}

/// The decision records (JSON) of an output recording.
pub fn decisions(out: &Path) -> Vec<serde_json::Value> {
    read_all(out)
        .0
        .iter()
        .filter(|m| m.topic() == "/instructnav/decision")
        .map(|m| {
            let s: StringMsg = cdr::decode(&m.data).expect("decision decodes");
            serde_json::from_str(&s.data).expect("decision is JSON")
        })
        .collect()
}

fn line_after<'a>(prompt: &'a str, key: &str) -> &'a str {
    prompt
        .lines()
        .find_map(|l| l.strip_prefix(key))
        .unwrap_or("")
        .trim()
}

/// objnav-mini (seed 2024, `config/sim/small.toml`, episodes of at most `max_seconds`) on the
/// discrete robot with `planner` deciding; returns the policy with its decision records.
pub fn objnav_mini_with(
    planner: Box<dyn Planner>,
    max_seconds: Option<f32>,
) -> instructnav_agent::io::sim::policy::AgentPolicy {
    use instructnav_agent::io::sim::policy::{Ablation, AgentPolicy, IntuitionSource, MapPictures};
    use instructnav_sim::runner::{run_episode, HouseCache};
    let mut cfg = instructnav_sim::SimConfig::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/sim/small.toml"
    )))
    .expect("config/sim/small.toml");
    if let Some(s) = max_seconds {
        cfg.robot.max_seconds = s;
    }
    let suite = instructnav_sim::Suite::generate("objnav-mini", 2024, &cfg).expect("objnav-mini");
    let agent_cfg = instructnav_agent::io::sim::agent_config_for(&cfg, &AgentConfig::embedded());
    let mut policy = AgentPolicy::new(
        &agent_cfg,
        planner,
        IntuitionSource::None,
        Ablation::default(),
        MapPictures::None,
        None,
    )
    .expect("the agent policy");
    let mut cache = HouseCache::default();
    for ep in &suite.episodes {
        let (house, scene) = cache.get(ep.house_seed, &suite, &cfg);
        let r = run_episode(
            ep,
            house,
            scene,
            &mut policy,
            instructnav_sim::policy::RobotMode::Discrete,
            &cfg,
            &mut (),
        )
        .expect("the episode runs");
        eprintln!("{}: success {} in {} steps", ep.id, r.success, r.steps);
    }
    policy
}

/// A chat-completion response body whose answer is `content`.
pub fn completion_body(content: &str) -> String {
    serde_json::json!({"choices": [{"index": 0, "message": {"role": "assistant", "content": content}}]})
        .to_string()
}

/// The response body to a chat-completion request `body` whose "model" is the heuristic planner
/// reading the prompt's instruction and observed objects.
pub fn heuristic_completion(body: &str) -> String {
    let v: serde_json::Value = serde_json::from_str(body).unwrap_or_default();
    let prompt = v["messages"][0]["content"].as_str().unwrap_or("");
    let observed = line_after(prompt, "Observed objects:");
    let req = DecisionRequest {
        instruction: line_after(prompt, "Instruction:").to_string(),
        previous: vec![],
        observed: if observed == "nothing yet" || observed.is_empty() {
            vec![]
        } else {
            observed.split(", ").map(String::from).collect()
        },
    };
    let mut h = HeuristicPlanner::default();
    h.reset(&req.instruction);
    completion_body(&h.answer(&req, prompt).unwrap_or_default())
}

/// An OpenAI-compatible chat-completions server on 127.0.0.1 whose "model" is the heuristic
/// planner reading the prompt's instruction and observed objects.
pub struct HeuristicLlmServer {
    pub base_url: String,
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<usize>>,
}

impl HeuristicLlmServer {
    pub fn start() -> Self {
        Self::start_with(None)
    }

    /// With `prose_every = Some(n)`, every n-th first ask (a single message) is answered with
    /// unparsable prose, to exercise a planner's re-ask; a re-ask always gets a proper answer.
    pub fn start_with(prose_every: Option<usize>) -> Self {
        let server = tiny_http::Server::http("127.0.0.1:0").expect("bind 127.0.0.1");
        let port = server.server_addr().to_ip().expect("ip").port();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let handle = std::thread::spawn(move || {
            let mut n = 0;
            while !flag.load(Ordering::SeqCst) {
                let Ok(Some(mut rq)) = server.recv_timeout(Duration::from_millis(50)) else {
                    continue;
                };
                let mut body = String::new();
                if rq.as_reader().read_to_string(&mut body).is_err() {
                    continue;
                }
                let first_ask = serde_json::from_str::<serde_json::Value>(&body)
                    .ok()
                    .and_then(|v| v["messages"].as_array().map(|m| m.len() == 1))
                    .unwrap_or(false);
                n += 1;
                let resp = match prose_every {
                    Some(k) if first_ask && n % k == 0 => {
                        completion_body("Let me think about where the goal could be.")
                    }
                    _ => heuristic_completion(&body),
                };
                let json = tiny_http::Header::from_bytes("content-type", "application/json")
                    .expect("header");
                let _ = rq.respond(tiny_http::Response::from_string(resp).with_header(json));
            }
            n
        });
        HeuristicLlmServer {
            base_url: format!("http://127.0.0.1:{port}/v1"),
            stop,
            handle: Some(handle),
        }
    }

    /// Stops the server; returns how many requests it answered.
    pub fn stop(mut self) -> usize {
        self.stop.store(true, Ordering::SeqCst);
        self.handle.take().map_or(0, |h| h.join().unwrap_or(0))
    }
}

impl Drop for HeuristicLlmServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
    }
}

/// What a [`VisionServer`] was asked: per request, the image's PNG size and the prompt text.
pub type VisionLog = Arc<std::sync::Mutex<Vec<((u32, u32), String)>>>;

/// An OpenAI-compatible vision endpoint on 127.0.0.1 that answers every request with
/// `answer(prompt)` and logs what it saw; with a backend file pointing at it.
pub struct VisionServer {
    pub backend: PathBuf,
    pub seen: VisionLog,
}

impl VisionServer {
    pub fn start(dir: &Path, answer: fn(&str) -> String) -> Self {
        let server = tiny_http::Server::http("127.0.0.1:0").expect("bind 127.0.0.1");
        let port = server.server_addr().to_ip().expect("ip").port();
        let seen: VisionLog = Arc::default();
        let log = seen.clone();
        std::thread::spawn(move || {
            while let Ok(Some(mut rq)) = server.recv_timeout(Duration::from_secs(120)) {
                let mut body = String::new();
                if rq.as_reader().read_to_string(&mut body).is_err() {
                    continue;
                }
                let v: serde_json::Value = serde_json::from_str(&body).unwrap_or_default();
                let parts = v["messages"][0]["content"]
                    .as_array()
                    .cloned()
                    .unwrap_or_default();
                let text = parts
                    .iter()
                    .find_map(|p| p["text"].as_str())
                    .unwrap_or("")
                    .to_string();
                let url = parts
                    .iter()
                    .find_map(|p| p["image_url"]["url"].as_str())
                    .unwrap_or("");
                let png = base64::Engine::decode(
                    &base64::engine::general_purpose::STANDARD,
                    url.trim_start_matches("data:image/png;base64,"),
                )
                .unwrap_or_default();
                let size = if png.len() > 24 && &png[1..4] == b"PNG" {
                    let be =
                        |i: usize| u32::from_be_bytes([png[i], png[i + 1], png[i + 2], png[i + 3]]);
                    (be(16), be(20))
                } else {
                    (0, 0)
                };
                let resp = completion_body(&answer(&text));
                log.lock().expect("log").push((size, text));
                let json = tiny_http::Header::from_bytes("content-type", "application/json")
                    .expect("header");
                let _ = rq.respond(tiny_http::Response::from_string(resp).with_header(json));
            }
        });
        std::fs::create_dir_all(dir).expect("dir");
        let backend = dir.join("vision.toml");
        std::fs::write(
            &backend,
            format!("kind = \"remote\"\n[remote]\nflavour = \"openai\"\nbase_url = \"http://127.0.0.1:{port}/v1\"\nmodel = \"vision-behind-http\"\ntimeout_s = 10.0\n"),
        )
        .expect("backend file");
        VisionServer { backend, seen }
    }
}
