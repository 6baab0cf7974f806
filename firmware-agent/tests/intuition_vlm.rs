//! The intuition map from a multimodal model over the wire: a real HTTP server on 127.0.0.1 speaks
//! the OpenAI chat-completions format, receives the tiled look-around as a PNG data URL with the
//! intuition prompt, and answers "Judgement: Direction 1". The agent runs objnav-mini episodes
//! with the heuristic planner and that intuition source.

use base64::Engine;
use std::process::Command;
use std::sync::{Arc, Mutex};

/// `(width, height)` of a PNG from its IHDR chunk.
fn png_size(png: &[u8]) -> (u32, u32) {
    assert_eq!(&png[1..4], b"PNG", "not a PNG");
    let be = |i: usize| u32::from_be_bytes(png[i..i + 4].try_into().unwrap());
    (be(16), be(20))
}

#[test]
fn a_remote_vision_model_picks_the_view_for_the_intuition_map() {
    let server = tiny_http::Server::http("127.0.0.1:0").unwrap();
    let port = server.server_addr().to_ip().unwrap().port();
    let seen: Arc<Mutex<Vec<(u32, u32, String)>>> = Arc::default();
    let log = seen.clone();
    let handle = std::thread::spawn(move || {
        while let Ok(Some(mut rq)) = server.recv_timeout(std::time::Duration::from_secs(20)) {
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
            log.lock().unwrap().push((w, h, text));
            let resp = serde_json::json!({"choices": [{"index": 0, "message": {"role": "assistant", "content": "The hallway is there.\nJudgement: Direction 1"}}]});
            let json = tiny_http::Header::from_bytes("content-type", "application/json").unwrap();
            rq.respond(tiny_http::Response::from_string(resp.to_string()).with_header(json))
                .unwrap();
        }
    });
    let dir = std::env::temp_dir().join(format!("instructnav-vlm-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let backend = dir.join("vision.toml");
    std::fs::write(
        &backend,
        format!("kind = \"remote\"\n[remote]\nflavour = \"openai\"\nbase_url = \"http://127.0.0.1:{port}/v1\"\nmodel = \"vision-behind-http\"\ntimeout_s = 10.0\n"),
    )
    .unwrap();
    let small = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/sim/small.toml");
    let out = dir.join("run");
    let o = Command::new(env!("CARGO_BIN_EXE_instructnav"))
        .args([
            "sim",
            "run",
            "--suite",
            "objnav-mini",
            "--maps",
            "none",
            "--sim-config",
            small,
            "--dcon",
            "heuristic",
            "--intuition",
            "remote",
            "--intuition-views",
            "6",
            "--intuition-backend",
        ])
        .arg(&backend)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    drop(handle);
    let seen = seen.lock().unwrap();
    assert!(!seen.is_empty(), "the vision model was asked");
    for (w, h, text) in seen.iter() {
        // Six 160 x 120 views tiled 3 x 2.
        assert_eq!((*w, *h), (480, 240));
        assert!(
            text.contains("6 pictures") && text.contains("1 and 2 to the left"),
            "{text}"
        );
    }
    // Direction 1 of 6 is view 2 of 12: 60° left of the heading the look-around started from, so
    // decisions carry an intuition yaw.
    let decisions = std::fs::read_to_string(out.join("decisions.jsonl")).unwrap();
    let with_yaw = decisions
        .lines()
        .filter(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["intuition_yaw"].is_number()
        })
        .count();
    assert!(with_yaw > 0, "{decisions}");
    // Every decision keeps the model's answers behind its intuition yaw.
    assert!(decisions.contains("Judgement: Direction 1"), "{decisions}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["intuition"], "remote");
    std::fs::remove_dir_all(&dir).ok();
}
