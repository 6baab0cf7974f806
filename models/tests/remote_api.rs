//! Today's chat-completions API against a real HTTP server on 127.0.0.1 that answers as OpenAI's
//! does: reasoning models refuse `max_tokens` and sampling parameters, some models refuse strict
//! `json_schema` or `json_object`, and a refused request's error names the endpoint and the
//! server's reason but never the key.

use instructnav_models::remote::{AnswerFormat, RemoteBackend, RemoteConfig};
use instructnav_models::{ChatMessage, ChatRequest, GenerateOptions, Role, TextBackend};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Every request body the server saw.
type Seen = Arc<Mutex<Vec<serde_json::Value>>>;

const OK: &str = r#"{"id":"x","object":"chat.completion","choices":[{"index":0,"message":{"role":"assistant","content":"{\"Reason\": \"r\", \"Action\": \"Explore\", \"Landmark\": \"\", \"Flag\": false}"},"finish_reason":"stop"}],"usage":{"prompt_tokens":12,"completion_tokens":9}}"#;

/// OpenAI's 400 body for a parameter it does not take.
fn refusal(param: &str, message: &str) -> String {
    serde_json::json!({"error": {"message": message, "type": "invalid_request_error", "param": param, "code": "unsupported_parameter"}}).to_string()
}

/// A real server on an ephemeral loopback port answering each request body with `answer`
/// (status, body), for up to 12 requests or 20 s.
fn serve(answer: impl Fn(&serde_json::Value) -> (u16, String) + Send + 'static) -> (String, Seen) {
    let server = tiny_http::Server::http("127.0.0.1:0").unwrap();
    let port = server.server_addr().to_ip().unwrap().port();
    let seen: Seen = Arc::new(Mutex::new(Vec::new()));
    let log = seen.clone();
    std::thread::spawn(move || {
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        for _ in 0..12 {
            let Ok(Some(mut rq)) =
                server.recv_timeout(deadline.saturating_duration_since(std::time::Instant::now()))
            else {
                return;
            };
            let mut text = String::new();
            rq.as_reader().read_to_string(&mut text).unwrap();
            let body: serde_json::Value = serde_json::from_str(&text).unwrap();
            let (status, reply) = answer(&body);
            log.lock().unwrap().push(body);
            let json = tiny_http::Header::from_bytes("content-type", "application/json").unwrap();
            let _ = rq.respond(
                tiny_http::Response::from_string(reply)
                    .with_status_code(status)
                    .with_header(json),
            );
        }
    });
    (format!("http://127.0.0.1:{port}/v1"), seen)
}

fn config(base: &str) -> RemoteConfig {
    RemoteConfig {
        timeout_s: 5.0,
        max_retries: 2,
        backoff_ms: 20,
        json_schema: true,
        ..RemoteConfig::openai(base, "o-test")
    }
}

fn request() -> ChatRequest {
    ChatRequest {
        messages: vec![ChatMessage::text(
            Role::User,
            "Find the sofa. Answer in JSON.",
        )],
        options: GenerateOptions {
            json_schema: Some(serde_json::json!({"type": "object"})),
            seed: Some(7),
            ..GenerateOptions::default()
        },
    }
}

/// What a reasoning model's endpoint says to the classic form.
fn reasoning_endpoint(body: &serde_json::Value) -> (u16, String) {
    if body.get("max_tokens").is_some() {
        return (400, refusal("max_tokens", "Unsupported parameter: 'max_tokens' is not supported with this model. Use 'max_completion_tokens' instead."));
    }
    for p in ["temperature", "top_p", "seed"] {
        if body.get(p).is_some() {
            return (
                400,
                refusal(
                    p,
                    &format!("Unsupported parameter: '{p}' is not supported with this model."),
                ),
            );
        }
    }
    (200, OK.into())
}

#[test]
fn reasoning_models_get_max_completion_tokens_and_no_sampling() {
    let (base, seen) = serve(reasoning_endpoint);
    let mut c = config(&base);
    c.reasoning = true;
    c.reasoning_effort = Some("low".into());
    let mut b = RemoteBackend::new(c).unwrap();
    let answer = b.generate(&request()).unwrap();
    assert!(answer.text.contains("Explore"));
    let seen = seen.lock().unwrap();
    assert_eq!(seen.len(), 1, "accepted at the first try");
    let body = &seen[0];
    assert_eq!(body["max_completion_tokens"], request().options.max_tokens);
    assert_eq!(body["reasoning_effort"], "low");
    assert!(body.get("temperature").is_none() && body.get("top_p").is_none());
}

#[test]
fn a_400_asking_for_max_completion_tokens_switches_to_the_reasoning_form() {
    let (base, seen) = serve(reasoning_endpoint);
    let mut b = RemoteBackend::new(config(&base)).unwrap();
    assert!(b.generate(&request()).is_ok());
    assert!(b.generate(&request()).is_ok());
    let seen = seen.lock().unwrap();
    assert_eq!(
        seen.len(),
        3,
        "one refusal, then the reasoning form at once and from then on"
    );
    assert!(seen[0].get("max_tokens").is_some());
    assert!(seen[1].get("max_completion_tokens").is_some() && seen[1].get("temperature").is_none());
    assert!(seen[2].get("max_completion_tokens").is_some());
}

