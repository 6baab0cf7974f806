//! The remote backend against a real HTTP server on 127.0.0.1 speaking the OpenAI wire format:
//! success, 429 then success, timeout, garbage body, and the cassette recording and replaying it.

use instructnav_models::cassette::{Recorder, Replay};
use instructnav_models::remote::{RemoteBackend, RemoteConfig};
use instructnav_models::{
    BackendError, ChatMessage, ChatRequest, GenerateOptions, Role, TextBackend,
};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What the test server does with the n-th request.
#[derive(Clone, Copy)]
enum Reply {
    Ok,
    TooMany,
    /// 429 with `Retry-After: 1`.
    RetryAfter,
    Sleep(u64),
    Garbage,
}

/// `(url, body, authorization header)` of every request the server saw.
type Seen = Arc<Mutex<Vec<(String, String, Option<String>)>>>;

struct Server {
    base: String,
    seen: Seen,
}

/// A real server on an ephemeral loopback port, answering `script` in order, then Ok; it stops after
/// `script.len() + 4` requests or 20 s.
fn serve(script: Vec<Reply>) -> Server {
    let server = tiny_http::Server::http("127.0.0.1:0").unwrap();
    let port = server.server_addr().to_ip().unwrap().port();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let log = seen.clone();
    std::thread::spawn(move || {
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        for n in 0..script.len() + 4 {
            let Ok(Some(mut rq)) =
                server.recv_timeout(deadline.saturating_duration_since(std::time::Instant::now()))
            else {
                return;
            };
            let mut body = String::new();
            rq.as_reader().read_to_string(&mut body).unwrap();
            let auth = rq
                .headers()
                .iter()
                .find(|h| h.field.equiv("authorization"))
                .map(|h| h.value.to_string());
            log.lock().unwrap().push((rq.url().to_string(), body, auth));
            let json = tiny_http::Header::from_bytes("content-type", "application/json").unwrap();
            let ok = r#"{"id":"x","object":"chat.completion","choices":[{"index":0,"message":{"role":"assistant","content":"{\"Reason\": \"r\", \"Action\": \"Explore\", \"Landmark\": \"\", \"Flag\": false}"},"finish_reason":"stop"}],"usage":{"prompt_tokens":12,"completion_tokens":9}}"#;
            let resp = match script.get(n).copied().unwrap_or(Reply::Ok) {
                Reply::Ok => tiny_http::Response::from_string(ok).with_header(json),
                Reply::TooMany => tiny_http::Response::from_string(r#"{"error":"rate limited"}"#)
                    .with_status_code(429)
                    .with_header(json),
                Reply::RetryAfter => tiny_http::Response::from_string(r#"{"error":"slow down"}"#)
                    .with_status_code(429)
                    .with_header(json)
                    .with_header(tiny_http::Header::from_bytes("retry-after", "1").unwrap()),
                Reply::Garbage => {
                    tiny_http::Response::from_string("<html>502 gateway</html>").with_header(json)
                }
                Reply::Sleep(ms) => {
                    std::thread::sleep(Duration::from_millis(ms));
                    tiny_http::Response::from_string(ok).with_header(json)
                }
            };
            let _ = rq.respond(resp);
        }
    });
    Server {
        base: format!("http://127.0.0.1:{port}/v1"),
        seen,
    }
}

fn config(base: &str, timeout_s: f64) -> RemoteConfig {
    RemoteConfig {
        api_key_env: Some("INSTRUCTNAV_TEST_KEY".into()),
        timeout_s,
        max_retries: 3,
        backoff_ms: 20,
        json_schema: true,
        max_concurrency: 1,
        ..RemoteConfig::openai(base, "test-model")
    }
}

fn request() -> ChatRequest {
    ChatRequest {
        messages: vec![ChatMessage::text(Role::User, "Find the sofa.")],
        options: GenerateOptions {
            json_schema: Some(serde_json::json!({"type": "object"})),
            ..GenerateOptions::default()
        },
    }
}

#[test]
fn remote_backend_against_a_real_loopback_server() {
    // SAFETY of the test: only this test reads the variable.
    unsafe { std::env::set_var("INSTRUCTNAV_TEST_KEY", "sk-test-secret") };

    // Success: the wire format, the key header, the JSON schema.
    let s = serve(vec![Reply::Ok]);
    let mut b = RemoteBackend::new(config(&s.base, 5.0)).unwrap();
    let c = b.generate(&request()).unwrap();
    assert!(c.text.contains("\"Action\": \"Explore\""));
    assert_eq!((c.prompt_tokens, c.completion_tokens), (Some(12), Some(9)));
    let (url, body, auth) = s.seen.lock().unwrap()[0].clone();
    assert_eq!(url, "/v1/chat/completions");
    let body: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(body["model"], "test-model");
    assert_eq!(body["messages"][0]["content"], "Find the sofa.");
    assert_eq!(body["response_format"]["type"], "json_schema");
    assert_eq!(auth.as_deref(), Some("Bearer sk-test-secret"));

    // 429 twice, then success: retried with backoff.
    let s = serve(vec![Reply::TooMany, Reply::TooMany, Reply::Ok]);
    let mut b = RemoteBackend::new(config(&s.base, 5.0)).unwrap();
    assert!(b.generate(&request()).is_ok());
    assert_eq!(s.seen.lock().unwrap().len(), 3);

    // 429 with Retry-After: the client waits the server's second, not its own 20 ms backoff.
    let s = serve(vec![Reply::RetryAfter, Reply::Ok]);
    let mut b = RemoteBackend::new(config(&s.base, 5.0)).unwrap();
    let t0 = std::time::Instant::now();
    assert!(b.generate(&request()).is_ok());
    assert!(
        t0.elapsed() >= Duration::from_millis(950),
        "{:?}",
        t0.elapsed()
    );
    assert_eq!(s.seen.lock().unwrap().len(), 2);

    // Always 429: a clear error after the bounded retries.
    let s = serve(vec![Reply::TooMany; 8]);
    let mut b = RemoteBackend::new(config(&s.base, 5.0)).unwrap();
    match b.generate(&request()) {
        Err(BackendError::Http {
            status: 429,
            attempts: 4,
            url,
            ..
        }) => assert!(url.ends_with("/v1/chat/completions")),
        other => panic!("{other:?}"),
    }

    // Timeout.
    let s = serve(vec![Reply::Sleep(1500)]);
    let mut b = RemoteBackend::new(config(&s.base, 0.3)).unwrap();
    match b.generate(&request()) {
        Err(e @ BackendError::Timeout { .. }) => assert!(e.to_string().contains("127.0.0.1")),
        other => panic!("{other:?}"),
    }

    // Garbage body.
    let s = serve(vec![Reply::Garbage]);
    let mut b = RemoteBackend::new(config(&s.base, 5.0)).unwrap();
    match b.generate(&request()) {
        Err(e @ BackendError::BadResponse { .. }) => assert!(e.to_string().contains("502 gateway")),
        other => panic!("{other:?}"),
    }

    // Unreachable endpoint (nothing listens on port 9 of loopback).
    let mut c = config("http://127.0.0.1:9/v1", 2.0);
    c.max_retries = 1;
    let mut b = RemoteBackend::new(c).unwrap();
    assert!(matches!(
        b.generate(&request()),
        Err(BackendError::Unreachable { .. })
    ));

    // A missing key variable names it.
    let mut c = config(&s.base, 1.0);
    c.api_key_env = Some("INSTRUCTNAV_NO_SUCH_KEY".into());
    match RemoteBackend::new(c) {
        Err(e) => assert!(e.to_string().contains("INSTRUCTNAV_NO_SUCH_KEY")),
        Ok(_) => panic!("expected an error"),
    }

    // Record through the cassette, then replay with no server at all; the key is never written.
    let dir = std::env::temp_dir().join(format!("instructnav-cassette-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("run.jsonl");
    let s = serve(vec![Reply::Ok]);
    let mut rec = Recorder::new(RemoteBackend::new(config(&s.base, 5.0)).unwrap(), &file).unwrap();
    let live = rec.generate(&request()).unwrap();
    let text = std::fs::read_to_string(&file).unwrap();
    assert!(
        !text.contains("sk-test-secret"),
        "the API key must never reach a cassette"
    );
    let mut replay = Replay::load(&file).unwrap();
    assert_eq!(replay.len(), 1);
    assert_eq!(replay.generate(&request()).unwrap(), live);
    let mut other = request();
    other.messages[0] = ChatMessage::text(Role::User, "Find the bed.");
    match replay.generate(&other) {
        Err(e @ BackendError::CassetteMiss { .. }) => assert!(e.to_string().contains("run.jsonl")),
        r => panic!("{r:?}"),
    }
    std::fs::write(&file, "not json\n").unwrap();
    assert!(Replay::load(&file)
        .unwrap_err()
        .to_string()
        .contains("line 1"));
    std::fs::remove_dir_all(&dir).ok();
}
