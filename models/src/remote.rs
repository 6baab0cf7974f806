//! OpenAI-compatible and Azure OpenAI chat endpoints.
//!
//! OpenAI-compatible: `POST {base_url}/chat/completions` with `{"model", "messages", ...}` and a
//! `Bearer` key. Azure: `POST {endpoint}/openai/deployments/{deployment}/chat/completions?api-version=V`
//! with an `api-key` header (as the authors' code used). Images go as base64 PNG data URLs; a JSON
//! schema goes as `response_format` where the server supports it. The API key is read from the
//! environment variable the config names, at construction, and is never logged or recorded.
//! Retries: 429, 5xx, connection errors and bodies cut off mid-way are retried up to
//! `max_retries` times with jittered exponential backoff, within the request's deadline. A body
//! over `max_response_bytes` is an error and is never read whole.
//!
//! Today's API: reasoning models (`reasoning = true`) get `max_completion_tokens` and no sampling
//! parameters, which they reject; a 400 that asks for `max_completion_tokens` switches to that form
//! by itself. The answer format degrades step by step when a server says it cannot do one:
//! strict `json_schema`, then `json_object`, then plain text (the DCoN parser reads all three),
//! remembered for the backend's later requests.

use crate::chat::{ChatRequest, Completion, Part, TextBackend};
use crate::BackendError;
use serde::Deserialize;
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Flavour {
    Openai,
    Azure,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteConfig {
    pub flavour: Flavour,
    /// OpenAI-compatible base URL, e.g. `https://api.openai.com/v1` or `http://127.0.0.1:8080/v1`.
    #[serde(default)]
    pub base_url: Option<String>,
    #[serde(default)]
    pub model: Option<String>,
    /// Azure: `https://NAME.openai.azure.com`, the deployment and the api-version.
    #[serde(default)]
    pub endpoint: Option<String>,
    #[serde(default)]
    pub deployment: Option<String>,
    #[serde(default)]
    pub api_version: Option<String>,
    /// Environment variable holding the key (none for local servers that need no key).
    #[serde(default)]
    pub api_key_env: Option<String>,
    #[serde(default = "default_timeout")]
    pub timeout_s: f64,
    #[serde(default = "default_retries")]
    pub max_retries: u32,
    #[serde(default = "default_backoff")]
    pub backoff_ms: u64,
    /// Send `response_format` with the JSON schema when the request has one.
    #[serde(default)]
    pub json_schema: bool,
    /// Requests in flight at once when threads share the endpoint (`instructnav bench`).
    #[serde(default = "default_concurrency")]
    pub max_concurrency: usize,
    /// A reasoning model (OpenAI o-series, GPT-5): `max_completion_tokens` instead of
    /// `max_tokens`, no `temperature` / `top_p` / `seed`.
    #[serde(default)]
    pub reasoning: bool,
    /// `reasoning_effort` for a reasoning model (`"minimal"`, `"low"`, `"medium"`, `"high"`).
    #[serde(default)]
    pub reasoning_effort: Option<String>,
    /// The largest response body read, bytes: a larger one is an error, never held in memory.
    #[serde(default = "default_max_response_bytes")]
    pub max_response_bytes: u64,
}

fn default_max_response_bytes() -> u64 {
    4 << 20
}

impl RemoteConfig {
    /// An OpenAI-compatible endpoint at `base_url` serving `model`, no key, every other key at the
    /// default a backend file would get.
    pub fn openai(base_url: &str, model: &str) -> Self {
        RemoteConfig {
            flavour: Flavour::Openai,
            base_url: Some(base_url.to_string()),
            model: Some(model.to_string()),
            endpoint: None,
            deployment: None,
            api_version: None,
            api_key_env: None,
            timeout_s: default_timeout(),
            max_retries: default_retries(),
            backoff_ms: default_backoff(),
            json_schema: false,
            max_concurrency: default_concurrency(),
            reasoning: false,
            reasoning_effort: None,
            max_response_bytes: default_max_response_bytes(),
        }
    }
}

/// How the answer's format is asked for, from the strictest down.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AnswerFormat {
    /// `response_format: {type: json_schema, strict: true}` with the request's schema.
    JsonSchema,
    /// `response_format: {type: json_object}`.
    JsonObject,
    /// No `response_format`: the prompt alone asks for JSON.
    Plain,
}

impl AnswerFormat {
    fn weaker(self) -> Option<Self> {
        match self {
            AnswerFormat::JsonSchema => Some(AnswerFormat::JsonObject),
            AnswerFormat::JsonObject => Some(AnswerFormat::Plain),
            AnswerFormat::Plain => None,
        }
    }
}

