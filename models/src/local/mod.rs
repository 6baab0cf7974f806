//! Local models on candle (CPU): GGUF Gemma 3 and the Llama family (Llama 2 / 3 / 3.1, Mistral,
//! Qwen 2 / 3, Phi-3) with the GGUF's own tokenizer (SentencePiece or byte-level BPE),
//! prefix-cached prompts and grammar-constrained answers.

//!
//! Everything but [`LocalConfig`] needs the `candle` feature (on by default).

pub mod config;
pub use config::LocalConfig;
pub mod template;

#[cfg(feature = "candle")]
pub mod activation;
#[cfg(feature = "candle")]
mod attention;
#[cfg(feature = "candle")]
pub mod backend;
#[cfg(feature = "candle")]
pub mod common;
#[cfg(feature = "candle")]
pub mod draft;
#[cfg(feature = "candle")]
pub mod gemma3;
#[cfg(feature = "candle")]
pub mod grammar;
#[cfg(feature = "candle")]
pub mod linear;
#[cfg(feature = "candle")]
pub mod llama;
#[cfg(feature = "candle")]
pub mod llava;
#[cfg(feature = "candle")]
pub mod lora;
#[cfg(feature = "candle")]
pub mod model;
#[cfg(feature = "candle")]
pub mod q8;
#[cfg(feature = "candle")]
pub mod spm;
#[cfg(feature = "candle")]
pub mod tokenizer;
#[cfg(feature = "candle")]
pub mod train;
#[cfg(feature = "candle")]
pub mod trainer;

#[cfg(feature = "candle")]
pub use backend::LocalBackend;
