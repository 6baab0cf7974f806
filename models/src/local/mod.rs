//! Local models on candle (CPU): GGUF Gemma 3 with the GGUF's own SentencePiece tokenizer.

pub mod gemma3;
pub mod tokenizer;
