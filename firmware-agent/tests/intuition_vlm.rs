//! The intuition map from a multimodal model over the wire: a real HTTP server on 127.0.0.1 speaks
//! the OpenAI chat-completions format, receives the tiled look-around as a PNG data URL with the
//! intuition prompt, and answers "Judgement: Direction 1". The agent runs objnav-mini episodes
//! with the heuristic planner and that intuition source, on the discrete and the continuous robot;
//! and the re-ask loop is driven over the same kind of endpoint.

use base64::Engine;
use instructnav_agent::dcon::prompt::Templates;
use instructnav_agent::intuition::{DconStep, IntuitionModel, View, ViewSet, VIEWS};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, Mutex};

mod support;

/// `(width, height)` of a PNG from its IHDR chunk.
fn png_size(png: &[u8]) -> (u32, u32) {
    assert_eq!(&png[1..4], b"PNG", "not a PNG");
    let be = |i: usize| u32::from_be_bytes(png[i..i + 4].try_into().unwrap());
    (be(16), be(20))
}

/// What the vision server saw per request: the tile's PNG size and the prompt.
type Seen = Arc<Mutex<Vec<(u32, u32, String)>>>;

/// A real OpenAI-style endpoint on 127.0.0.1 that answers each prompt with `answer(prompt)`, and a
/// backend file in `dir` pointing at it.
fn vision_server(dir: &Path, answer: fn(&str) -> &'static str) -> (PathBuf, Seen) {
    let server = tiny_http::Server::http("127.0.0.1:0").unwrap();
    let port = server.server_addr().to_ip().unwrap().port();
    let seen: Seen = Arc::default();
    let log = seen.clone();
    std::thread::spawn(move || {
        while let Ok(Some(mut rq)) = server.recv_timeout(std::time::Duration::from_secs(60)) {
            let mut body = String::new();
            rq.as_reader().read_to_string(&mut body).unwrap();
            let v: serde_json::Value = serde_json::from_str(&body).unwrap();
            let parts = v["messages"][0]["content"]
                .as_array()
                .cloned()
                .unwrap_or_default();
            let url = parts
                .iter()
                .find_map(|p| p["image_url"]["url"].as_str())
                .unwrap_or("")
                .to_string();
            let text = parts
                .iter()
                .find_map(|p| p["text"].as_str())
                .unwrap_or("")
                .to_string();
            let png = base64::engine::general_purpose::STANDARD
                .decode(url.trim_start_matches("data:image/png;base64,"))
                .unwrap_or_default();
            let (w, h) = if png.len() > 24 {
                png_size(&png)
            } else {
                (0, 0)
            };
            let resp = serde_json::json!({"choices": [{"index": 0, "message": {"role": "assistant", "content": answer(&text)}}]});
            log.lock().unwrap().push((w, h, text));
            let json = tiny_http::Header::from_bytes("content-type", "application/json").unwrap();
            rq.respond(tiny_http::Response::from_string(resp.to_string()).with_header(json))
                .unwrap();
        }
    });
    std::fs::create_dir_all(dir).unwrap();
    let backend = dir.join("vision.toml");
    std::fs::write(
        &backend,
        format!("kind = \"remote\"\n[remote]\nflavour = \"openai\"\nbase_url = \"http://127.0.0.1:{port}/v1\"\nmodel = \"vision-behind-http\"\ntimeout_s = 10.0\n"),
    )
    .unwrap();
    (backend, seen)
}

/// `instructnav sim run` on the small camera with the heuristic planner and 6 views from the
/// vision model behind `backend`; `episodes` is `--suite NAME` or `--episodes FILE`.
fn run_with_vision(episodes: [&std::ffi::OsStr; 2], robot: &str, backend: &Path, out: &Path) {
    let rest = [
        "--maps",
        "none",
        "--robot",
        robot,
        "--dcon",
        "heuristic",
        "--intuition",
        "remote",
        "--intuition-views",
        "6",
    ];
    let args = episodes
        .into_iter()
        .chain(rest.iter().map(|a| a.as_ref()))
        .chain(["--intuition-backend".as_ref(), backend.as_os_str()]);
    support::sim_run_small(args, out);
}

/// Every request showed six 160 x 120 views tiled 3 x 2 with the 6-view prompt, and decisions carry
/// the intuition yaw and the model's answers behind it.
fn assert_vision_used(seen: &Seen, out: &Path) {
    let seen = seen.lock().unwrap();
    assert!(!seen.is_empty(), "the vision model was asked");
    for (w, h, text) in seen.iter() {
        assert_eq!((*w, *h), (480, 240));
        assert!(
            text.contains("6 pictures") && text.contains("1 and 2 to the left"),
            "{text}"
        );
    }
    // Direction 1 of 6 is view 2 of 12: 60° left of the heading the look-around started from.
    let decisions = std::fs::read_to_string(out.join("decisions.jsonl")).unwrap();
    let with_yaw = decisions
        .lines()
        .filter(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["intuition_yaw"].is_number()
        })
        .count();
    assert!(with_yaw > 0, "{decisions}");
    assert!(decisions.contains("Judgement: Direction 1"), "{decisions}");
    // Every decision was taken with the views of a complete look-around from where it was taken.
    assert!(
        !decisions.contains("no complete look-around"),
        "{decisions}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["intuition"], "remote");
}

