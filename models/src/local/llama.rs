//! The Llama family of decoders on candle, from a GGUF file or from Hugging Face safetensors +
//! `config.json`: Llama 2 / 3 / 3.1 (and TinyLlama), Mistral (sliding-window attention), Qwen 2 /
//! 2.5 (biases on q, k and v), Qwen 3 (an RMS norm of every query and key head) and Phi-3 / 3.5
//! (one fused q-k-v matrix, one fused gate-up matrix, LongRoPE factors). Our forward pass, like
//! [`super::gemma3`], so the context is bounded by the configured length, Q8_0 weights run on the
//! packed int8 kernels and the KV cache can be cut back to a shared prefix.
//!
//! Per layer: `h = x + wo(attn(attn_norm(x)))`, `y = h + down(silu(gate(f)) * up(f))` with
//! `f = ffn_norm(h)`. Attention: grouped-query (`n_head / n_kv` query heads per key/value head),
//! head width `attention.key_length` where the file gives it (Qwen 3, Mistral Nemo) else
//! `hidden / n_head`; `q = wq·h (+ bq)`, likewise k and v; Qwen 3 normalizes each head of q and k;
//! rotary embeddings on the first `rope.dimension_count` dimensions of q and k (base
//! `rope.freq_base` / `rope_theta`) — in GGUF's interleaved layout for `llama` (pairs `2i, 2i + 1`,
//! as llama.cpp's converter permutes q and k) and the half-split "NeoX" one (pairs `i, i + d/2`)
//! for Qwen, Phi-3 and every Hugging Face checkpoint; per-frequency divisors where the model has
//! them (Llama 3.1's `rope_freqs`, Phi-3's `rope_factors_short` / `_long` chosen by the configured
//! context against the original one), cos and sin scaled by `rope.scaling.attn_factor` (Phi-3.5);
//! scale `1/sqrt(head_dim)`; a causal mask that with `attention.sliding_window = w` also hides keys
//! `w` or more positions back (llama.cpp's and Hugging Face's convention). The output projection is
//! its own matrix or the tied embedding.

use super::common::{
    attend, gguf_usize, last_n_check, rope_tables, Decoder, KvCache, LoadOptions, ModelError,
};
use super::linear::{read_qtensor, EmbedOutput, Linear};
use super::q8::Level;
use candle_core::quantized::{gguf_file, QMatMul};
use candle_core::{DType, Device, IndexOp, Module, Tensor};
use serde::Deserialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// GGUF architectures (`general.architecture`) this decoder runs. Mistral's GGUFs are `llama`.
pub const ARCHITECTURES: [&str; 4] = ["llama", "qwen2", "qwen3", "phi3"];

/// RMS normalisation with a learned scale.
struct RmsNorm {
    weight: Tensor,
    eps: f32,
}

impl RmsNorm {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        candle_nn::ops::rms_norm(x, &self.weight, self.eps)
    }
}

/// The keys of a Hugging Face `config.json` (Llama, Mistral, Qwen 2 / 3, Phi-3) the model needs.
#[derive(Debug, Clone, Deserialize)]
pub struct HfLlamaConfig {
    /// `llama`, `mistral`, `qwen2`, `qwen3`, `phi3`; reported as the model's architecture.
    #[serde(default)]
    pub model_type: Option<String>,
    pub hidden_size: usize,
    pub intermediate_size: usize,
    pub num_hidden_layers: usize,
    pub num_attention_heads: usize,
    pub num_key_value_heads: Option<usize>,
    /// Head width where it is not `hidden_size / num_attention_heads` (Qwen 3).
    pub head_dim: Option<usize>,
    pub rms_norm_eps: f64,
    #[serde(default = "default_theta")]
    pub rope_theta: f32,
    pub max_position_embeddings: Option<usize>,
    /// Phi-3's LongRoPE: the context its short factors are for.
    pub original_max_position_embeddings: Option<usize>,
    /// Fraction of each head that is rotated (Phi-4-mini 0.75).
    pub partial_rotary_factor: Option<f64>,
    #[serde(default)]
    pub tie_word_embeddings: bool,
    pub rope_scaling: Option<RopeScaling>,
    /// Mistral's attention window; Qwen 2 names one but switches it off with
    /// `use_sliding_window = false`.
    pub sliding_window: Option<usize>,
    pub use_sliding_window: Option<bool>,
    pub bos_token_id: Option<u32>,
    pub eos_token_id: Option<serde_json::Value>,
}

