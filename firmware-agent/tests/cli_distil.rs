//! `instructnav distil` end to end: `collect` refuses val and template suites and records only
//! train phrasings (checked against the simulator's own val instructions), and `train` on the
//! real Gemma 3 270M skips malformed records naming their line, writes an adapter that the
//! serving backend merges, and the distilled planner then asks in the adapter's own prompt.
#![cfg(all(feature = "sim", feature = "local-models"))]

use instructnav_sim::{SimConfig, Suite};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn instructnav(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_instructnav"))
        .args(args)
        .output()
        .unwrap()
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn instruction_of(prompt: &str) -> String {
    prompt
        .lines()
        .find_map(|l| l.strip_prefix("Instruction: "))
        .expect("the student prompt names the instruction")
        .to_string()
}

#[test]
fn collect_records_train_phrasings_only() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("d.jsonl");
    let out_s = out.to_str().unwrap();
    for refused in ["objnav-val", "ddn-template"] {
        let o = instructnav(&["distil", "collect", "--suites", refused, "--out", out_s]);
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains(refused) && err.contains("train suites only"),
            "{err}"
        );
    }
    assert!(!out.exists(), "nothing is written for a refused suite");
    let small = root().join("config/sim/small.toml");
    let o = instructnav(&[
        "distil",
        "collect",
        "--sim-config",
        small.to_str().unwrap(),
        "--suites",
        "objnav-train,ddn-train,vln-train",
        "--max-episodes",
        "2",
        "--out",
        out_s,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cfg = SimConfig::load(&small).unwrap();
    let phrasings = |names: &[&str]| -> HashSet<String> {
        names
            .iter()
            .flat_map(|n| Suite::generate(n, 2024, &cfg).unwrap().episodes)
            .map(|e| e.instruction)
            .collect()
    };
    let train = phrasings(&["objnav-train", "ddn-train", "vln-train"]);
    let val = phrasings(&["objnav-val", "ddn-val", "vln-val"]);
    let text = std::fs::read_to_string(&out).unwrap();
    let mut suites = HashSet::new();
    for line in text.lines() {
        let r: serde_json::Value = serde_json::from_str(line).unwrap();
        let i = instruction_of(r["prompt"].as_str().unwrap());
        assert!(train.contains(&i), "not a train instruction: {i}");
        assert!(!val.contains(&i), "a val instruction was recorded: {i}");
        for k in ["Reason", "Action", "Landmark", "Flag"] {
            assert!(r["answer"].get(k).is_some(), "{k} missing: {line}");
        }
        assert_eq!(r["driver"], "expert");
        suites.insert(r["suite"].as_str().unwrap().to_string());
    }
    assert_eq!(suites.len(), 3, "{suites:?}");
}

#[test]
fn train_skips_bad_lines_and_the_adapter_is_served() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("d.jsonl");
    let rec = serde_json::json!({
        "suite": "objnav-train", "episode": "objnav-train-000", "driver": "expert",
        "prompt": "You plan the next step of a home robot. Actions: Explore, Approach.\nInstruction: Go to the sofa.\nPrevious plan: none yet\nObserved objects: sofa, plant\nNext step:\n",
        "answer": {"Reason": "sofa is observed", "Action": "Approach", "Landmark": "sofa", "Flag": true}
    });
    let no_key = serde_json::json!({
        "suite": "objnav-train", "episode": "e", "driver": "expert", "prompt": "p",
        "answer": {"Action": "Explore"}
    });
    std::fs::write(&data, format!("{rec}\nnot a record\n{no_key}\n")).unwrap();
    let tc = tmp.path().join("train.toml");
    std::fs::write(
        &tc,
        "[lora]\nrank = 2\ntargets = [\"attn_q\"]\nfirst_layer = 17\n[train]\naccumulate = 1\nmax_steps = 1\n",
    )
    .unwrap();
    let adapter = tmp.path().join("a.safetensors");
    let base = root().join("config/backends/gemma3-270m.toml");
    let o = instructnav(&[
        "distil",
        "train",
        "--data",
        data.to_str().unwrap(),
        "--backend",
        base.to_str().unwrap(),
        "--train-config",
        tc.to_str().unwrap(),
        "--out",
        adapter.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err} (run models/fetch-weights)");
    assert!(err.contains("d.jsonl:2: skipped"), "{err}");
    assert!(err.contains("1 records lack one of"), "{err}");
    assert!(adapter.exists());
    // A backend file that merges it; the model is named relative to the backend file.
    let served = tmp.path().join("distilled.toml");
    let gguf = root().join("models/weights/gemma3-270m/gemma-3-270m-q4_k_m.gguf");
    std::fs::write(
        &served,
        format!(
            "kind = \"local\"\n[local]\nmodel = {:?}\ntemplate = \"plain\"\ncontext = 1024\nadapter = \"a.safetensors\"\n",
            gguf.to_str().unwrap()
        ),
    )
    .unwrap();
    let o = instructnav(&[
        "--log",
        "info",
        "debug",
        "llm",
        "--backend",
        served.to_str().unwrap(),
        "--prompt",
        "Instruction: Go to the sofa.",
        "--max-tokens",
        "4",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("adapter") && err.contains("merged"), "{err}");
    // DAgger: the student drives every decision (beta 0); the expert's answers are recorded.
    let dagger = tmp.path().join("dagger.jsonl");
    let small = root().join("config/sim/small.toml");
    let o = instructnav(&[
        "distil",
        "collect",
        "--sim-config",
        small.to_str().unwrap(),
        "--suites",
        "objnav-train",
        "--max-episodes",
        "1",
        "--student",
        served.to_str().unwrap(),
        "--beta",
        "0",
        "--out",
        dagger.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&dagger).unwrap();
    assert!(text.lines().count() > 0);
    for line in text.lines() {
        let r: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(r["driver"], "student", "{line}");
        let action = r["answer"]["Action"].as_str().unwrap();
        assert!(
            ["Explore", "Approach"].contains(&action),
            "the expert's answer: {line}"
        );
    }
}
