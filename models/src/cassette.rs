//! Cassettes: every request and response recorded to JSONL, and a replay backend that answers from
//! them deterministically by request hash.
//!
//! The hash is SHA-256 over the canonical JSON of the request (messages and options; no key, no URL),
//! so the same prompt with the same options always finds its answer, and anything else is a miss —
//! an error naming the cassette and the hash, never a guess.

use crate::chat::{ChatRequest, Completion, TextBackend};
use crate::BackendError;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// One recorded exchange.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    pub hash: String,
    pub backend: String,
    pub request: ChatRequest,
    pub response: Completion,
}

pub fn request_hash(req: &ChatRequest) -> String {
    let canonical = serde_json::to_string(req).expect("requests serialise");
    let digest = Sha256::digest(canonical.as_bytes());
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// Wraps a backend and appends every successful exchange to `file`.
pub struct Recorder<B: TextBackend> {
    inner: B,
    file: PathBuf,
    out: std::io::BufWriter<std::fs::File>,
}

impl<B: TextBackend> Recorder<B> {
    pub fn new(inner: B, file: &Path) -> Result<Self, BackendError> {
        let out = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(file)
            .map_err(|e| BackendError::Cassette {
                file: file.display().to_string(),
                message: e.to_string(),
            })?;
        Ok(Self {
            inner,
            file: file.to_path_buf(),
            out: std::io::BufWriter::new(out),
        })
    }
}

impl<B: TextBackend> TextBackend for Recorder<B> {
    fn name(&self) -> String {
        format!(
            "{} (recording to {})",
            self.inner.name(),
            self.file.display()
        )
    }
    fn generate(&mut self, req: &ChatRequest) -> Result<Completion, BackendError> {
        let response = self.inner.generate(req)?;
        let e = Entry {
            hash: request_hash(req),
            backend: self.inner.name(),
            request: req.clone(),
            response: response.clone(),
        };
        let io = |err: std::io::Error| BackendError::Cassette {
            file: self.file.display().to_string(),
            message: err.to_string(),
        };
        writeln!(
            self.out,
            "{}",
            serde_json::to_string(&e).expect("entries serialise")
        )
        .map_err(io)?;
        self.out.flush().map_err(io)?;
        Ok(response)
    }
}

/// Answers from a cassette; a request it has not seen is an error.
#[derive(Debug)]
pub struct Replay {
    file: PathBuf,
    answers: HashMap<String, Completion>,
}

impl Replay {
    pub fn load(file: &Path) -> Result<Self, BackendError> {
        let text = std::fs::read_to_string(file).map_err(|e| BackendError::Cassette {
            file: file.display().to_string(),
            message: e.to_string(),
        })?;
        let mut answers = HashMap::new();
        for (i, line) in text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
        {
            let e: Entry = serde_json::from_str(line).map_err(|err| BackendError::Cassette {
                file: file.display().to_string(),
                message: format!("line {}: {err}", i + 1),
            })?;
            answers.entry(e.hash).or_insert(e.response);
        }
        Ok(Self {
            file: file.to_path_buf(),
            answers,
        })
    }

    pub fn len(&self) -> usize {
        self.answers.len()
    }

    pub fn is_empty(&self) -> bool {
        self.answers.is_empty()
    }
}

impl TextBackend for Replay {
    fn name(&self) -> String {
        format!("cassette:{}", self.file.display())
    }
    fn generate(&mut self, req: &ChatRequest) -> Result<Completion, BackendError> {
        let hash = request_hash(req);
        self.answers
            .get(&hash)
            .cloned()
            .ok_or_else(|| BackendError::CassetteMiss {
                file: self.file.display().to_string(),
                hash,
            })
    }
}