fn default_theta() -> f32 {
    10_000.0
}

/// `rope_scaling` of Llama 3.1 (`rope_type = "llama3"`) or Phi-3 (`longrope`, also `su`).
#[derive(Debug, Clone, Deserialize)]
pub struct RopeScaling {
    #[serde(alias = "type")]
    pub rope_type: String,
    #[serde(default = "one")]
    pub factor: f32,
    #[serde(default = "one")]
    pub low_freq_factor: f32,
    #[serde(default = "four")]
    pub high_freq_factor: f32,
    #[serde(default = "eight_k")]
    pub original_max_position_embeddings: usize,
    #[serde(default)]
    pub short_factor: Vec<f32>,
    #[serde(default)]
    pub long_factor: Vec<f32>,
}

fn one() -> f32 {
    1.0
}
fn four() -> f32 {
    4.0
}
fn eight_k() -> usize {
    8192
}

impl RopeScaling {
    /// Llama 3.1's divisor of each rotary frequency: 1 for short wavelengths, `factor` for long
    /// ones, a linear blend of the two frequencies in between.
    fn llama3_divisors(&self, head_dim: usize, base: f32) -> Vec<f32> {
        let old = self.original_max_position_embeddings as f32;
        let (low_wavelen, high_wavelen) = (old / self.low_freq_factor, old / self.high_freq_factor);
        (0..head_dim)
            .step_by(2)
            .map(|i| {
                let freq = 1.0 / base.powf(i as f32 / head_dim as f32);
                let wavelen = std::f32::consts::TAU / freq;
                let scaled = if wavelen < high_wavelen {
                    freq
                } else if wavelen > low_wavelen {
                    freq / self.factor
                } else {
                    let smooth = (old / wavelen - self.low_freq_factor)
                        / (self.high_freq_factor - self.low_freq_factor);
                    (1.0 - smooth) * freq / self.factor + smooth * freq
                };
                freq / scaled
            })
            .collect()
    }
}

/// LongRoPE's scale of cos and sin for a model stretched from `original` to `max` positions:
/// `sqrt(1 + ln(max / original) / ln(original))`, 1 when it is not stretched.
fn longrope_attn_factor(max: usize, original: usize) -> f32 {
    let s = max as f32 / original as f32;
    if s <= 1.0 || original < 2 {
        1.0
    } else {
        (1.0 + s.ln() / (original as f32).ln()).sqrt()
    }
}

/// The query, key and value projections: three matrices, or one whose output is q, k and v in
/// turn (Phi-3's `attn_qkv`).
enum Qkv {
    Split(Linear, Linear, Linear),
    Fused(Linear),
}

/// The gate and up projections of the gated FFN: two matrices, or one whose output is the gate
/// then the up half (Phi-3's `ffn_up`).
enum GateUp {
    Split(Linear, Linear),
    Fused(Linear),
}

struct Layer {
    qkv: Qkv,
    /// Added to q, k and v (Qwen 2).
    qkv_bias: Option<[Tensor; 3]>,
    /// Normalizes each query and each key head before RoPE (Qwen 3).
    qk_norm: Option<[RmsNorm; 2]>,
    wo: Linear,
    attn_norm: RmsNorm,
    ffn_norm: RmsNorm,
    gate_up: GateUp,
    down: Linear,
}

/// Where a layer's tensors are in one checkpoint format: `{layer}.{name}.weight` (`.bias`).
struct Names {
    layer: &'static str,
    q: &'static str,
    k: &'static str,
    v: &'static str,
    qkv: &'static str,
    o: &'static str,
    q_norm: &'static str,
    k_norm: &'static str,
    attn_norm: &'static str,
    ffn_norm: &'static str,
    gate: &'static str,
    up: &'static str,
    gate_up: &'static str,
    down: &'static str,
}

