//! Backends from `config/backends/*.toml`.
//!
//! ```toml
//! kind = "remote"            # or "cassette"
//! record = "run.jsonl"       # optional: record every exchange (remote only)
//! [remote]
//! flavour = "openai"         # or "azure"
//! base_url = "https://api.openai.com/v1"
//! model = "gpt-4o"
//! api_key_env = "OPENAI_API_KEY"
//! ```

use crate::cassette::{Recorder, Replay};
use crate::chat::TextBackend;
use crate::remote::{RemoteBackend, RemoteConfig};
use crate::BackendError;
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    Remote,
    Cassette,
    Local,
    /// LLaVA on candle (`[local_vision] model = "DIR"`): text + images in, text out.
    LocalVision,
}

/// `[local_vision]` in a backend file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocalVisionConfig {
    /// LLaVA checkpoint directory (`config.json`, `tokenizer.json`, `*.safetensors`), relative to
    /// the backend file.
    pub model: PathBuf,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackendConfig {
    pub kind: Kind,
    /// Cassette to replay (`kind = "cassette"`), relative to the config file.
    #[serde(default)]
    pub cassette: Option<PathBuf>,
    /// Record every exchange of a remote backend here, relative to the config file.
    #[serde(default)]
    pub record: Option<PathBuf>,
    #[serde(default)]
    pub remote: Option<RemoteConfig>,
    #[serde(default)]
    pub local: Option<crate::local::LocalConfig>,
    #[serde(default)]
    pub local_vision: Option<LocalVisionConfig>,
    /// Prices for the cost estimate of `instructnav bench` (`[price]`), US dollars per 1000 tokens.
    #[serde(default)]
    pub price: Option<Price>,
}

/// `[price]` in a backend file: what a provider charges, per 1000 tokens.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Price {
    pub prompt_per_1k: f64,
    pub completion_per_1k: f64,
}

impl Price {
    /// The estimated cost of `prompt` + `completion` tokens.
    pub fn cost(&self, prompt: u64, completion: u64) -> f64 {
        (prompt as f64 * self.prompt_per_1k + completion as f64 * self.completion_per_1k) / 1000.0
    }
}

impl BackendConfig {
    /// How many requests threads sharing this backend may have in flight: one for a local model
    /// (loaded once, taken in turns), `max_concurrency` for a remote endpoint, `jobs` for a
    /// cassette (answers from memory).
    pub fn concurrency(&self, jobs: usize) -> usize {
        match self.kind {
            Kind::Local | Kind::LocalVision => 1,
            Kind::Remote => self.remote.as_ref().map_or(1, |r| r.max_concurrency.max(1)),
            Kind::Cassette => jobs.max(1),
        }
    }

    /// The environment variable this backend needs and that is not set, if any.
    pub fn missing_key(&self) -> Option<String> {
        let var = self.remote.as_ref()?.api_key_env.as_ref()?;
        std::env::var_os(var).is_none().then(|| var.clone())
    }
}

impl BackendConfig {
    pub fn load(file: &Path) -> Result<Self, BackendError> {
        let err = |m: String| BackendError::Config {
            file: file.display().to_string(),
            message: m,
        };
        let text = std::fs::read_to_string(file).map_err(|e| err(e.to_string()))?;
        toml::from_str(&text).map_err(|e| err(e.to_string()))
    }
}

/// Builds the backend a config file describes.
pub fn build_backend(file: &Path) -> Result<Box<dyn TextBackend>, BackendError> {
    let cfg = BackendConfig::load(file)?;
    let dir = file.parent().unwrap_or(Path::new("."));
    let err = |m: &str| BackendError::Config {
        file: file.display().to_string(),
        message: m.into(),
    };
    match cfg.kind {
        Kind::Remote => {
            let remote = RemoteBackend::new(
                cfg.remote
                    .clone()
                    .ok_or_else(|| err("kind = \"remote\" needs a [remote] table"))?,
            )
            .map_err(|e| match e {
                BackendError::Config { message, .. } => err(&message),
                other => other,
            })?;
            match &cfg.record {
                Some(r) => Ok(Box::new(Recorder::new(remote, &dir.join(r))?)),
                None => Ok(Box::new(remote)),
            }
        }
        Kind::Cassette => {
            let c = cfg
                .cassette
                .as_ref()
                .ok_or_else(|| err("kind = \"cassette\" needs cassette = \"FILE.jsonl\""))?;
            Ok(Box::new(Replay::load(&dir.join(c))?))
        }
        #[cfg(not(feature = "candle"))]
        Kind::Local | Kind::LocalVision => Err(err(
            "local models need instructnav built with the `local-models` feature \
             (instructnav-models' `candle`); this build has remote and cassette backends only",
        )),
        #[cfg(feature = "candle")]
        Kind::Local => {
            let mut local = cfg
                .local
                .clone()
                .ok_or_else(|| err("kind = \"local\" needs a [local] table"))?;
            local.model = dir.join(&local.model);
            let b = crate::local::LocalBackend::load(local, file)?;
            match &cfg.record {
                Some(r) => Ok(Box::new(Recorder::new(b, &dir.join(r))?)),
                None => Ok(Box::new(b)),
            }
        }
        #[cfg(feature = "candle")]
        Kind::LocalVision => {
            let v = cfg
                .local_vision
                .as_ref()
                .ok_or_else(|| err("kind = \"local-vision\" needs a [local_vision] table"))?;
            let b = crate::local::llava::LlavaBackend::load(&dir.join(&v.model))
                .map_err(|e| err(&e.to_string()))?;
            match &cfg.record {
                Some(r) => Ok(Box::new(Recorder::new(b, &dir.join(r))?)),
                None => Ok(Box::new(b)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every backend file shipped in `config/backends/` parses, with the table its kind needs.
    #[test]
    fn shipped_backend_files_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/backends");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let file = entry.unwrap().path();
            if file.extension().is_none_or(|e| e != "toml") {
                continue;
            }
            let cfg = BackendConfig::load(&file).unwrap_or_else(|e| panic!("{e}"));
            let has_table = match cfg.kind {
                Kind::Remote => cfg.remote.is_some(),
                Kind::Cassette => cfg.cassette.is_some(),
                Kind::Local => cfg.local.is_some(),
                Kind::LocalVision => cfg.local_vision.is_some(),
            };
            assert!(has_table, "{}: no table for its kind", file.display());
            n += 1;
        }
        assert!(n >= 7, "{n} backend files in {}", dir.display());
    }

    /// A build without candle reads a local backend file and refuses it with one clear line that
    /// names the file and the feature, instead of failing to parse it.
    #[cfg(not(feature = "candle"))]
    #[test]
    fn local_backends_are_refused_without_candle() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/backends");
        for name in ["gemma3-270m.toml", "llava.toml"] {
            let err = build_backend(&dir.join(name)).err().expect("refused");
            let msg = err.to_string();
            assert!(msg.contains(name) && msg.contains("local-models"), "{msg}");
        }
    }
}
