//! Local models on candle (CPU): GGUF Gemma 3 and Llama (3 / 3.1, and Llama-architecture GGUFs
//! generally) with the GGUF's own tokenizer (SentencePiece or byte-level BPE), prefix-cached
//! prompts and grammar-constrained answers.

pub mod backend;
pub mod common;
pub mod gemma3;
pub mod grammar;
pub mod linear;
pub mod llama;
pub mod llava;
pub mod model;
pub mod q8;
pub mod tokenizer;

pub use backend::{LocalBackend, LocalConfig};