const GGUF_NAMES: Names = Names {
    layer: "blk",
    q: "attn_q",
    k: "attn_k",
    v: "attn_v",
    qkv: "attn_qkv",
    o: "attn_output",
    q_norm: "attn_q_norm",
    k_norm: "attn_k_norm",
    attn_norm: "attn_norm",
    ffn_norm: "ffn_norm",
    gate: "ffn_gate",
    up: "ffn_up",
    gate_up: "ffn_up",
    down: "ffn_down",
};

const HF_NAMES: Names = Names {
    layer: "model.layers",
    q: "self_attn.q_proj",
    k: "self_attn.k_proj",
    v: "self_attn.v_proj",
    qkv: "self_attn.qkv_proj",
    o: "self_attn.o_proj",
    q_norm: "self_attn.q_norm",
    k_norm: "self_attn.k_norm",
    attn_norm: "input_layernorm",
    ffn_norm: "post_attention_layernorm",
    gate: "mlp.gate_proj",
    up: "mlp.up_proj",
    gate_up: "mlp.gate_up_proj",
    down: "mlp.down_proj",
};

/// A checkpoint's tensors by full name.
trait Weights {
    fn has(&self, name: &str) -> bool;
    fn matrix(&mut self, name: &str) -> Result<Linear, ModelError>;
    /// A norm scale or a bias, f32.
    fn vector(&mut self, name: &str) -> Result<Tensor, ModelError>;
}

impl Layer {
    /// Layer `i`, its kind read off which tensors the checkpoint has.
    fn load(w: &mut dyn Weights, n: &Names, i: usize, eps: f32) -> Result<Self, ModelError> {
        let name = |s: &str, what: &str| format!("{}.{i}.{s}.{what}", n.layer);
        let qkv = if w.has(&name(n.qkv, "weight")) {
            Qkv::Fused(w.matrix(&name(n.qkv, "weight"))?)
        } else {
            Qkv::Split(
                w.matrix(&name(n.q, "weight"))?,
                w.matrix(&name(n.k, "weight"))?,
                w.matrix(&name(n.v, "weight"))?,
            )
        };
        let qkv_bias = if w.has(&name(n.q, "bias")) {
            Some([
                w.vector(&name(n.q, "bias"))?,
                w.vector(&name(n.k, "bias"))?,
                w.vector(&name(n.v, "bias"))?,
            ])
        } else {
            None
        };
        let norm = |w: &mut dyn Weights, s: &str| -> Result<RmsNorm, ModelError> {
            Ok(RmsNorm {
                weight: w.vector(&name(s, "weight"))?,
                eps,
            })
        };
        let qk_norm = if w.has(&name(n.q_norm, "weight")) {
            Some([norm(w, n.q_norm)?, norm(w, n.k_norm)?])
        } else {
            None
        };
        let (attn_norm, ffn_norm) = (norm(w, n.attn_norm)?, norm(w, n.ffn_norm)?);
        let gate_up = if w.has(&name(n.gate, "weight")) {
            GateUp::Split(
                w.matrix(&name(n.gate, "weight"))?,
                w.matrix(&name(n.up, "weight"))?,
            )
        } else {
            GateUp::Fused(w.matrix(&name(n.gate_up, "weight"))?)
        };
        Ok(Layer {
            qkv,
            qkv_bias,
            qk_norm,
            wo: w.matrix(&name(n.o, "weight"))?,
            attn_norm,
            ffn_norm,
            gate_up,
            down: w.matrix(&name(n.down, "weight"))?,
        })
    }
}

/// A GGUF's tensors, Q8_0 matrices packed for `level`.
struct GgufWeights<'a> {
    ct: &'a gguf_file::Content,
    f: &'a mut std::fs::File,
    path: &'a Path,
    level: Option<Level>,
}

impl GgufWeights<'_> {
    fn qtensor(&mut self, name: &str) -> Result<candle_core::quantized::QTensor, ModelError> {
        read_qtensor(self.ct, self.f, self.path, name)
    }
}

impl Weights for GgufWeights<'_> {
    fn has(&self, name: &str) -> bool {
        self.ct.tensor_infos.contains_key(name)
    }
    fn matrix(&mut self, name: &str) -> Result<Linear, ModelError> {
        Linear::from_gguf(self.ct, self.f, self.path, name, self.level)
    }
    fn vector(&mut self, name: &str) -> Result<Tensor, ModelError> {
        Ok(self.qtensor(name)?.dequantize(&Device::Cpu)?)
    }
}

