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

    /// Why a remote endpoint cannot be reached from here (nothing accepts a TCP connection at its
    /// host and port within `timeout`), if so: a llama.cpp or vLLM server that was not started
    /// is then one clear line, not a run of failed decisions. `None` for other kinds.
    pub fn unreachable(&self, timeout: std::time::Duration) -> Option<String> {
        let r = self.remote.as_ref()?;
        let url = match r.flavour {
            crate::remote::Flavour::Openai => r.base_url.as_deref()?,
            crate::remote::Flavour::Azure => r.endpoint.as_deref()?,
        };
        let (scheme, rest) = url.split_once("://")?;
        let authority = rest.split(['/', '?']).next().unwrap_or(rest);
        let authority = authority.rsplit('@').next().unwrap_or(authority);
        let has_port = authority
            .rsplit_once(':')
            .is_some_and(|(_, p)| p.parse::<u16>().is_ok() && !authority.ends_with(']'));
        let target = if has_port {
            authority.to_string()
        } else {
            let port = if scheme.eq_ignore_ascii_case("https") {
                443
            } else {
                80
            };
            format!("{authority}:{port}")
        };
        use std::net::ToSocketAddrs;
        let addrs = match target.to_socket_addrs() {
            Ok(a) => a.collect::<Vec<_>>(),
            Err(e) => return Some(format!("cannot resolve {target}: {e}")),
        };
        let mut last = None;
        for a in &addrs {
            match std::net::TcpStream::connect_timeout(a, timeout) {
                Ok(_) => return None,
                Err(e) => last = Some(e),
            }
        }
        Some(match last {
            Some(e) => format!("nothing answers at {target}: {e}"),
            None => format!("{target} resolves to no address"),
        })
    }
}

impl BackendConfig {
    pub fn load(file: &Path) -> Result<Self, BackendError> {
        let err = |m: String| BackendError::Config {
            file: file.display().to_string(),
            message: m,
        };
        let text = std::fs::read_to_string(file).map_err(|e| err(e.to_string()))?;
        Self::from_toml(&text, file)
    }

    /// Parses a backend config from text; `file` names it in errors.
    pub fn from_toml(text: &str, file: &Path) -> Result<Self, BackendError> {
        toml::from_str(text).map_err(|e| BackendError::Config {
            file: file.display().to_string(),
            message: e.to_string(),
        })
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
            let local = cfg
                .local
                .clone()
                .ok_or_else(|| err("kind = \"local\" needs a [local] table"))?
                .relative_to(file);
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

    /// A server that listens is reachable; a port nobody listens on, and a host that does not
    /// resolve, are named with the reason; other kinds are never probed.
    #[test]
    fn unreachable_endpoints_are_named() {
        let at = |url: &str| {
            let text = format!("kind = \"remote\"\n[remote]\nflavour = \"openai\"\nbase_url = \"{url}\"\nmodel = \"m\"\n");
            toml::from_str::<BackendConfig>(&text).unwrap()
        };
        let t = std::time::Duration::from_secs(2);
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        assert_eq!(
            at(&format!("http://127.0.0.1:{port}/v1")).unreachable(t),
            None
        );
        drop(listener);
        let why = at(&format!("http://127.0.0.1:{port}/v1"))
            .unreachable(t)
            .unwrap();
        assert!(why.contains(&format!("127.0.0.1:{port}")), "{why}");
        let why = at("http://no-such-host.invalid/v1").unreachable(t).unwrap();
        assert!(why.contains("no-such-host.invalid:80"), "{why}");
        let cassette: BackendConfig =
            toml::from_str("kind = \"cassette\"\ncassette = \"x.jsonl\"\n").unwrap();
        assert_eq!(cassette.unreachable(t), None);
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