#[test]
fn the_answer_format_degrades_from_schema_to_object_to_plain() {
    // A model that takes neither structured format; the prompt alone must ask for JSON.
    let (base, seen) = serve(|body| {
        match body["response_format"]["type"].as_str() {
        Some("json_schema") => (400, refusal("response_format", "Invalid parameter: 'response_format' of type 'json_schema' is not supported with this model.")),
        Some("json_object") => (400, refusal("response_format", "Invalid parameter: 'response_format' of type 'json_object' is not supported with this model.")),
        _ => (200, OK.into()),
    }
    });
    let mut b = RemoteBackend::new(config(&base)).unwrap();
    assert_eq!(b.answer_format(), AnswerFormat::JsonSchema);
    assert!(b.generate(&request()).unwrap().text.contains("Explore"));
    assert_eq!(b.answer_format(), AnswerFormat::Plain);
    assert!(b.generate(&request()).is_ok());
    let kinds: Vec<Option<String>> = seen
        .lock()
        .unwrap()
        .iter()
        .map(|b| b["response_format"]["type"].as_str().map(String::from))
        .collect();
    assert_eq!(
        kinds,
        [
            Some("json_schema".into()),
            Some("json_object".into()),
            None,
            None
        ]
    );

    // A server that takes json_object stops there.
    let (base, _) = serve(|body| match body["response_format"]["type"].as_str() {
        Some("json_schema") => (
            400,
            refusal("response_format", "json_schema is not supported"),
        ),
        _ => (200, OK.into()),
    });
    let mut b = RemoteBackend::new(config(&base)).unwrap();
    assert!(b.generate(&request()).is_ok());
    assert_eq!(b.answer_format(), AnswerFormat::JsonObject);
}

#[test]
fn a_refused_request_names_the_endpoint_and_the_reason_never_the_key() {
    // SAFETY of the test: only this test reads the variable.
    unsafe { std::env::set_var("INSTRUCTNAV_API_TEST_KEY", "sk-never-shown-42") };
    let (base, _) = serve(|_| {
        (
            403,
            r#"{"error":{"message":"The model `o-test` does not exist or you do not have access to it."}}"#.into(),
        )
    });
    let mut c = config(&base);
    c.api_key_env = Some("INSTRUCTNAV_API_TEST_KEY".into());
    let mut b = RemoteBackend::new(c).unwrap();
    let e = b.generate(&request()).unwrap_err().to_string();
    assert!(e.contains(&base) && e.contains("403"), "{e}");
    assert!(
        e.contains("does not exist or you do not have access"),
        "{e}"
    );
    assert!(!e.contains("sk-never-shown-42"), "{e}");
}

/// A 100 MB answer is refused after `max_response_bytes`, never read whole; the error names the
/// key.
#[test]
fn an_oversized_body_is_an_error_naming_the_cap() {
    let server = tiny_http::Server::http("127.0.0.1:0").unwrap();
    let port = server.server_addr().to_ip().unwrap().port();
    std::thread::spawn(move || {
        if let Ok(Some(rq)) = server.recv_timeout(Duration::from_secs(20)) {
            let body = std::io::Read::take(std::io::repeat(b' '), 100 << 20);
            let _ = rq.respond(tiny_http::Response::new(
                200.into(),
                vec![tiny_http::Header::from_bytes("content-type", "application/json").unwrap()],
                body,
                Some(100 << 20),
                None,
            ));
        }
    });
    let mut c = config(&format!("http://127.0.0.1:{port}/v1"));
    c.max_response_bytes = 1 << 20;
    let mut b = RemoteBackend::new(c).unwrap();
    let e = b.generate(&request()).unwrap_err().to_string();
    assert!(
        e.contains("max_response_bytes") && e.contains("1048576"),
        "{e}"
    );
}

/// A connection reset in the middle of the body is retried like no answer; the next answer is
/// used.
#[test]
fn a_body_cut_off_mid_way_is_retried() {
    use std::io::{Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    std::thread::spawn(move || {
        for n in 0..2 {
            let Ok((mut s, _)) = listener.accept() else {
                return;
            };
            // Read the request head and its body (Content-Length), then answer.
            let mut req = Vec::new();
            let mut buf = [0u8; 4096];
            loop {
                let k = s.read(&mut buf).unwrap_or(0);
                req.extend_from_slice(&buf[..k]);
                let text = String::from_utf8_lossy(&req).to_string();
                if let Some(end) = text.find("\r\n\r\n") {
                    let len = text
                        .lines()
                        .find_map(|l| {
                            l.to_ascii_lowercase()
                                .strip_prefix("content-length:")
                                .map(|v| v.trim().parse::<usize>().unwrap())
                        })
                        .unwrap_or(0);
                    if req.len() >= end + 4 + len {
                        break;
                    }
                }
                if k == 0 {
                    break;
                }
            }
            let head = |len: usize| {
                format!("HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ncontent-length: {len}\r\nconnection: close\r\n\r\n")
            };
            if n == 0 {
                // Promise the whole answer, send a third of it, and hang up.
                let _ = s.write_all(head(OK.len()).as_bytes());
                let _ = s.write_all(&OK.as_bytes()[..OK.len() / 3]);
            } else {
                let _ = s.write_all(head(OK.len()).as_bytes());
                let _ = s.write_all(OK.as_bytes());
            }
            let _ = s.flush();
        }
    });
    let mut b = RemoteBackend::new(config(&format!("http://127.0.0.1:{port}/v1"))).unwrap();
    let answer = b.generate(&request()).unwrap();
    assert!(answer.text.contains("Explore"));
}