/// A Hugging Face checkpoint's tensors, f32.
struct HfWeights {
    tensors: HashMap<String, Tensor>,
    /// Named in a missing-tensor error.
    first: PathBuf,
    files: usize,
}

impl HfWeights {
    fn take(&mut self, name: &str) -> Result<Tensor, ModelError> {
        let t = self.tensors.remove(name).ok_or_else(|| ModelError::File {
            file: self.first.display().to_string(),
            message: format!("no tensor `{name}` in {} file(s)", self.files),
        })?;
        Ok(t.to_dtype(DType::F32)?)
    }
}

impl Weights for HfWeights {
    fn has(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }
    fn matrix(&mut self, name: &str) -> Result<Linear, ModelError> {
        Ok(QMatMul::Tensor(self.take(name)?).into())
    }
    fn vector(&mut self, name: &str) -> Result<Tensor, ModelError> {
        self.take(name)
    }
}

/// The attention geometry and positional encoding of one model.
struct Shape {
    n_head: usize,
    n_kv: usize,
    head_dim: usize,
    /// Leading dimensions of each head that are rotated (`head_dim` but for partial rotary).
    rope_dim: usize,
}

impl Shape {
    /// Checks the head counts and widths.
    fn new(
        hidden: usize,
        n_head: usize,
        n_kv: usize,
        head_dim: Option<usize>,
        rope_dim: Option<usize>,
    ) -> Result<Self, String> {
        if n_head == 0 || n_kv == 0 || !n_head.is_multiple_of(n_kv) {
            return Err(format!(
                "{n_head} heads and {n_kv} key/value heads: the heads must be a multiple of the \
                 key/value heads"
            ));
        }
        let head_dim = match head_dim {
            Some(d) => d,
            None if hidden.is_multiple_of(n_head) => hidden / n_head,
            None => {
                return Err(format!(
                    "{hidden} wide with {n_head} heads and no head width given"
                ))
            }
        };
        let rope_dim = rope_dim.unwrap_or(head_dim);
        if head_dim == 0
            || !head_dim.is_multiple_of(2)
            || !rope_dim.is_multiple_of(2)
            || rope_dim > head_dim
        {
            return Err(format!(
                "heads {head_dim} wide with {rope_dim} rotated dimensions: both must be even, \
                 the rotated ones at most the head width"
            ));
        }
        Ok(Shape {
            n_head,
            n_kv,
            head_dim,
            rope_dim,
        })
    }
}

pub struct Llama {
    /// `general.architecture` (GGUF) or `model_type` (Hugging Face).
    arch: String,
    embed: EmbedOutput,
    layers: Vec<Layer>,
    norm: RmsNorm,
    shape: Shape,
    /// `(cos, sin)`, `(context, rope_dim / 2)`.
    rope: (Tensor, Tensor),
    /// GGUF's interleaved rotary layout, else the half-split one.
    interleaved: bool,
    /// Keys this many positions back or more are hidden (Mistral, Phi-3).
    window: Option<usize>,
    pub context: usize,
    device: Device,
}

/// `(cos, sin)` scaled by `attn_factor` (LongRoPE), unchanged at 1.
fn scaled(rope: (Tensor, Tensor), attn_factor: f32) -> candle_core::Result<(Tensor, Tensor)> {
    if attn_factor == 1.0 {
        return Ok(rope);
    }
    let f = attn_factor as f64;
    Ok(((rope.0 * f)?, (rope.1 * f)?))
}

