//! Chat requests and the backend trait.

use serde::{Deserialize, Serialize};
use std::time::Duration;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    System,
    User,
    Assistant,
}

/// Part of a message: text, or a PNG image (sent to remote models as a base64 data URL).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Part {
    Text { text: String },
    ImagePng { base64: String },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChatMessage {
    pub role: Role,
    pub parts: Vec<Part>,
}

impl ChatMessage {
    pub fn text(role: Role, text: impl Into<String>) -> Self {
        Self {
            role,
            parts: vec![Part::Text { text: text.into() }],
        }
    }
}

/// Sampling and budget. `temperature = 0` is greedy; `seed` makes sampling reproducible where the
/// backend supports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenerateOptions {
    pub max_tokens: u32,
    pub temperature: f32,
    pub top_p: f32,
    pub seed: Option<u64>,
    pub stop: Vec<String>,
    /// Whole-request deadline, retries included.
    #[serde(with = "secs")]
    pub deadline: Duration,
    /// A JSON schema the answer must follow, for servers that support `response_format`.
    pub json_schema: Option<serde_json::Value>,
}

impl Default for GenerateOptions {
    fn default() -> Self {
        Self {
            max_tokens: 256,
            temperature: 0.0,
            top_p: 1.0,
            seed: Some(0),
            stop: Vec::new(),
            deadline: Duration::from_secs(30),
            json_schema: None,
        }
    }
}

mod secs {
    use serde::{Deserialize, Deserializer, Serializer};
    use std::time::Duration;
    pub fn serialize<S: Serializer>(d: &Duration, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(d.as_secs_f64())
    }
    /// Seconds, negative taken as 0; a value no `Duration` holds (1e30, infinity) is an error,
    /// not the panic of `Duration::from_secs_f64` (found by fuzzing cassettes).
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
        let s = f64::deserialize(d)?.max(0.0);
        Duration::try_from_secs_f64(s)
            .map_err(|e| serde::de::Error::custom(format!("deadline of {s} s: {e}")))
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChatRequest {
    pub messages: Vec<ChatMessage>,
    pub options: GenerateOptions,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Completion {
    pub text: String,
    pub prompt_tokens: Option<u32>,
    pub completion_tokens: Option<u32>,
}

/// Chat messages in, text out.
pub trait TextBackend: Send {
    /// A label for logs and outputs (`remote:gpt-4o`, `cassette:run.jsonl`, ...).
    fn name(&self) -> String;
    fn generate(&mut self, req: &ChatRequest) -> Result<Completion, crate::BackendError>;
    /// The DCoN prompt template this backend's model was trained with (a distilled adapter ships
    /// one, [`crate::local::lora`]); the planner then renders its prompt with it.
    fn prompt_template(&self) -> Option<String> {
        None
    }
}
