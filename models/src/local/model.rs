//! The local decoder a GGUF file holds, chosen by its `general.architecture`.

use super::common::{gguf_arch, KvCache, ModelError};
use super::gemma3::Gemma3;
use super::llama::Llama;
use candle_core::quantized::gguf_file;
use candle_core::Tensor;
use std::path::Path;

pub enum LocalModel {
    Gemma3(Gemma3),
    Llama(Llama),
}

impl LocalModel {
    /// Opens `path` and builds its model for at most `context` positions (`requantize`: Gemma 3's
    /// Q5_0 tensors to Q8_0). Returns the GGUF content too, for the tokenizer.
    pub fn load(
        path: &Path,
        context: usize,
        requantize: bool,
    ) -> Result<(Self, gguf_file::Content), ModelError> {
        let file_err = |m: String| ModelError::File {
            file: path.display().to_string(),
            message: m,
        };
        let mut f = std::fs::File::open(path).map_err(|e| {
            file_err(format!(
                "{e} (install the small models with models/fetch-weights)"
            ))
        })?;
        let ct = gguf_file::Content::read(&mut f).map_err(|e| file_err(e.to_string()))?;
        let model = match gguf_arch(&ct).as_str() {
            "gemma3" => {
                LocalModel::Gemma3(Gemma3::from_gguf(&ct, &mut f, path, context, requantize)?)
            }
            "llama" => LocalModel::Llama(Llama::from_gguf(&ct, &mut f, path, context)?),
            other => {
                return Err(file_err(format!(
                    "architecture {other:?} is not supported (supported: gemma3, llama)"
                )))
            }
        };
        Ok((model, ct))
    }

    pub fn arch(&self) -> &'static str {
        match self {
            LocalModel::Gemma3(_) => "gemma3",
            LocalModel::Llama(_) => "llama",
        }
    }

    pub fn forward(&self, tokens: &[u32], cache: &mut KvCache) -> Result<Tensor, ModelError> {
        match self {
            LocalModel::Gemma3(m) => m.forward(tokens, cache),
            LocalModel::Llama(m) => m.forward(tokens, cache),
        }
    }

    pub fn new_cache(&self) -> KvCache {
        match self {
            LocalModel::Gemma3(m) => m.new_cache(),
            LocalModel::Llama(m) => m.new_cache(),
        }
    }

    pub fn vocab(&self) -> usize {
        match self {
            LocalModel::Gemma3(m) => m.vocab(),
            LocalModel::Llama(m) => m.vocab(),
        }
    }

    /// Positions the model was sized for.
    pub fn context(&self) -> usize {
        match self {
            LocalModel::Gemma3(m) => m.context,
            LocalModel::Llama(m) => m.context,
        }
    }
}
