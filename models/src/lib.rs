//! LLM / VLM backends for the InstructNav agent.
//!
//! One trait, [`TextBackend`]: chat messages (text and images) in, text out, with sampling options,
//! stop strings, a token budget and a deadline. Implementations here: [`remote::RemoteBackend`]
//! (OpenAI-compatible `/v1/chat/completions` or Azure OpenAI deployments) and the cassette
//! ([`cassette::Recorder`] records every request and response to JSONL, [`cassette::Replay`] answers
//! from it by request hash), [`local::LocalBackend`] (Gemma 3 or Llama on candle, CPU, with
//! grammar-constrained answers) and [`local::llava::LlavaBackend`] (LLaVA for text + images).
//! The local models and the MiniLM embedder need the `candle` feature (default); without it only
//! the remote and cassette backends and the [`embed::TextEmbedder`] contract are built.

pub mod cassette;
pub mod chat;
pub mod config;
#[cfg(feature = "candle")]
pub mod detect;
pub mod embed;
pub mod gguf;
pub mod local;
pub mod pool;
pub mod remote;
#[cfg(feature = "candle")]
pub mod threads;

pub use chat::{ChatMessage, ChatRequest, Completion, GenerateOptions, Part, Role, TextBackend};
pub use config::{build_backend, BackendConfig};

/// Where `models/fetch-weights` installs the weights: the `models/weights` of the checkout the
/// process runs in, found from the working directory upwards (tests run in their package's
/// directory, the CLI usually from the repository root), else this crate's directory at build time.
///
/// Not the build-time path alone: a build directory shared by two checkouts (a persistent
/// `CARGO_TARGET_DIR`) keeps an unchanged crate compiled with the other checkout's path, whose
/// weights may be missing.
pub fn weights_dir() -> std::path::PathBuf {
    let found = std::env::current_dir().ok().and_then(|cwd| {
        cwd.ancestors()
            .map(|d| d.join("models/weights"))
            .find(|d| d.is_dir())
    });
    found.unwrap_or_else(|| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("weights"))
}

/// Backend errors, each naming the file, URL or key involved.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error("cannot reach {url}: {message}")]
    Unreachable { url: String, message: String },
    #[error("{url} answered HTTP {status} after {attempts} attempt(s): {body}")]
    Http {
        url: String,
        status: u16,
        attempts: u32,
        body: String,
    },
    #[error("{url} sent a response that is not a chat completion: {message}")]
    BadResponse { url: String, message: String },
    #[error("{url} did not answer within {seconds:.1} s")]
    Timeout { url: String, seconds: f64 },
    #[error("environment variable {var} (named by api_key_env) is not set")]
    MissingKey { var: String },
    #[error("cassette {file}: no recorded answer for request {hash}")]
    CassetteMiss { file: String, hash: String },
    #[error("cassette {file}: {message}")]
    Cassette { file: String, message: String },
    #[error("backend config {file}: {message}")]
    Config { file: String, message: String },
}