impl Llama {
    /// Builds the model from an open GGUF (`general.architecture` one of [`ARCHITECTURES`]) for
    /// at most `opts.context` positions.
    pub fn from_gguf(
        ct: &gguf_file::Content,
        f: &mut std::fs::File,
        path: &Path,
        opts: LoadOptions,
    ) -> Result<Self, ModelError> {
        let level = opts.level(path)?;
        let file_err = |m: String| ModelError::File {
            file: path.display().to_string(),
            message: m,
        };
        let arch = super::common::gguf_arch(ct);
        if !ARCHITECTURES.contains(&arch.as_str()) {
            return Err(file_err(format!(
                "architecture {arch:?} is not one of the Llama family ({})",
                ARCHITECTURES.join(", ")
            )));
        }
        let key = |k: &str| format!("{arch}.{k}");
        let u = |k: &str| gguf_usize(ct, &key(k), path);
        let opt_u = |k: &str| -> Result<Option<usize>, ModelError> {
            match ct.metadata.contains_key(&key(k)) {
                true => u(k).map(Some),
                false => Ok(None),
            }
        };
        let f32_md = |k: &str| ct.metadata.get(&key(k)).and_then(|v| v.to_f32().ok());
        let n_head = u("attention.head_count")?;
        let hidden = u("embedding_length")?;
        let head_dim = opt_u("attention.key_length")?;
        if let (Some(k), Some(v)) = (head_dim, opt_u("attention.value_length")?) {
            if k != v {
                return Err(file_err(format!(
                    "`{}` {v} differs from `{}` {k}: keys and values of one width only",
                    key("attention.value_length"),
                    key("attention.key_length")
                )));
            }
        }
        let shape = Shape::new(
            hidden,
            n_head,
            opt_u("attention.head_count_kv")?.unwrap_or(n_head),
            head_dim,
            opt_u("rope.dimension_count")?,
        )
        .map_err(file_err)?;
        let layers_n = u("block_count")?;
        let max_ctx = opt_u("context_length")?.unwrap_or(opts.context);
        let eps = f32_md("attention.layer_norm_rms_epsilon").unwrap_or(1e-5);
        let base = f32_md("rope.freq_base").unwrap_or(10_000.0);
        let window = opt_u("attention.sliding_window")?;
        let context = opts.context.min(max_ctx).max(16);
        let dev = Device::Cpu;
        let mut w = GgufWeights { ct, f, path, level };
        // Llama 3.1 divides its frequencies by `rope_freqs`; Phi-3 by its short factors within
        // the original context and its long ones beyond.
        let original = opt_u("rope.scaling.original_context_length")?.unwrap_or(max_ctx);
        let factors_name = if w.has("rope_freqs.weight") {
            Some("rope_freqs.weight")
        } else if context > original && w.has("rope_factors_long.weight") {
            Some("rope_factors_long.weight")
        } else if w.has("rope_factors_short.weight") {
            Some("rope_factors_short.weight")
        } else {
            None
        };
        let factors = match factors_name {
            Some(n) => Some(w.vector(n)?.to_vec1::<f32>()?),
            None => None,
        };
        if let Some(fs) = &factors {
            if fs.len() != shape.rope_dim / 2 {
                return Err(file_err(format!(
                    "`{}` has {} factors for {} rotary frequencies",
                    factors_name.unwrap_or_default(),
                    fs.len(),
                    shape.rope_dim / 2
                )));
            }
        }
        let attn_factor = f32_md("rope.scaling.attn_factor").unwrap_or(1.0);
        let embed = EmbedOutput::from_gguf(ct, w.f, path, level, DType::F32, &dev)?;
        let norm = RmsNorm {
            weight: w.vector("output_norm.weight")?,
            eps,
        };
        let layers = (0..layers_n)
            .map(|i| Layer::load(&mut w, &GGUF_NAMES, i, eps))
            .collect::<Result<Vec<_>, _>>()?;
        let rope = rope_tables(shape.rope_dim, base, factors.as_deref(), context, &dev)?;
        Ok(Llama {
            // Only `llama` GGUFs store q and k permuted for the interleaved rotation.
            interleaved: arch == "llama",
            arch,
            embed,
            layers,
            norm,
            shape,
            rope: scaled(rope, attn_factor)?,
            window,
            context,
            device: dev,
        })
    }

