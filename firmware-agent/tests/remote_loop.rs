//! The agent planning through the remote backend: a real HTTP server on 127.0.0.1 speaks the OpenAI
//! chat-completions wire format and answers each DCoN prompt (the heuristic planner's logic reads
//! the prompt's instruction and observed objects, standing in for a model; every 5th answer is
//! unparsable prose, to exercise the re-ask). The run is recorded to a cassette, then replayed with
//! no server at all: the decisions must be identical.

use instructnav_agent::dcon::planner::{HeuristicPlanner, Planner};
use instructnav_agent::dcon::prompt::DecisionRequest;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

fn line_after<'a>(prompt: &'a str, key: &str) -> &'a str {
    prompt
        .lines()
        .find_map(|l| l.strip_prefix(key))
        .unwrap_or("")
        .trim()
}

/// Serves chat completions until `stop` is set or 120 s pass.
fn serve(
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> (String, std::thread::JoinHandle<usize>) {
    let server = tiny_http::Server::http("127.0.0.1:0").unwrap();
    let port = server.server_addr().to_ip().unwrap().port();
    let h = std::thread::spawn(move || {
        let t0 = std::time::Instant::now();
        let mut n = 0;
        while !stop.load(std::sync::atomic::Ordering::SeqCst)
            && t0.elapsed() < Duration::from_secs(120)
        {
            let Ok(Some(mut rq)) = server.recv_timeout(Duration::from_millis(100)) else {
                continue;
            };
            let mut body = String::new();
            rq.as_reader().read_to_string(&mut body).unwrap();
            let v: serde_json::Value = serde_json::from_str(&body).unwrap();
            let msgs = v["messages"].as_array().unwrap();
            let prompt = msgs[0]["content"].as_str().unwrap();
            let observed = line_after(prompt, "Observed objects:");
            let req = DecisionRequest {
                instruction: line_after(prompt, "Instruction:").to_string(),
                previous: vec![],
                observed: if observed == "nothing yet" {
                    vec![]
                } else {
                    observed.split(", ").map(String::from).collect()
                },
            };
            let mut h = HeuristicPlanner::default();
            h.reset(&req.instruction);
            n += 1;
            // A re-ask (more than one message) always gets a proper answer.
            let answer = if n % 5 == 0 && msgs.len() == 1 {
                "Let me think about where the goal could be.".to_string()
            } else {
                h.answer(&req, prompt).unwrap()
            };
            let resp = serde_json::json!({"choices": [{"index": 0, "message": {"role": "assistant", "content": answer}}]});
            let json = tiny_http::Header::from_bytes("content-type", "application/json").unwrap();
            let _ =
                rq.respond(tiny_http::Response::from_string(resp.to_string()).with_header(json));
        }
        n
    });
    (format!("http://127.0.0.1:{port}/v1"), h)
}

fn run(out: &Path, backend: &Path) -> String {
    let small = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/sim/small.toml");
    let dcon = if backend.to_string_lossy().contains("cassette") {
        "cassette"
    } else {
        "remote"
    };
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
            dcon,
            "--backend",
        ])
        .arg(backend)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out.join("decisions.jsonl")).unwrap();
    text.lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            let o = v.as_object_mut().unwrap();
            o.remove("latency_ms");
            o.remove("planner");
            v.to_string()
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn remote_planning_records_a_cassette_that_replays_identically() {
    let dir = std::env::temp_dir().join(format!("instructnav-remote-loop-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (base, server) = serve(stop.clone());
    let remote = dir.join("remote.toml");
    std::fs::write(&remote, format!("kind = \"remote\"\nrecord = \"run.jsonl\"\n[remote]\nflavour = \"openai\"\nbase_url = \"{base}\"\nmodel = \"heuristic-behind-http\"\ntimeout_s = 10.0\n")).unwrap();
    let live = run(&dir.join("live"), &remote);
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let served = server.join().unwrap();
    assert!(served >= 3, "the server answered {served} requests");
    let cassette = dir.join("cassette.toml");
    std::fs::write(&cassette, "kind = \"cassette\"\ncassette = \"run.jsonl\"\n").unwrap();
    let replayed = run(&dir.join("replay"), &cassette);
    assert_eq!(
        live, replayed,
        "the cassette replay differs from the live run"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("live/summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["dcon"], "remote");
    // The unparsable answers were re-asked, so no decision fell back for a parse error.
    assert!(!live.contains("unparsable answer"), "{live}");
    std::fs::remove_dir_all(&dir).ok();
}
