//! Seed inputs for every target, from the project's real files: the recorded fixtures, the
//! shipped configs, suites and scenarios, and answers of the forms the parsers document.

use crate::streams::{cdr_input, KINDS};
use instructnav_agent::io::mcap::bag::{BagItem, BagMessage, BagReader, BagWriter};
use instructnav_agent::io::ros::topics::InputKind;
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The fixtures' messages (topic type decides the kind).
fn fixture_messages(file: &Path) -> Vec<BagMessage> {
    let Ok(bytes) = std::fs::read(file) else {
        return Vec::new();
    };
    BagReader::new(&bytes)
        .filter_map(|i| match i {
            BagItem::Message(m) => Some(m),
            BagItem::Damaged(_) => None,
        })
        .collect()
}

fn fixtures() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(repo().join("hil-tests/fixtures"))
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    v.retain(|p| p.extension().is_some_and(|e| e == "mcap"));
    v.sort();
    v
}

/// The kind a recorded topic's type is read as (the first that takes the type).
fn kind_of(type_name: &str, topic: &str) -> Option<InputKind> {
    let by_topic = match topic {
        t if t.contains("depth") => Some(InputKind::Depth),
        t if t.contains("label") && type_name.ends_with("Image") => Some(InputKind::Labels),
        t if t.contains("tf_static") => Some(InputKind::TfStatic),
        t if t.contains("instruction") => Some(InputKind::Instruction),
        _ => None,
    };
    by_topic.or_else(|| {
        KINDS
            .iter()
            .copied()
            .find(|k| type_name.replace("/msg/", "/") == k.type_name().replace("/msg/", "/"))
    })
}