    /// Loads a Hugging Face checkpoint: `path` is a directory with `config.json` and one or more
    /// `*.safetensors` (weights of any float type, computed in f32), or one `.safetensors` file next
    /// to its `config.json`. Returns the model and the parsed config.
    pub fn from_safetensors(
        path: &Path,
        context: usize,
    ) -> Result<(Self, HfLlamaConfig), ModelError> {
        let (dir, files) = safetensors_files(path)?;
        let file_err = |f: &Path, m: String| ModelError::File {
            file: f.display().to_string(),
            message: m,
        };
        let cfg_path = dir.join("config.json");
        let text =
            std::fs::read_to_string(&cfg_path).map_err(|e| file_err(&cfg_path, e.to_string()))?;
        let cfg: HfLlamaConfig =
            serde_json::from_str(&text).map_err(|e| file_err(&cfg_path, e.to_string()))?;
        let dev = Device::Cpu;
        let mut w = HfWeights {
            tensors: HashMap::new(),
            first: files[0].clone(),
            files: files.len(),
        };
        for f in &files {
            let m =
                candle_core::safetensors::load(f, &dev).map_err(|e| file_err(f, e.to_string()))?;
            w.tensors.extend(m);
        }
        let head_dim = cfg
            .head_dim
            .or((cfg.num_attention_heads > 0).then(|| cfg.hidden_size / cfg.num_attention_heads));
        let rope_dim = match (cfg.partial_rotary_factor, head_dim) {
            (Some(p), Some(d)) => Some((p * d as f64) as usize),
            _ => None,
        };
        let shape = Shape::new(
            cfg.hidden_size,
            cfg.num_attention_heads,
            cfg.num_key_value_heads.unwrap_or(cfg.num_attention_heads),
            cfg.head_dim,
            rope_dim,
        )
        .map_err(|m| file_err(&cfg_path, m))?;
        let eps = cfg.rms_norm_eps as f32;
        let embed_rows = w.take("model.embed_tokens.weight")?;
        let output = if cfg.tie_word_embeddings {
            QMatMul::Tensor(embed_rows.clone())
        } else {
            QMatMul::Tensor(w.take("lm_head.weight")?)
        };
        let embed = EmbedOutput::from_dense(embed_rows, output.into())?;
        let norm = RmsNorm {
            weight: w.take("model.norm.weight")?,
            eps,
        };
        let layers = (0..cfg.num_hidden_layers)
            .map(|i| Layer::load(&mut w, &HF_NAMES, i, eps))
            .collect::<Result<Vec<_>, _>>()?;
        let max_ctx = cfg.max_position_embeddings.unwrap_or(context);
        let context = context.min(max_ctx).max(16);
        let (factors, attn_factor) = match &cfg.rope_scaling {
            Some(r) if r.rope_type == "llama3" => {
                (Some(r.llama3_divisors(shape.rope_dim, cfg.rope_theta)), 1.0)
            }
            Some(r) if r.rope_type == "longrope" || r.rope_type == "su" => {
                let original = cfg.original_max_position_embeddings.unwrap_or(max_ctx);
                let fs = if context > original {
                    &r.long_factor
                } else {
                    &r.short_factor
                };
                if fs.len() != shape.rope_dim / 2 {
                    return Err(file_err(
                        &cfg_path,
                        format!(
                            "`rope_scaling` has {} factors for {} rotary frequencies",
                            fs.len(),
                            shape.rope_dim / 2
                        ),
                    ));
                }
                (Some(fs.clone()), longrope_attn_factor(max_ctx, original))
            }
            _ => (None, 1.0),
        };
        let rope = rope_tables(
            shape.rope_dim,
            cfg.rope_theta,
            factors.as_deref(),
            context,
            &dev,
        )?;
        let window = cfg
            .sliding_window
            .filter(|_| cfg.use_sliding_window != Some(false));
        Ok((
            Llama {
                arch: cfg.model_type.clone().unwrap_or_else(|| "llama".into()),
                embed,
                layers,
                norm,
                shape,
                rope: scaled(rope, attn_factor)?,
                interleaved: false,
                window,
                context,
                device: dev,
            },
            cfg,
        ))
    }

    /// `general.architecture` of the GGUF, or the checkpoint's `model_type`.
    pub fn arch(&self) -> &str {
        &self.arch
    }

    pub fn new_cache(&self) -> KvCache {
        KvCache::new(self.layers.len())
    }

    pub fn vocab(&self) -> usize {
        self.embed.vocab()
    }

