//! The models' own chat templates (`tests/templates/*.jinja`: the `chat_template` their
//! `tokenizer_config.json` ship) rendered by our minijinja environment give the prompt format their
//! model cards document, for one conversation (a system message, two user turns, an assistant
//! turn); a template that raises or does not parse is an error naming where it came from.

use instructnav_models::local::template::{from_jinja_file, from_tokenizer_config, ChatTemplate};
use instructnav_models::{ChatMessage, ChatRequest, GenerateOptions, Role};
use std::path::{Path, PathBuf};

fn file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/templates")
        .join(name)
}

fn conversation(system: bool) -> ChatRequest {
    let mut messages = Vec::new();
    if system {
        messages.push(ChatMessage::text(
            Role::System,
            "You are a helpful assistant",
        ));
    }
    messages.extend([
        ChatMessage::text(Role::User, "Hello"),
        ChatMessage::text(Role::Assistant, "Hi there"),
        ChatMessage::text(Role::User, "Who are you"),
    ]);
    ChatRequest {
        messages,
        options: GenerateOptions::default(),
    }
}

fn render(name: &str, bos: &str, eos: &str, system: bool) -> String {
    let t = from_jinja_file(&file(name), bos, eos).unwrap();
    ChatTemplate::Jinja(t)
        .render(&conversation(system))
        .unwrap()
}

#[test]
fn llama_3_1() {
    assert_eq!(
        render("llama-3.1.jinja", "<|begin_of_text|>", "<|eot_id|>", true),
        "<|begin_of_text|><|start_header_id|>system<|end_header_id|>\n\n\
         Cutting Knowledge Date: December 2023\nToday Date: 26 Jul 2024\n\n\
         You are a helpful assistant<|eot_id|>\
         <|start_header_id|>user<|end_header_id|>\n\nHello<|eot_id|>\
         <|start_header_id|>assistant<|end_header_id|>\n\nHi there<|eot_id|>\
         <|start_header_id|>user<|end_header_id|>\n\nWho are you<|eot_id|>\
         <|start_header_id|>assistant<|end_header_id|>\n\n"
    );
}

#[test]
fn gemma_3_folds_the_system_message_into_the_first_user_turn() {
    assert_eq!(
        render("gemma-3.jinja", "<bos>", "<eos>", true),
        "<bos><start_of_turn>user\nYou are a helpful assistant\n\nHello<end_of_turn>\n\
         <start_of_turn>model\nHi there<end_of_turn>\n\
         <start_of_turn>user\nWho are you<end_of_turn>\n\
         <start_of_turn>model\n"
    );
    // The built-in fallback writes the same turns (the tokenizer adds <bos> itself).
    let built_in = ChatTemplate::named("gemma3")
        .unwrap()
        .render(&conversation(true))
        .unwrap();
    assert_eq!(
        format!("<bos>{built_in}"),
        render("gemma-3.jinja", "<bos>", "<eos>", true)
    );
}

#[test]
fn qwen_2_5_chatml_with_its_default_system_message() {
    assert_eq!(
        render("qwen2.5.jinja", "", "<|im_end|>", true),
        "<|im_start|>system\nYou are a helpful assistant<|im_end|>\n\
         <|im_start|>user\nHello<|im_end|>\n\
         <|im_start|>assistant\nHi there<|im_end|>\n\
         <|im_start|>user\nWho are you<|im_end|>\n\
         <|im_start|>assistant\n"
    );
    assert!(render("qwen2.5.jinja", "", "<|im_end|>", false).starts_with(
        "<|im_start|>system\nYou are Qwen, created by Alibaba Cloud. You are a helpful assistant.<|im_end|>\n<|im_start|>user\nHello"
    ));
}

#[test]
fn phi_3_5() {
    assert_eq!(
        render("phi-3.5.jinja", "<s>", "<|endoftext|>", true),
        "<|system|>\nYou are a helpful assistant<|end|>\n<|user|>\nHello<|end|>\n\
         <|assistant|>\nHi there<|end|>\n<|user|>\nWho are you<|end|>\n<|assistant|>\n"
    );
}

#[test]
fn mistral_nemo_puts_the_system_message_in_the_last_user_turn() {
    assert_eq!(
        render("mistral-nemo.jinja", "<s>", "</s>", true),
        "<s>[INST]Hello[/INST]Hi there</s>[INST]You are a helpful assistant\n\nWho are you[/INST]"
    );
}

#[test]
fn templates_that_raise_or_do_not_parse_name_their_origin() {
    // Gemma 3 refuses two user turns in a row.
    let t = ChatTemplate::Jinja(from_jinja_file(&file("gemma-3.jinja"), "<bos>", "<eos>").unwrap());
    let two_users = ChatRequest {
        messages: vec![
            ChatMessage::text(Role::User, "a"),
            ChatMessage::text(Role::User, "b"),
        ],
        options: GenerateOptions::default(),
    };
    let e = t.render(&two_users).unwrap_err().to_string();
    assert!(
        e.contains("gemma-3.jinja") && e.contains("Conversation roles must alternate"),
        "{e}"
    );
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.jinja");
    std::fs::write(&bad, "{% for m in messages %}{{ m.content }").unwrap();
    let e = from_jinja_file(&bad, "", "").unwrap_err().to_string();
    assert!(e.contains("bad.jinja"), "{e}");
    // tokenizer_config.json: the template, named templates, AddedToken-style special tokens.
    let cfg = dir.path().join("tokenizer_config.json");
    let phi = std::fs::read_to_string(file("phi-3.5.jinja")).unwrap();
    std::fs::write(
        &cfg,
        serde_json::json!({
            "chat_template": [{"name": "tool_use", "template": "x"}, {"name": "default", "template": phi}],
            "bos_token": {"content": "<s>", "lstrip": false},
            "eos_token": "<|endoftext|>",
        })
        .to_string(),
    )
    .unwrap();
    let t = from_tokenizer_config(&cfg).unwrap();
    assert_eq!(
        (t.bos_token.as_str(), t.eos_token.as_str()),
        ("<s>", "<|endoftext|>")
    );
    assert!(ChatTemplate::Jinja(t)
        .render(&conversation(false))
        .unwrap()
        .starts_with("<|user|>\nHello<|end|>"));
    std::fs::write(&cfg, "{\"bos_token\": \"<s>\"}").unwrap();
    let e = from_tokenizer_config(&cfg).unwrap_err().to_string();
    assert!(
        e.contains("tokenizer_config.json") && e.contains("chat_template"),
        "{e}"
    );
}
