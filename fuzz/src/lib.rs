//! The bodies of the fuzz targets, one function per parser that takes bytes from outside: the
//! network (DDS, LLM endpoints) or files (MCAP, GGUF, TOML, JSON, cassettes).
//!
//! Each body feeds its input to the product's own entry point and ignores the result: an error is
//! the right answer to bad input; a panic, an abort (an allocation driven by a count in the input)
//! or a hang is a bug. cargo-fuzz runs them under libFuzzer from `fuzz/libfuzzer` (`scripts/fuzz
//! TARGET [SECONDS]`); `tests/regressions.rs` runs every seed and every input a fuzzer ever
//! crashed on (`fuzz/regressions/TARGET/`) through the same bodies on stable, in the normal suite.

pub mod models;
pub mod seeds;
pub mod streams;
pub mod text;

/// A fuzz target: its name (the libFuzzer binary, the corpus and regression directory) and body.
pub struct Target {
    pub name: &'static str,
    pub body: fn(&[u8]),
    /// What it reads, for `scripts/fuzz --list` and the docs.
    pub what: &'static str,
}

/// Every target, in the order the docs list them.
pub const TARGETS: &[Target] = &[
    Target {
        name: "mcap",
        body: streams::mcap,
        what: "an MCAP recording: the tolerant reader, then every message through the ingest",
    },
    Target {
        name: "cdr",
        body: streams::cdr,
        what: "CDR messages of every type the agent subscribes to, through the ingest of three robot configs",
    },
    Target {
        name: "config",
        body: text::config,
        what: "agent, robot, simulator and backend TOML, class tables",
    },
    Target {
        name: "json",
        body: text::json,
        what: "suite and scenario JSON",
    },
    Target {
        name: "answers",
        body: text::answers,
        what: "DCoN answers, intuition judgements, VLN route instructions",
    },
    Target {
        name: "remote",
        body: text::remote,
        what: "chat-completion response bodies",
    },
    Target {
        name: "cassette",
        body: text::cassette,
        what: "cassette files (JSONL)",
    },
    Target {
        name: "gguf",
        body: models::gguf,
        what: "GGUF headers and metadata: our bounded check, then candle's reader and the tokenizer it builds",
    },
    #[cfg(feature = "candle")]
    Target {
        name: "tokenizer",
        body: models::tokenizer,
        what: "the GGUF tokenizers (SentencePiece and byte-level BPE) on arbitrary text and token ids",
    },
];

/// The target called `name`.
pub fn target(name: &str) -> Option<&'static Target> {
    TARGETS.iter().find(|t| t.name == name)
}

/// The first byte picks a variant (`n` of them), the rest is the input.
fn split_selector(data: &[u8], n: u8) -> Option<(u8, &[u8])> {
    let (&first, rest) = data.split_first()?;
    Some((first % n, rest))
}

/// Bytes as text the way a parser that got them from a file would see them after a lossy read
/// (mutations keep exploring the parser instead of stopping at the UTF-8 check).
fn lossy(data: &[u8]) -> std::borrow::Cow<'_, str> {
    String::from_utf8_lossy(data)
}