/// Whether a 400 body says the server cannot do the answer format we asked for.
fn rejects_format(body: &str) -> bool {
    let b = body.to_ascii_lowercase();
    b.contains("response_format") || b.contains("json_schema") || b.contains("json_object")
}

/// Whether a 400 body says the model wants `max_completion_tokens` (a reasoning model).
fn wants_completion_tokens(body: &str) -> bool {
    body.to_ascii_lowercase().contains("max_completion_tokens")
}

fn default_concurrency() -> usize {
    4
}

fn default_timeout() -> f64 {
    30.0
}
fn default_retries() -> u32 {
    3
}
fn default_backoff() -> u64 {
    250
}

pub struct RemoteBackend {
    cfg: RemoteConfig,
    url: String,
    key: Option<String>,
    agent: ureq::Agent,
    jitter: u64,
    /// The strictest answer format the server has not refused.
    format: AnswerFormat,
}

impl RemoteBackend {
    pub fn new(cfg: RemoteConfig) -> Result<Self, BackendError> {
        let bad = |m: &str| BackendError::Config {
            file: "<remote>".into(),
            message: m.into(),
        };
        let url = match cfg.flavour {
            Flavour::Openai => {
                let base = cfg
                    .base_url
                    .as_deref()
                    .ok_or_else(|| bad("flavour openai needs base_url"))?;
                cfg.model
                    .as_deref()
                    .ok_or_else(|| bad("flavour openai needs model"))?;
                format!("{}/chat/completions", base.trim_end_matches('/'))
            }
            Flavour::Azure => {
                let e = cfg
                    .endpoint
                    .as_deref()
                    .ok_or_else(|| bad("flavour azure needs endpoint"))?;
                let d = cfg
                    .deployment
                    .as_deref()
                    .ok_or_else(|| bad("flavour azure needs deployment"))?;
                let v = cfg
                    .api_version
                    .as_deref()
                    .ok_or_else(|| bad("flavour azure needs api_version"))?;
                format!(
                    "{}/openai/deployments/{d}/chat/completions?api-version={v}",
                    e.trim_end_matches('/')
                )
            }
        };
        let key = match &cfg.api_key_env {
            Some(var) => Some(
                std::env::var(var).map_err(|_| BackendError::MissingKey { var: var.clone() })?,
            ),
            None => None,
        };
        // ring rather than rustls' aws-lc default: no C/cmake toolchain needed to build the robot image.
        // rustls marks it deprecated only for lacking post-quantum key exchange.
        #[allow(deprecated)]
        let tls = ureq::tls::TlsConfig::builder()
            .unversioned_rustls_crypto_provider(Arc::new(rustls::crypto::ring::default_provider()))
            .build();
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_global(Some(Duration::from_secs_f64(cfg.timeout_s.max(0.001))))
            .tls_config(tls)
            .build()
            .into();
        let format = if cfg.json_schema {
            AnswerFormat::JsonSchema
        } else {
            AnswerFormat::Plain
        };
        Ok(Self {
            cfg,
            url,
            key,
            agent,
            jitter: 0x2545_F491_4F6C_DD1D,
            format,
        })
    }

    pub fn url(&self) -> &str {
        &self.url
    }

    /// The answer format the next request asks for.
    pub fn answer_format(&self) -> AnswerFormat {
        self.format
    }

    /// The request body in the chat-completions wire format.
    pub fn body(&self, req: &ChatRequest) -> serde_json::Value {
        let messages: Vec<serde_json::Value> = req
            .messages
            .iter()
            .map(|m| {
                let only_text = m.parts.iter().all(|p| matches!(p, Part::Text { .. }));
                let content = if only_text {
                    serde_json::Value::String(
                        m.parts
                            .iter()
                            .map(|p| match p {
                                Part::Text { text } => text.as_str(),
                                Part::ImagePng { .. } => "",
                            })
                            .collect::<Vec<_>>()
                            .join("\n"),
                    )
                } else {
                    m.parts
                        .iter()
                        .map(|p| match p {
                            Part::Text { text } => serde_json::json!({"type": "text", "text": text}),
                            Part::ImagePng { base64 } => {
                                serde_json::json!({"type": "image_url", "image_url": {"url": format!("data:image/png;base64,{base64}")}})
                            }
                        })
                        .collect()
                };
                serde_json::json!({"role": m.role, "content": content})
            })
            .collect();
        let o = &req.options;
        let mut body = serde_json::json!({ "messages": messages });
        let obj = body.as_object_mut().expect("object");
        if self.cfg.reasoning {
            // Reasoning models reject max_tokens and every sampling parameter; their budget
            // covers the hidden reasoning too.
            obj.insert("max_completion_tokens".into(), o.max_tokens.into());
            if let Some(e) = &self.cfg.reasoning_effort {
                obj.insert("reasoning_effort".into(), e.clone().into());
            }
        } else {
            obj.insert("max_tokens".into(), o.max_tokens.into());
            obj.insert("temperature".into(), o.temperature.into());
            obj.insert("top_p".into(), o.top_p.into());
            if let Some(s) = o.seed {
                obj.insert("seed".into(), s.into());
            }
        }
        if let Some(m) = &self.cfg.model {
            obj.insert("model".into(), m.clone().into());
        }
        if !o.stop.is_empty() {
            obj.insert("stop".into(), o.stop.clone().into());
        }
        match (self.format, &o.json_schema) {
            (AnswerFormat::JsonSchema, Some(schema)) => {
                obj.insert(
                    "response_format".into(),
                    serde_json::json!({"type": "json_schema", "json_schema": {"name": "answer", "schema": schema, "strict": true}}),
                );
            }
            (AnswerFormat::JsonObject, Some(_)) => {
                obj.insert(
                    "response_format".into(),
                    serde_json::json!({"type": "json_object"}),
                );
            }
            _ => {}
        }
        body
    }

