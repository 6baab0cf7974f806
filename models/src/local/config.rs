//! `[local]` in a backend file: which GGUF, which chat template, the kernels. Parsed in every build,
//! so a backend file naming a local model is read (and refused with a clear error) by a build
//! without the `candle` feature too.

use serde::Deserialize;
use std::path::{Path, PathBuf};

/// `[local]` in a backend file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocalConfig {
    /// GGUF file, or a Hugging Face Llama checkpoint (directory or `.safetensors` file with
    /// `config.json` and `tokenizer.json`), relative to the backend file.
    pub model: PathBuf,
    /// The chat template: `auto` (the model file's own Jinja template, else the hand-written one
    /// of its architecture), `gguf` (the file's, or an error), a `.jinja` / `tokenizer_config.json`
    /// path (relative to the backend file), or a hand-written one: `gemma3`, `llama3` (instruct
    /// models), `plain` (base models).
    #[serde(default = "default_template")]
    pub template: String,
    /// Positions the model may use (RoPE tables and masks are sized to this).
    #[serde(default = "default_context")]
    pub context: usize,
    /// Gemma 3: re-quantize Q5_0 tensors to Q8_0 at load (faster on CPU), and where our kernels
    /// run every other non-Q8_0 quantized matrix (K-quants) too, so that a position's result does
    /// not depend on how positions are grouped into passes.
    #[serde(default = "yes")]
    pub requantize: bool,
    /// Kernels for Q8_0 weights: `auto` (ours at the best level this CPU runs: AVX-512 VNNI,
    /// AVX-VNNI or AVX2, chosen at run time; `portable` on Arm CPUs without dotprod, where
    /// candle's quantized kernels fault; candle's on other CPUs), a level by name
    /// (`avx512-vnni`, `avx-vnni`, `avx2`, `portable`: plain integer code with every weight
    /// re-quantized to Q8_0; to compare levels on one machine), or `candle`.
    #[serde(default = "default_kernels")]
    pub kernels: String,
    #[serde(default = "yes")]
    pub prefix_cache: bool,
    /// Speculative constrained decoding: tokens looked up in the model's recent answers and the
    /// prompt run ahead in the same forward pass, kept as far as the greedy choice agrees (the
    /// same answer in fewer passes).
    #[serde(default = "yes")]
    pub speculate: bool,
    /// Token budget of a constrained free-text field (the DCoN `Reason`).
    #[serde(default = "default_reason_tokens")]
    pub reason_tokens: usize,
    /// A LoRA adapter (`instructnav distil train`'s safetensors, relative to the backend file)
    /// merged into the weights at load; its prompt template, when it ships one, is the planner's.
    #[serde(default)]
    pub adapter: Option<PathBuf>,
    /// `merge` (the default: `W + (alpha / r)·B·A` re-quantized at load, no cost per token) or
    /// `runtime` (the low-rank product added to each adapted matrix's output).
    #[serde(default = "default_adapter_mode")]
    pub adapter_mode: String,
}

impl LocalConfig {
    /// The same with its file paths (model, adapter) taken relative to `backend_file`'s directory,
    /// as a backend file writes them.
    pub fn relative_to(mut self, backend_file: &Path) -> Self {
        let dir = backend_file.parent().unwrap_or(Path::new("."));
        self.model = dir.join(&self.model);
        self.adapter = self.adapter.map(|a| dir.join(a));
        self
    }
}

fn default_adapter_mode() -> String {
    "merge".into()
}

fn default_template() -> String {
    "auto".into()
}
fn default_context() -> usize {
    2048
}
fn yes() -> bool {
    true
}
fn default_kernels() -> String {
    "auto".into()
}
fn default_reason_tokens() -> usize {
    32
}
