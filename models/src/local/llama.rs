//! Llama 3 / 3.1 (and the same decoder in Llama 2, Mistral and TinyLlama) on candle, from a GGUF
//! file or from Hugging Face safetensors + `config.json`: our forward pass, like [`super::gemma3`],
//! so the context is bounded by the configured length and the KV cache can be cut back to a shared
//! prefix (candle's `quantized_llama` keeps its cache private and sizes RoPE for 4 096 positions).
//!
//! Per layer: `h = x + wo(attn(attn_norm(x)))`, `y = h + down(silu(gate(f)) * up(f))` with
//! `f = ffn_norm(h)`. Attention: grouped-query, rotary embeddings on q and k (base
//! `rope.freq_base` / `rope_theta`) in GGUF's interleaved layout (pairs `2i, 2i + 1`, as llama.cpp's
//! converter permutes q and k) or Hugging Face's half-split one (pairs `i, i + d/2`), Llama 3.1's
//! per-frequency divisors (`rope_freqs.weight` in GGUF, `rope_scaling` of type `llama3` in
//! `config.json`), scale `1/sqrt(head_dim)`, causal mask. The output projection is its own matrix
//! or the tied embedding.

use super::common::{
    attend, causal_mask, gguf_usize, rope_tables, Decoder, KvCache, LoadOptions, ModelError,
};
use super::linear::{EmbedOutput, Linear};
use candle_core::quantized::{gguf_file, QMatMul};
use candle_core::{DType, Device, IndexOp, Module, Tensor};
use serde::Deserialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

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

/// The keys of a Hugging Face Llama `config.json` the model needs.
#[derive(Debug, Clone, Deserialize)]
pub struct HfLlamaConfig {
    pub hidden_size: usize,
    pub intermediate_size: usize,
    pub num_hidden_layers: usize,
    pub num_attention_heads: usize,
    pub num_key_value_heads: Option<usize>,
    pub rms_norm_eps: f64,
    #[serde(default = "default_theta")]
    pub rope_theta: f32,
    pub max_position_embeddings: Option<usize>,
    #[serde(default)]
    pub tie_word_embeddings: bool,
    pub rope_scaling: Option<RopeScaling>,
    pub bos_token_id: Option<u32>,
    pub eos_token_id: Option<serde_json::Value>,
}

fn default_theta() -> f32 {
    10_000.0
}