fn direction_1(_: &str) -> &'static str {
    "The hallway is there.\nJudgement: Direction 1"
}

#[test]
fn a_remote_vision_model_picks_the_view_for_the_intuition_map() {
    let dir = std::env::temp_dir().join(format!("instructnav-vlm-{}", std::process::id()));
    let (backend, seen) = vision_server(&dir, direction_1);
    let out = dir.join("run");
    run_with_vision(
        ["--suite".as_ref(), "objnav-mini".as_ref()],
        "discrete",
        &backend,
        &out,
    );
    assert_vision_used(&seen, &out);
    std::fs::remove_dir_all(&dir).ok();
}

/// The continuous robot turns in place through the smoother, keeps a picture per 30° of turn, and
/// turns again before a decision away from its last look-around.
#[test]
fn the_continuous_robot_captures_its_views_while_turning() {
    let dir = std::env::temp_dir().join(format!("instructnav-vlm-cont-{}", std::process::id()));
    let (backend, seen) = vision_server(&dir, direction_1);
    // One episode of objnav-mini.
    let suite = dir.join("suite.json");
    let o = Command::new(env!("CARGO_BIN_EXE_instructnav"))
        .args(["sim", "episodes", "--suite", "objnav-mini", "--out"])
        .arg(&suite)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&suite).unwrap()).unwrap();
    v["episodes"]
        .as_array_mut()
        .unwrap()
        .retain(|e| e["id"] == "objnav-mini-002");
    std::fs::write(&suite, v.to_string()).unwrap();
    let out = dir.join("run");
    run_with_vision(
        ["--episodes".as_ref(), suite.as_os_str()],
        "continuous",
        &backend,
        &out,
    );
    assert_vision_used(&seen, &out);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["robot"], "continuous");
    std::fs::remove_dir_all(&dir).ok();
}

/// Twelve small views of a look-around, view `k` looking at `k · 30°`, 6 of them shown, and the
/// model behind `backend`.
fn looked_around(backend: &Path) -> (ViewSet, IntuitionModel) {
    let b = instructnav_models::build_backend(backend).unwrap();
    let mut v = ViewSet::new(6).unwrap();
    for k in 0..VIEWS {
        let view = View {
            yaw: (k as f32 * 30.0).to_radians(),
            width: 16,
            height: 12,
            rgb: vec![(k * 20) as u8; 16 * 12 * 3],
        };
        v.capture(k, [0.0, 0.0], view);
    }
    (v, IntuitionModel::new(b))
}

const STEP: DconStep = DconStep {
    action: "Approach",
    landmark: Some("sofa"),
};

/// A direction whose view holds no navigable cell is reported to the model and it is asked again;
/// so is an answer that names no direction; a usable pick ends the query; asks are bounded.
#[test]
fn an_unusable_or_unparsable_pick_is_reported_and_asked_again() {
    let template = Templates::default().intuition;
    let dir = std::env::temp_dir().join(format!("instructnav-reask-{}", std::process::id()));
    let (backend, seen) = vision_server(&dir.join("a"), |prompt| {
        if prompt.contains("Note: direction 2 shows no floor") {
            "Then the other way.\nJudgement: Direction 3"
        } else {
            "Judgement: Direction 2"
        }
    });
    let (v, mut m) = looked_around(&backend);
    // Direction 2 of 6 is view 4 (120°): a wall there.
    let wall = 120f32.to_radians();
    let job = v.job(&template, "Find the sofa.", |yaw| (yaw - wall).abs() > 1e-3);
    let out = m.ask(&job, STEP);
    assert_eq!(out.answers.len(), 2, "{out:?}");
    assert_eq!(out.yaw, Some(180f32.to_radians()), "direction 3 = view 6");
    assert_eq!(out.error, None);
    assert_eq!(seen.lock().unwrap().len(), 2);
    // Never usable: bounded by max_asks, no direction, and the reason is kept.
    let out = m.ask(&v.job(&template, "Find the sofa.", |_| false), STEP);
    assert_eq!(out.answers.len(), m.max_asks);
    assert_eq!(out.yaw, None);
    assert!(out.error.unwrap().contains("no navigable cell"));

    let (backend, _) = vision_server(&dir.join("b"), |prompt| {
        if prompt.contains("Note: end your answer with one line") {
            "Judgement: Direction 5"
        } else {
            "The kitchen is probably to the left."
        }
    });
    let (v, mut m) = looked_around(&backend);
    let out = m.ask(&v.job(&template, "Find the sofa.", |_| true), STEP);
    assert_eq!(out.answers.len(), 2, "{out:?}");
    assert_eq!(out.yaw, Some(300f32.to_radians()), "direction 5 = view 10");
    std::fs::remove_dir_all(&dir).ok();
}
