//! The agent planning through the remote backend: a real HTTP server on 127.0.0.1 speaks the OpenAI
//! chat-completions wire format and answers each DCoN prompt (the heuristic planner's logic reads
//! the prompt's instruction and observed objects, standing in for a model; every 5th answer is
//! unparsable prose, to exercise the re-ask). The run is recorded to a cassette, then replayed with
//! no server at all: the decisions must be identical.

use instructnav_hil_tests::HeuristicLlmServer;
use std::path::Path;

mod support;

fn run(out: &Path, backend: &Path) -> String {
    let dcon = if backend.to_string_lossy().contains("cassette") {
        "cassette"
    } else {
        "remote"
    };
    let args: [&std::ffi::OsStr; 8] = [
        "--suite".as_ref(),
        "objnav-mini".as_ref(),
        "--maps".as_ref(),
        "none".as_ref(),
        "--dcon".as_ref(),
        dcon.as_ref(),
        "--backend".as_ref(),
        backend.as_os_str(),
    ];
    support::sim_run_small(args, out);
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
    let server = HeuristicLlmServer::start_with(Some(5));
    let base = server.base_url.clone();
    let remote = dir.join("remote.toml");
    std::fs::write(&remote, format!("kind = \"remote\"\nrecord = \"run.jsonl\"\n[remote]\nflavour = \"openai\"\nbase_url = \"{base}\"\nmodel = \"heuristic-behind-http\"\ntimeout_s = 10.0\n")).unwrap();
    let live = run(&dir.join("live"), &remote);
    let served = server.stop();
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