    /// After a 400 with `body`: the request form to switch to and why, if the server named one
    /// we can give (a weaker answer format, `max_completion_tokens`).
    fn adapt(&mut self, body: &str, req: &ChatRequest) -> Option<String> {
        if !self.cfg.reasoning && wants_completion_tokens(body) {
            self.cfg.reasoning = true;
            return Some(
                "the model wants max_completion_tokens: sending the reasoning-model form \
                 (set reasoning = true in [remote] to start with it)"
                    .into(),
            );
        }
        if req.options.json_schema.is_some() && rejects_format(body) {
            let next = self.format.weaker()?;
            let was = self.format;
            self.format = next;
            return Some(format!(
                "the server refused response_format {was:?}: asking for {next:?} from now on"
            ));
        }
        None
    }

    fn backoff(&mut self, attempt: u32) -> Duration {
        // xorshift jitter in [0.5, 1.5) of the exponential step.
        self.jitter ^= self.jitter << 13;
        self.jitter ^= self.jitter >> 7;
        self.jitter ^= self.jitter << 17;
        let f = 0.5 + (self.jitter % 1000) as f64 / 1000.0;
        Duration::from_secs_f64(self.cfg.backoff_ms as f64 / 1000.0 * 2f64.powi(attempt as i32) * f)
    }
}

/// The body as text, at most `limit` bytes, bytes that are not UTF-8 replaced by U+FFFD (read
/// as bytes: ureq's own lossy mode only applies to declared charsets, and fails the read
/// otherwise).
fn read_text(
    resp: &mut ureq::http::Response<ureq::Body>,
    limit: u64,
) -> Result<String, ureq::Error> {
    let bytes = resp.body_mut().with_config().limit(limit).read_to_vec()?;
    Ok(match String::from_utf8(bytes) {
        Ok(s) => s,
        Err(e) => String::from_utf8_lossy(e.as_bytes()).into_owned(),
    })
}

/// `Retry-After` in delta-seconds (`"2"`, `"0.5"`); the HTTP-date form is not used by chat
/// endpoints and counts as absent. Capped at a minute.
fn parse_retry_after(v: &str) -> Option<Duration> {
    let s: f64 = v.trim().parse().ok()?;
    (s.is_finite() && s >= 0.0).then(|| Duration::from_secs_f64(s.min(60.0)))
}

#[derive(Deserialize)]
struct WireResponse {
    choices: Vec<WireChoice>,
    #[serde(default)]
    usage: Option<WireUsage>,
}
#[derive(Deserialize)]
struct WireChoice {
    message: WireMessage,
}
#[derive(Deserialize)]
struct WireMessage {
    #[serde(default)]
    content: Option<String>,
}
#[derive(Deserialize)]
struct WireUsage {
    prompt_tokens: Option<u32>,
    completion_tokens: Option<u32>,
}

/// The completion in a `200` body of `/v1/chat/completions`: `choices[0].message.content` and
/// the token counts when `usage` has them. The error says what is wrong and how the body starts.
pub fn parse_completion(text: &str) -> Result<Completion, String> {
    let wire: WireResponse = serde_json::from_str(text).map_err(|e| {
        format!(
            "{e} (body starts {:?})",
            text.chars().take(80).collect::<String>()
        )
    })?;
    let usage = wire.usage.as_ref();
    let (prompt_tokens, completion_tokens) = (
        usage.and_then(|u| u.prompt_tokens),
        usage.and_then(|u| u.completion_tokens),
    );
    let text = wire
        .choices
        .into_iter()
        .next()
        .and_then(|c| c.message.content)
        .ok_or("no choices[0].message.content")?;
    Ok(Completion {
        text,
        prompt_tokens,
        completion_tokens,
    })
}