/// `rope_scaling` of Llama 3.1 (`rope_type = "llama3"`).
#[derive(Debug, Clone, Deserialize)]
pub struct RopeScaling {
    #[serde(alias = "type")]
    pub rope_type: String,
    pub factor: f32,
    #[serde(default = "one")]
    pub low_freq_factor: f32,
    #[serde(default = "four")]
    pub high_freq_factor: f32,
    #[serde(default = "eight_k")]
    pub original_max_position_embeddings: usize,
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
    fn divisors(&self, head_dim: usize, base: f32) -> Vec<f32> {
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

struct Layer {
    wq: Linear,
    wk: Linear,
    wv: Linear,
    wo: Linear,
    attn_norm: RmsNorm,
    ffn_norm: RmsNorm,
    gate: Linear,
    up: Linear,
    down: Linear,
}

pub struct Llama {
    embed: EmbedOutput,
    layers: Vec<Layer>,
    norm: RmsNorm,
    n_head: usize,
    n_kv: usize,
    head_dim: usize,
    /// `(cos, sin)`, `(context, head_dim / 2)`.
    rope: (Tensor, Tensor),
    /// GGUF's interleaved rotary layout, else Hugging Face's half-split one.
    interleaved: bool,
    pub context: usize,
    device: Device,
}

impl Llama {
    /// Builds the model from an open GGUF (`general.architecture = llama`) for at most `context`
    /// positions.
    pub fn from_gguf(
        ct: &gguf_file::Content,
        f: &mut std::fs::File,
        path: &Path,
        opts: LoadOptions,
    ) -> Result<Self, ModelError> {
        let context = opts.context;
        let level = opts.level(path)?;
        let file_err = |m: String| ModelError::File {
            file: path.display().to_string(),
            message: m,
        };
        let u = |k: &str| gguf_usize(ct, &format!("llama.{k}"), path);
        let n_head = u("attention.head_count")?;
        let n_kv = u("attention.head_count_kv").unwrap_or(n_head);
        let layers_n = u("block_count")?;
        let hidden = u("embedding_length")?;
        if n_head == 0 || hidden % n_head != 0 || n_kv == 0 || n_head % n_kv != 0 {
            return Err(file_err(format!(
                "{hidden} wide with {n_head} heads and {n_kv} key/value heads is not a Llama shape"
            )));
        }
        let head_dim = hidden / n_head;
        let max_ctx = u("context_length").unwrap_or(context);
        let f32_md = |k: &str| {
            ct.metadata
                .get(&format!("llama.{k}"))
                .and_then(|v| v.to_f32().ok())
        };
        let eps = f32_md("attention.layer_norm_rms_epsilon").unwrap_or(1e-5) as f64;
        let base = f32_md("rope.freq_base").unwrap_or(10_000.0);
        let context = context.min(max_ctx).max(16);
        let dev = Device::Cpu;
        let mut tensor = |name: &str| {
            ct.tensor(f, name, &dev)
                .map_err(|e| file_err(format!("tensor {name}: {e}")))
        };
        let factors = match tensor("rope_freqs.weight") {
            Ok(t) => Some(t.dequantize(&dev)?.to_vec1::<f32>()?),
            Err(_) => None,
        };
        let embed = EmbedOutput::from_gguf(ct, &mut tensor, level, DType::F32, &dev)?;
        let mut norm_of = |name: &str| -> Result<RmsNorm, ModelError> {
            Ok(RmsNorm {
                weight: tensor(name)?.dequantize(&dev)?,
                eps: eps as f32,
            })
        };
        let norm = norm_of("output_norm.weight")?;
        let mut layers = Vec::with_capacity(layers_n);
        for i in 0..layers_n {
            let p = format!("blk.{i}");
            let mut m = |s: &str| -> Result<Linear, ModelError> {
                Ok(Linear::new(tensor(&format!("{p}.{s}.weight"))?, level)?)
            };
            let (wq, wk, wv, wo) = (m("attn_q")?, m("attn_k")?, m("attn_v")?, m("attn_output")?);
            let (gate, up, down) = (m("ffn_gate")?, m("ffn_up")?, m("ffn_down")?);
            let mut n = |s: &str| -> Result<RmsNorm, ModelError> {
                Ok(RmsNorm {
                    weight: tensor(&format!("{p}.{s}.weight"))?.dequantize(&dev)?,
                    eps: eps as f32,
                })
            };
            layers.push(Layer {
                wq,
                wk,
                wv,
                wo,
                attn_norm: n("attn_norm")?,
                ffn_norm: n("ffn_norm")?,
                gate,
                up,
                down,
            });
        }
        let rope = rope_tables(head_dim, base, factors.as_deref(), context, &dev)?;
        Ok(Llama {
            embed,
            layers,
            norm,
            n_head,
            n_kv,
            head_dim,
            rope,
            interleaved: true,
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
        let mut tensors: HashMap<String, (Tensor, PathBuf)> = HashMap::new();
        for f in &files {
            let m =
                candle_core::safetensors::load(f, &dev).map_err(|e| file_err(f, e.to_string()))?;
            tensors.extend(m.into_iter().map(|(k, v)| (k, (v, f.clone()))));
        }
        let first = files[0].clone();
        let mut take = |name: &str| -> Result<Tensor, ModelError> {
            let (t, _) = tensors.remove(name).ok_or_else(|| {
                file_err(
                    &first,
                    format!("no tensor `{name}` in {} file(s)", files.len()),
                )
            })?;
            Ok(t.to_dtype(DType::F32)?)
        };
        let (hidden, n_head) = (cfg.hidden_size, cfg.num_attention_heads);
        let n_kv = cfg.num_key_value_heads.unwrap_or(n_head);
        if n_head == 0 || hidden % n_head != 0 || n_kv == 0 || n_head % n_kv != 0 {
            return Err(file_err(
                &cfg_path,
                format!("{hidden} wide with {n_head} heads and {n_kv} key/value heads is not a Llama shape"),
            ));
        }
        let head_dim = hidden / n_head;
        let eps = cfg.rms_norm_eps as f32;
        let embed_rows = take("model.embed_tokens.weight")?;
        let output = if cfg.tie_word_embeddings {
            QMatMul::Tensor(embed_rows.clone())
        } else {
            QMatMul::Tensor(take("lm_head.weight")?)
        };
        let embed = EmbedOutput::from_dense(embed_rows, output.into())?;
        let norm = RmsNorm {
            weight: take("model.norm.weight")?,
            eps,
        };
        let mut layers = Vec::with_capacity(cfg.num_hidden_layers);
        for i in 0..cfg.num_hidden_layers {
            let p = format!("model.layers.{i}");
            let mut m = |s: &str| -> Result<Linear, ModelError> {
                Ok(QMatMul::Tensor(take(&format!("{p}.{s}.weight"))?).into())
            };
            let (wq, wk, wv, wo) = (
                m("self_attn.q_proj")?,
                m("self_attn.k_proj")?,
                m("self_attn.v_proj")?,
                m("self_attn.o_proj")?,
            );
            let (gate, up, down) = (m("mlp.gate_proj")?, m("mlp.up_proj")?, m("mlp.down_proj")?);
            let mut n = |s: &str| -> Result<RmsNorm, ModelError> {
                Ok(RmsNorm {
                    weight: take(&format!("{p}.{s}.weight"))?,
                    eps,
                })
            };
            layers.push(Layer {
                wq,
                wk,
                wv,
                wo,
                attn_norm: n("input_layernorm")?,
                ffn_norm: n("post_attention_layernorm")?,
                gate,
                up,
                down,
            });
        }
        let factors = cfg
            .rope_scaling
            .as_ref()
            .filter(|r| r.rope_type == "llama3")
            .map(|r| r.divisors(head_dim, cfg.rope_theta));
        let context = context
            .min(cfg.max_position_embeddings.unwrap_or(context))
            .max(16);
        let rope = rope_tables(head_dim, cfg.rope_theta, factors.as_deref(), context, &dev)?;
        Ok((
            Llama {
                embed,
                layers,
                norm,
                n_head,
                n_kv,
                head_dim,
                rope,
                interleaved: false,
                context,
                device: dev,
            },
            cfg,
        ))
    }

    pub fn new_cache(&self) -> KvCache {
        KvCache::new(self.layers.len())
    }

    pub fn vocab(&self) -> usize {
        self.embed.vocab()
    }

    /// [`Decoder::forward_hidden`].
    pub fn forward_hidden(
        &self,
        tokens: &[u32],
        cache: &mut KvCache,
    ) -> Result<Tensor, ModelError> {
        let l = tokens.len();
        let past = cache.len();
        cache.check(l, self.context, self.layers.len())?;
        let mut x = self.embed.embed(tokens, &self.device)?.unsqueeze(0)?;
        let mask = if l > 1 {
            Some(causal_mask(l, past, None, &self.device)?)
        } else {
            None
        };
        let cos = self.rope.0.narrow(0, past, l)?;
        let sin = self.rope.1.narrow(0, past, l)?;
        for (layer, kv) in self.layers.iter().zip(cache.layers.iter_mut()) {
            let h = layer.attn_norm.forward(&x)?;
            let heads = |t: Tensor, n: usize| -> candle_core::Result<Tensor> {
                t.reshape((1, l, n, self.head_dim))?
                    .transpose(1, 2)?
                    .contiguous()
            };
            let q = heads(layer.wq.forward(&h)?, self.n_head)?;
            let k = heads(layer.wk.forward(&h)?, self.n_kv)?;
            let v = heads(layer.wv.forward(&h)?, self.n_kv)?;
            let rope = if self.interleaved {
                candle_nn::rotary_emb::rope_i
            } else {
                candle_nn::rotary_emb::rope
            };
            let (q, k) = (rope(&q, &cos, &sin)?, rope(&k, &cos, &sin)?);
            let o = attend(&q, &k, &v, kv, past, self.context, mask.as_ref())?;
            let h = (layer.wo.forward(&o)? + &x)?;
            let f = layer.ffn_norm.forward(&h)?;
            let g = candle_nn::ops::silu(&layer.gate.forward(&f)?)?;
            let u = layer.up.forward(&f)?;
            x = (layer.down.forward(&(g * u)?)? + h)?;
        }
        cache.advance(l);
        let last = x.i((.., l - 1, ..))?;
        Ok(self.norm.forward(&last)?)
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
    fn forward_hidden(&self, tokens: &[u32], cache: &mut KvCache) -> Result<Tensor, ModelError> {
        Llama::forward_hidden(self, tokens, cache)
    }
    fn head(&self) -> &EmbedOutput {
        &self.embed
    }
}
