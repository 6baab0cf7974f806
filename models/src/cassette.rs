//! Cassettes: every request and response recorded to JSONL, and a replay backend that answers from
//! them deterministically by request hash.
//!
//! The hash is SHA-256 over the canonical JSON of the request (messages and options but the
//! deadline; no key, no URL), so the same prompt with the same options always finds its answer,
//! and anything else is a miss — an error naming the cassette and the hash, never a guess.

use crate::chat::{ChatRequest, Completion, TextBackend};
use crate::BackendError;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

/// One recorded exchange.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    pub hash: String,
    pub backend: String,
    pub request: ChatRequest,
    pub response: Completion,
}

/// The request's identity: SHA-256 of its canonical JSON with the deadline left out (what is left
/// of a decision's time budget differs from run to run; the question does not).
pub fn request_hash(req: &ChatRequest) -> String {
    let mut req = req.clone();
    req.options.deadline = std::time::Duration::ZERO;
    let canonical = serde_json::to_string(&req).expect("requests serialise");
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
    fn prompt_template(&self) -> Option<String> {
        self.inner.prompt_template()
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

/// Longest cassette line read (one request and its answer; a DCoN prompt is a few KiB, a
/// multimodal one with its images a few MiB). A longer line is an error naming the line.
pub const MAX_CASSETTE_LINE_BYTES: u64 = 32 << 20;

impl Replay {
    pub fn load(file: &Path) -> Result<Self, BackendError> {
        let err = |message: String| BackendError::Cassette {
            file: file.display().to_string(),
            message,
        };
        let f = std::fs::File::open(file).map_err(|e| err(e.to_string()))?;
        Self::from_reader(std::io::BufReader::new(f), file)
    }

    /// Reads cassette lines from `input`; `file` names it in errors. Every line must be an
    /// [`Entry`] of at most [`MAX_CASSETTE_LINE_BYTES`]; blank lines are skipped; a request recorded
    /// twice keeps its first answer.
    pub fn from_reader(
        mut input: impl std::io::BufRead,
        file: &Path,
    ) -> Result<Self, BackendError> {
        let err = |message: String| BackendError::Cassette {
            file: file.display().to_string(),
            message,
        };
        let mut answers = HashMap::new();
        let mut line = Vec::new();
        for n in 1.. {
            line.clear();
            let read = std::io::Read::take(&mut input, MAX_CASSETTE_LINE_BYTES + 1)
                .read_until(b'\n', &mut line)
                .map_err(|e| err(format!("line {n}: {e}")))?;
            if read == 0 {
                break;
            }
            if line.len() as u64 > MAX_CASSETTE_LINE_BYTES {
                return Err(err(format!(
                    "line {n} is longer than {MAX_CASSETTE_LINE_BYTES} bytes"
                )));
            }
            if line.iter().all(u8::is_ascii_whitespace) {
                continue;
            }
            let e: Entry =
                serde_json::from_slice(&line).map_err(|e| err(format!("line {n}: {e}")))?;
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