impl TextBackend for RemoteBackend {
    fn name(&self) -> String {
        match self.cfg.flavour {
            Flavour::Openai => format!("remote:{}", self.cfg.model.as_deref().unwrap_or("?")),
            Flavour::Azure => format!("azure:{}", self.cfg.deployment.as_deref().unwrap_or("?")),
        }
    }

    fn generate(&mut self, req: &ChatRequest) -> Result<Completion, BackendError> {
        let start = Instant::now();
        let mut body = self.body(req);
        let mut attempt = 0u32;
        'retry: loop {
            attempt += 1;
            // Each attempt gets what is left of the decision's deadline, at most `timeout_s`: a
            // server that stalls or trickles its body can never hold a decision past its deadline.
            let left = req.options.deadline.saturating_sub(start.elapsed());
            let budget = Duration::from_secs_f64(self.cfg.timeout_s.max(0.001)).min(left);
            if budget.is_zero() {
                return Err(BackendError::Timeout {
                    url: self.url.clone(),
                    seconds: start.elapsed().as_secs_f64(),
                });
            }
            let mut r = self
                .agent
                .post(&self.url)
                .config()
                .timeout_global(Some(budget))
                .build()
                .header("content-type", "application/json");
            if let Some(k) = &self.key {
                r = match self.cfg.flavour {
                    Flavour::Openai => r.header("authorization", &format!("Bearer {k}")),
                    Flavour::Azure => r.header("api-key", k),
                };
            }
            let mut retry_after = None;
            let retryable = 'attempt: {
                match r.send_json(&body) {
                    Ok(mut resp) => {
                        let status = resp.status().as_u16();
                        retry_after = resp
                            .headers()
                            .get("retry-after")
                            .and_then(|v| v.to_str().ok())
                            .and_then(parse_retry_after);
                        let limit = self.cfg.max_response_bytes;
                        let text = match read_text(&mut resp, limit) {
                            Ok(t) => t,
                            Err(ureq::Error::BodyExceedsLimit(_)) => {
                                let message = format!(
                                    "HTTP {status} body larger than {limit} bytes \
                                     (max_response_bytes in [remote])"
                                );
                                return Err(BackendError::BadResponse {
                                    url: self.url.clone(),
                                    message,
                                });
                            }
                            Err(ureq::Error::Timeout(_)) => {
                                return Err(BackendError::Timeout {
                                    url: self.url.clone(),
                                    seconds: start.elapsed().as_secs_f64(),
                                })
                            }
                            // A body cut off mid-way (connection reset): retried like no answer.
                            Err(e) => {
                                break 'attempt BackendError::Unreachable {
                                    url: self.url.clone(),
                                    message: format!("reading the HTTP {status} body: {e}"),
                                }
                            }
                        };
                        if status == 200 {
                            return parse_completion(&text).map_err(|message| {
                                BackendError::BadResponse {
                                    url: self.url.clone(),
                                    message,
                                }
                            });
                        }
                        let err = BackendError::Http {
                            url: self.url.clone(),
                            status,
                            attempts: attempt,
                            body: text.chars().take(200).collect(),
                        };
                        if status == 400 {
                            if let Some(next) = self.adapt(&text, req) {
                                // Not a failure of the server: ask again at once in the form it takes.
                                tracing::warn!("{}: {next}", self.name());
                                body = self.body(req);
                                attempt -= 1;
                                continue 'retry;
                            }
                        }
                        if status == 429 || status >= 500 {
                            err
                        } else {
                            return Err(err);
                        }
                    }
                    Err(ureq::Error::Timeout(_)) => {
                        return Err(BackendError::Timeout {
                            url: self.url.clone(),
                            seconds: start.elapsed().as_secs_f64(),
                        })
                    }
                    Err(e) => BackendError::Unreachable {
                        url: self.url.clone(),
                        message: e.to_string(),
                    },
                }
            };
            // The server's Retry-After (429 / 503) is a floor under our own backoff.
            let wait = self
                .backoff(attempt - 1)
                .max(retry_after.unwrap_or_default());
            if attempt > self.cfg.max_retries || start.elapsed() + wait > req.options.deadline {
                return Err(retryable);
            }
            tracing::warn!(
                "{}: {retryable}; retrying in {:.2} s",
                self.name(),
                wait.as_secs_f64()
            );
            std::thread::sleep(wait);
        }
    }
}