    /// Rotates the first `rope_dim` dimensions of each head of `t (1, n, l, head_dim)`.
    fn rotate(&self, t: &Tensor, cos: &Tensor, sin: &Tensor) -> candle_core::Result<Tensor> {
        let rope = if self.interleaved {
            candle_nn::rotary_emb::rope_i
        } else {
            candle_nn::rotary_emb::rope
        };
        let Shape {
            head_dim, rope_dim, ..
        } = self.shape;
        if rope_dim == head_dim {
            return rope(t, cos, sin);
        }
        let turned = rope(&t.narrow(3, 0, rope_dim)?.contiguous()?, cos, sin)?;
        Tensor::cat(&[&turned, &t.narrow(3, rope_dim, head_dim - rope_dim)?], 3)?.contiguous()
    }
}

/// The directory and the weight files of a Hugging Face checkpoint at `path`.
fn safetensors_files(path: &Path) -> Result<(PathBuf, Vec<PathBuf>), ModelError> {
    let err = |m: String| ModelError::File {
        file: path.display().to_string(),
        message: m,
    };
    if path.is_file() {
        let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        return Ok((dir, vec![path.to_path_buf()]));
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| err(e.to_string()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(err("no *.safetensors file in this directory".into()));
    }
    Ok((path.to_path_buf(), files))
}

impl Decoder for Llama {
    fn forward_last(
        &self,
        tokens: &[u32],
        cache: &mut KvCache,
        n: usize,
    ) -> Result<Tensor, ModelError> {
        let l = tokens.len();
        let past = cache.len();
        cache.check(l, self.context, self.layers.len())?;
        last_n_check(n, l)?;
        let Shape {
            n_head,
            n_kv,
            head_dim,
            ..
        } = self.shape;
        let mut x = self.embed.embed(tokens, &self.device)?.unsqueeze(0)?;
        let cos = self.rope.0.narrow(0, past, l)?;
        let sin = self.rope.1.narrow(0, past, l)?;
        let (q_w, kv_w) = (n_head * head_dim, n_kv * head_dim);
        for (layer, kv) in self.layers.iter().zip(cache.layers.iter_mut()) {
            let h = layer.attn_norm.forward(&x)?;
            let (mut q, mut k, mut v) = match &layer.qkv {
                Qkv::Split(wq, wk, wv) => (wq.forward(&h)?, wk.forward(&h)?, wv.forward(&h)?),
                Qkv::Fused(w) => {
                    let y = w.forward(&h)?;
                    (
                        y.narrow(2, 0, q_w)?,
                        y.narrow(2, q_w, kv_w)?,
                        y.narrow(2, q_w + kv_w, kv_w)?,
                    )
                }
            };
            if let Some([bq, bk, bv]) = &layer.qkv_bias {
                (q, k, v) = (
                    q.broadcast_add(bq)?,
                    k.broadcast_add(bk)?,
                    v.broadcast_add(bv)?,
                );
            }
            let heads = |t: Tensor, n: usize| -> candle_core::Result<Tensor> {
                t.contiguous()?
                    .reshape((1, l, n, head_dim))?
                    .transpose(1, 2)?
                    .contiguous()
            };
            let (mut q, mut k, v) = (heads(q, n_head)?, heads(k, n_kv)?, heads(v, n_kv)?);
            if let Some([nq, nk]) = &layer.qk_norm {
                (q, k) = (nq.forward(&q)?, nk.forward(&k)?);
            }
            let (q, k) = (self.rotate(&q, &cos, &sin)?, self.rotate(&k, &cos, &sin)?);
            let o = attend(&q, &k, &v, kv, past, self.context, self.window)?;
            let h = (layer.wo.forward(&o)? + &x)?;
            let f = layer.ffn_norm.forward(&h)?;
            let (g, u) = match &layer.gate_up {
                GateUp::Split(gate, up) => (gate.forward(&f)?, up.forward(&f)?),
                GateUp::Fused(w) => {
                    let y = w.forward(&f)?;
                    let half = y.dim(2)? / 2;
                    (y.narrow(2, 0, half)?, y.narrow(2, half, half)?)
                }
            };
            x = (layer.down.forward(&(candle_nn::ops::silu(&g)? * u)?)? + h)?;
        }
        cache.advance(l);
        let last = x.i((0, l - n.., ..))?;
        Ok(self.norm.forward(&last)?)
    }
    fn head(&self) -> &EmbedOutput {
        &self.embed
    }
}