/// Writes the seeds of `target` into `dir` (created); returns how many.
pub fn write(target: &str, dir: &Path) -> anyhow::Result<usize> {
    std::fs::create_dir_all(dir)?;
    let mut n = 0;
    let mut put = |name: &str, bytes: &[u8]| -> anyhow::Result<()> {
        std::fs::write(dir.join(name), bytes)?;
        n += 1;
        Ok(())
    };
    match target {
        "mcap" => {
            // Whole recordings are hundreds of kB: the seeds are their first messages,
            // rewritten by our writer (chunked, zstd), which the fuzzer then mutates.
            for (i, f) in fixtures().iter().enumerate() {
                for take in [3usize, 8] {
                    let path = dir.join(format!("fixture{i}-first{take}.mcap"));
                    let mut w = BagWriter::create(&path)?;
                    for m in fixture_messages(f)
                        .iter()
                        .filter(|m| m.data.len() < 40_000)
                        .take(take)
                    {
                        w.write_message(m)?;
                    }
                    w.finish()?;
                    n += 1;
                }
            }
        }
        "cdr" => {
            for (i, f) in fixtures().iter().enumerate() {
                let msgs = fixture_messages(f);
                let small: Vec<(InputKind, &[u8])> = msgs
                    .iter()
                    .filter(|m| m.data.len() < 40_000)
                    .filter_map(|m| Some((kind_of(m.type_name(), m.topic())?, &m.data[..])))
                    .collect();
                for robot in 0..3u8 {
                    put(
                        &format!("fixture{i}-robot{robot}"),
                        &cdr_input(robot, &small[..small.len().min(16)]),
                    )?;
                }
                for (k, (kind, data)) in small.iter().enumerate().take(40) {
                    put(&format!("fixture{i}-{k}"), &cdr_input(1, &[(*kind, data)]))?;
                }
            }
        }
        "config" => {
            let files = [
                (0u8, "config/agent.toml"),
                (1, "config/robots/turtlebot4.toml"),
                (1, "config/robots/turtlebot4-oakd-detections.toml"),
                (1, "config/robots/sim.toml"),
                (2, "config/sim/small.toml"),
                (2, "config/sim/objectnav.toml"),
                (4, "config/labels/coco.toml"),
                (4, "config/labels/voc.toml"),
            ];
            let mut all: Vec<(u8, PathBuf)> =
                files.iter().map(|(k, f)| (*k, repo().join(f))).collect();
            for e in std::fs::read_dir(repo().join("config/backends"))? {
                all.push((3, e?.path()));
            }
            for (k, f) in all {
                let mut bytes = vec![k];
                bytes.extend(std::fs::read(&f)?);
                let name = f
                    .file_name()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .to_string();
                put(&format!("{k}-{name}"), &bytes)?;
            }
            put("5-labels.txt", b"\x05person\nchair\ncouch\npotted plant\n")?;
        }
        "json" => {
            for d in [
                "sim/tests/fixtures",
                "examples/scenarios",
                "firmware-agent/tests/scenarios",
            ] {
                for e in std::fs::read_dir(repo().join(d))? {
                    let f = e?.path();
                    let name = f
                        .file_name()
                        .unwrap_or_default()
                        .to_string_lossy()
                        .to_string();
                    if !name.ends_with(".json") || name.ends_with(".expected.json") {
                        continue;
                    }
                    let k = if d.starts_with("sim") { 0u8 } else { 1 };
                    let mut bytes = vec![k];
                    bytes.extend(std::fs::read(&f)?);
                    put(&format!("{k}-{name}"), &bytes)?;
                }
            }
        }
        "answers" => {
            let answers: [&str; 8] = [
                r#"{"Reason": "the sofa is in the living room", "Action": "Approach", "Landmark": "sofa", "Flag": false}"#,
                "Sure! {'Reason': 'explore', 'Action': 'Explore', 'Landmark': None, 'Flag': False} done",
                "Reason: I see a door\nAction: Enter doorway\nLandmark: doorway\nFlag: true",
                "Judgement: Direction 3",
                "Judgement: Stop",
                "Turn left, exit the bedroom, walk through the hallway, walk past the plant, turn right and enter the office and stop next to the desk.",
                "Go straight past the fridge, then turn right into the kitchen and wait by the sink.",
                "{\"Action\": \"Approach sofa\", \"Flag\": \"yes\"}",
            ];
            for (i, a) in answers.iter().enumerate() {
                let mut bytes = vec![4u8];
                bytes.extend(a.as_bytes());
                put(&format!("answer{i}"), &bytes)?;
            }
        }
        "remote" => {
            let bodies = [
                r#"{"id":"x","object":"chat.completion","choices":[{"index":0,"message":{"role":"assistant","content":"{\"Action\": \"Explore\"}"},"finish_reason":"stop"}],"usage":{"prompt_tokens":12,"completion_tokens":9}}"#,
                r#"{"choices":[{"message":{"content":null,"refusal":"no"}}]}"#,
                r#"{"error":{"message":"Unsupported parameter: 'max_tokens'","type":"invalid_request_error"}}"#,
                r#"{"choices":[]}"#,
            ];
            for (i, b) in bodies.iter().enumerate() {
                put(&format!("body{i}"), b.as_bytes())?;
            }
        }
        "cassette" => {
            use instructnav_models::cassette::{request_hash, Entry};
            use instructnav_models::{ChatMessage, ChatRequest, Completion, Role};
            let request = ChatRequest {
                messages: vec![ChatMessage::text(Role::User, "Find the sofa.")],
                options: Default::default(),
            };
            let entry = Entry {
                hash: request_hash(&request),
                backend: "remote:test".into(),
                request,
                response: Completion {
                    text: r#"{"Action": "Explore"}"#.into(),
                    prompt_tokens: Some(5),
                    completion_tokens: Some(3),
                },
            };
            let line = serde_json::to_string(&entry)?;
            put("one", format!("{line}\n").as_bytes())?;
            put("two", format!("{line}\n\n{line}\n").as_bytes())?;
        }
        "gguf" => {
            #[cfg(feature = "candle")]
            for model in ["llama", "gpt2"] {
                put(
                    &format!("tokenizer-{model}.gguf"),
                    &crate::models::tokenizer_gguf(model),
                )?;
            }
            put("empty-v3.gguf", &empty_gguf(3))?;
            put("empty-v1.gguf", &empty_gguf(1))?;
        }
        "tokenizer" => {
            let texts = [
                "Find the sofa.",
                "<start_of_turn>user\nI am thirsty<end_of_turn>\n<start_of_turn>model\n",
                "<|begin_of_text|><|start_header_id|>user<|end_header_id|>\n\nexit the bedroom<|eot_id|>",
                "  spaces\t\ttabs\n\n\nnewlines  ",
                "ünïcödé 家 🙂 \u{200b}",
            ];
            for (i, t) in texts.iter().enumerate() {
                put(&format!("text{i}"), t.as_bytes())?;
            }
        }
        other => anyhow::bail!("no target {other:?}"),
    }
    Ok(n)
}

/// A GGUF of `version` with one string key and one small F32 tensor.
fn empty_gguf(version: u32) -> Vec<u8> {
    let wide = version >= 2;
    let len = |b: &mut Vec<u8>, n: u64| {
        if wide {
            b.extend(n.to_le_bytes())
        } else {
            b.extend((n as u32).to_le_bytes())
        }
    };
    let mut b = b"GGUF".to_vec();
    b.extend(version.to_le_bytes());
    len(&mut b, 1);
    len(&mut b, 1);
    len(&mut b, 20);
    b.extend(b"general.architecture");
    b.extend(8u32.to_le_bytes());
    len(&mut b, 6);
    b.extend(b"gemma3");
    len(&mut b, 1);
    b.extend(b"w");
    b.extend(1u32.to_le_bytes());
    len(&mut b, 4);
    b.extend(0u32.to_le_bytes());
    b.extend(0u64.to_le_bytes());
    b.resize(b.len().div_ceil(32) * 32 + 16, 0);
    b
}
