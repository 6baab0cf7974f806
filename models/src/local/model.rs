//! The local decoder at a path: a GGUF file (the model chosen by its `general.architecture`, the
//! tokenizer from its metadata) or a Hugging Face checkpoint of the Llama family (a directory or
//! `.safetensors` file with `config.json` and `tokenizer.json` beside it).

use super::common::{gguf_arch, open_gguf, Decoder, KvCache, LoadOptions, ModelError};
use super::gemma3::Gemma3;
use super::linear::EmbedOutput;
use super::llama::{Llama, ARCHITECTURES};
use super::lora::Adapter;
use super::tokenizer::GgufTokenizer;
use candle_core::Tensor;
use std::path::Path;

pub enum LocalModel {
    Gemma3(Gemma3),
    /// Llama, Mistral, Qwen 2 / 3, Phi-3 ([`super::llama`]).
    Llama(Llama),
}

impl LocalModel {
    /// Opens `path` and builds its model as `opts` says, and its tokenizer.
    pub fn load(path: &Path, opts: LoadOptions) -> Result<(Self, GgufTokenizer), ModelError> {
        Self::load_with_adapter(path, opts, None)
    }

    /// The same with a LoRA adapter (read from `file`) merged into the weights (Gemma 3 GGUFs).
    pub fn load_with_adapter(
        path: &Path,
        opts: LoadOptions,
        adapter: Option<(&Path, &Adapter)>,
    ) -> Result<(Self, GgufTokenizer), ModelError> {
        crate::threads::pin();
        let file_err = |m: String| ModelError::File {
            file: path.display().to_string(),
            message: m,
        };
        let gemma_only = |arch: &str| match adapter {
            Some((file, _)) => Err(file_err(format!(
                "adapter {}: adapters apply to Gemma 3 GGUF models only, this is {arch}",
                file.display()
            ))),
            None => Ok(()),
        };
        if path.is_dir() || path.extension().is_some_and(|e| e == "safetensors") {
            gemma_only("a Hugging Face checkpoint")?;
            let (m, cfg) = Llama::from_safetensors(path, opts.context)?;
            let dir = if path.is_dir() {
                path
            } else {
                path.parent().unwrap_or(Path::new("."))
            };
            let eos = cfg.eos_token_id.as_ref().and_then(|v| match v {
                serde_json::Value::Array(a) => a.first().and_then(|x| x.as_u64()),
                x => x.as_u64(),
            });
            let tok = GgufTokenizer::from_hf_file(
                &dir.join("tokenizer.json"),
                cfg.bos_token_id,
                eos.map(|e| e as u32),
            )
            .map_err(file_err)?;
            return Ok((LocalModel::Llama(m), tok));
        }
        let (mut f, mut ct) = open_gguf(
            path,
            " (models/fetch-weights installs Gemma 3 270M; other models are yours to supply)",
        )?;
        super::common::quantized_kernels_run(&ct, path, opts.level(path)?)?;
        let arch = gguf_arch(&ct);
        match arch.as_str() {
            "gemma3" => {}
            a if ARCHITECTURES.contains(&a) => gemma_only(a)?,
            other => {
                return Err(file_err(format!(
                    "`general.architecture` {other:?} is not supported (supported: gemma3, {})",
                    ARCHITECTURES.join(", ")
                )))
            }
        }
        // The tokenizer first, then its vocabulary out of the header: the weights are read
        // without the ~35 MB of token strings (Gemma 3) and the tokenizer's build-time buffers
        // beside them, which keeps the peak memory down.
        let tok = GgufTokenizer::from_gguf(&ct).map_err(file_err)?;
        ct.metadata.retain(|k, _| !k.starts_with("tokenizer."));
        super::common::release_free_memory();
        let model = match arch.as_str() {
            "gemma3" => LocalModel::Gemma3(Gemma3::from_gguf(&ct, &mut f, path, opts, adapter)?),
            _ => LocalModel::Llama(Llama::from_gguf(&ct, &mut f, path, opts)?),
        };
        Ok((model, tok))
    }

    /// `general.architecture` (or a checkpoint's `model_type`).
    pub fn arch(&self) -> &str {
        match self {
            LocalModel::Gemma3(_) => "gemma3",
            LocalModel::Llama(m) => m.arch(),
        }
    }

    pub fn forward(&self, tokens: &[u32], cache: &mut KvCache) -> Result<Tensor, ModelError> {
        match self {
            LocalModel::Gemma3(m) => m.forward(tokens, cache),
            LocalModel::Llama(m) => m.forward(tokens, cache),
        }
    }

    /// The final hidden state `(1, hidden)` of the last of `tokens` (see
    /// [`LocalModel::logits`] and [`LocalModel::logits_of`]).
    pub fn forward_hidden(
        &self,
        tokens: &[u32],
        cache: &mut KvCache,
    ) -> Result<Tensor, ModelError> {
        self.forward_last(tokens, cache, 1)
    }

    /// The final hidden states `(n, hidden)` of the last `n` of `tokens` (a draft verified in
    /// the pass that runs it).
    pub fn forward_last(
        &self,
        tokens: &[u32],
        cache: &mut KvCache,
        n: usize,
    ) -> Result<Tensor, ModelError> {
        match self {
            LocalModel::Gemma3(m) => m.forward_last(tokens, cache, n),
            LocalModel::Llama(m) => m.forward_last(tokens, cache, n),
        }
    }

    fn head(&self) -> &EmbedOutput {
        match self {
            LocalModel::Gemma3(m) => m.head(),
            LocalModel::Llama(m) => m.head(),
        }
    }

    /// Every logit `(vocab,)` of a hidden state from [`LocalModel::forward_hidden`].
    pub fn logits(&self, h: &Tensor) -> Result<Tensor, ModelError> {
        Ok(self.head().logits(h)?)
    }

    /// Every logit of each row of `h` `(n, hidden)`: `(n, vocab)`, each row bit-identical to
    /// [`LocalModel::logits`] of that row alone.
    pub fn logits_rows(&self, h: &Tensor) -> Result<Tensor, ModelError> {
        Ok(self.head().logits_rows(h)?)
    }

    /// The logits of `ids` only, bit-identical to those entries of [`LocalModel::logits`].
    pub fn logits_of(&self, h: &Tensor, ids: &[u32]) -> Result<Vec<f32>, ModelError> {
        Ok(self.head().logits_of(h, ids)?)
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
