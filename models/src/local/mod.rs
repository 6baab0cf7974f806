//! Local models on candle (CPU): GGUF Gemma 3 with the GGUF's own SentencePiece tokenizer,
//! prefix-cached prompts and grammar-constrained answers.

pub mod backend;
pub mod gemma3;
pub mod grammar;
pub mod tokenizer;

pub use backend::{LocalBackend, LocalConfig};
