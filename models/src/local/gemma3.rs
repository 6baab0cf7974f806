//! Gemma 3 from a GGUF file on candle: our forward pass, so the context (RoPE tables, masks) is
//! bounded by the configured length and the KV cache can be cut back to a shared prefix.
//!
//! Per layer (pre- and post-norm residual blocks, as Gemma 3 defines them):
//! `h = x + post_attn_norm(attn(attn_norm(x)))`, `y = h + post_ffn_norm(down(gelu(gate(h)) * up(h)))`.
//! Attention: grouped-query, RMS-normed q and k per head, rotary embeddings (base 10 000 on the
//! sliding-window layers — five of every six — and `rope.freq_base` on the global ones), scale
//! `1/sqrt(head_dim)`, a causal mask that on sliding layers also hides keys
//! `attention.sliding_window` or more positions back (as llama.cpp does; the mask applies to
//! single decoding steps too once the window is full). Embeddings are scaled by `sqrt(hidden)`; the output
//! projection is the tied embedding matrix.
//!
//! Q5_0 tensors (this GGUF stores q/k/v and gate/up so, as 640 is not a multiple of 256) run on
//! candle's scalar Q5_0 kernel; with `requantize` they are converted to Q8_0 at load, and so,
//! where our int8 kernels run ([`super::linear`], the level `kernels` names), is every other
//! quantized matrix (Q4_K `attn_output`, Q6_K `ffn_down`): then no result depends on the other
//! positions of its pass, and batched, drafted and one-at-a-time decoding agree to the bit.

use super::activation::gelu_mul;
use super::common::{attend, gguf_arch, last_n_check, rope_tables, Decoder};
pub use super::common::{KvCache, LoadOptions, ModelError};
use super::linear::{EmbedOutput, Linear};
use super::lora::{base_of, Adapter};
use candle_core::quantized::{gguf_file, GgmlDType, QTensor};
use candle_core::{DType, Device, IndexOp, Module, Tensor, D};
use candle_transformers::quantized_nn::RmsNorm;
use std::path::Path;

struct Layer {
    wq: Linear,
    wk: Linear,
    wv: Linear,
    wo: Linear,
    q_norm: RmsNorm,
    k_norm: RmsNorm,
    attn_norm: RmsNorm,
    post_attn_norm: RmsNorm,
    ffn_norm: RmsNorm,
    post_ffn_norm: RmsNorm,
    gate: Linear,
    up: Linear,
    down: Linear,
    sliding: bool,
}

/// What a Gemma 3 GGUF's `gemma3.*` metadata says about its shape, with `context` bounded by
/// the file's `context_length` (at least 16 positions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hparams {
    pub n_head: usize,
    pub n_kv: usize,
    pub layers: usize,
    pub hidden: usize,
    pub head_dim: usize,
    pub window: usize,
    pub eps: f64,
    /// RoPE bases of the global and the sliding-window layers.
    pub base_global: f32,
    pub base_local: f32,
    /// Every `pattern`-th layer is global.
    pub pattern: usize,
    pub context: usize,
}

impl Hparams {
    pub fn read(ct: &gguf_file::Content, path: &Path, context: usize) -> Result<Self, ModelError> {
        let file_err = |m: String| ModelError::File {
            file: path.display().to_string(),
            message: m,
        };
        let md = |k: &str| {
            ct.metadata
                .get(&format!("gemma3.{k}"))
                .ok_or_else(|| file_err(format!("no `gemma3.{k}` in the metadata")))
        };
        let u = |k: &str| -> Result<usize, ModelError> {
            Ok(md(k)?.to_u32().map_err(|e| file_err(e.to_string()))? as usize)
        };
        let f = |k: &str| md(k).ok().and_then(|v| v.to_f32().ok());
        let max_ctx = u("context_length").unwrap_or(context);
        Ok(Self {
            n_head: u("attention.head_count")?,
            n_kv: u("attention.head_count_kv")?,
            layers: u("block_count")?,
            hidden: u("embedding_length")?,
            head_dim: u("attention.key_length")?,
            window: u("attention.sliding_window")?,
            eps: md("attention.layer_norm_rms_epsilon")?
                .to_f32()
                .map_err(|e| file_err(e.to_string()))? as f64,
            base_global: f("rope.freq_base").unwrap_or(1_000_000.0),
            base_local: f("rope.local_freq_base").unwrap_or(10_000.0),
            pattern: md("attention.sliding_window_type")
                .ok()
                .and_then(|v| v.to_u32().ok())
                .unwrap_or(6) as usize,
            context: context.min(max_ctx).max(16),
        })
    }
}

pub struct Gemma3 {
    embed: EmbedOutput,
    hidden: usize,
    layers: Vec<Layer>,
    norm: RmsNorm,
    n_head: usize,
    n_kv: usize,
    head_dim: usize,
    window: usize,
    /// `(cos, sin)`, `(context, head_dim / 2)`, for the sliding and the global layers.
    rope_local: (Tensor, Tensor),
    rope_global: (Tensor, Tensor),
    pub context: usize,
    device: Device,
    /// How many tensors were re-quantized Q5_0 → Q8_0 at load.
    pub requantized: usize,
}

impl Gemma3 {
    /// Loads `path` (architecture `gemma3`).
    pub fn load(path: &Path, opts: LoadOptions) -> Result<(Self, gguf_file::Content), ModelError> {
        crate::threads::pin();
        let file_err = |m: String| ModelError::File {
            file: path.display().to_string(),
            message: m,
        };
        let (mut f, ct) = super::common::open_gguf(
            path,
            " (install the small models with models/fetch-weights)",
        )?;
        super::common::quantized_kernels_run(&ct, path, opts.level(path)?)?;
        let arch = gguf_arch(&ct);
        if arch != "gemma3" {
            return Err(file_err(format!("architecture {arch:?} is not gemma3")));
        }
        let m = Self::from_gguf(&ct, &mut f, path, opts, None)?;
        Ok((m, ct))
    }

    /// Builds the model from an open GGUF whose architecture is `gemma3`. With an adapter
    /// (`file`, its pairs checked against this model first), every adapted matrix is merged at
    /// load, `W' = W + (alpha / r) · B · A`, and stored as Q8_0 on the packed int8 path (F32
    /// matrices stay F32).
    pub fn from_gguf(
        ct: &gguf_file::Content,
        f: &mut std::fs::File,
        path: &Path,
        opts: LoadOptions,
        adapter: Option<(&Path, &Adapter)>,
    ) -> Result<Self, ModelError> {
        let context = opts.context;
        let level = opts.level(path)?;
        let file_err = |m: String| ModelError::File {
            file: path.display().to_string(),
            message: m,
        };
        let Hparams {
            n_head,
            n_kv,
            layers: layers_n,
            hidden,
            head_dim,
            window,
            eps,
            base_global,
            base_local,
            pattern,
            context,
        } = Hparams::read(ct, path, context)?;
        let dev = Device::Cpu;
        if let Some((file, a)) = adapter {
            let shape_of = |name: &str| {
                ct.tensor_infos
                    .get(&format!("{name}.weight"))
                    .and_then(|i| i.shape.dims2().ok())
            };
            a.check_fits(file, &base_of(ct, path), path, shape_of)
                .map_err(|e| file_err(e.to_string()))?;
        }
        let mut requantized = 0;
        // With our kernels, every quantized matrix runs on them (K-quants too): then a
        // position's result does not depend on the other positions of its pass (candle's K-quant
        // kernels round differently for other row counts), so batched, drafted and
        // one-at-a-time decoding and a resumed prefix give the same bits.
        let requantizes = |d: GgmlDType| {
            use GgmlDType::{BF16, F16, F32, Q5_0, Q8_0};
            opts.requantize
                && (d == Q5_0 || (level.is_some() && !matches!(d, Q8_0 | F32 | F16 | BF16)))
        };
        let embed = EmbedOutput::from_gguf(ct, f, path, level, DType::F16, &dev)?;
        let mut tensor = |name: &str| -> Result<QTensor, ModelError> {
            ct.tensor(f, name, &dev)
                .map_err(|e| file_err(format!("tensor {name}: {e}")))
        };
        let mut matmul = |name: &str,
                          t: &mut dyn FnMut(&str) -> Result<QTensor, ModelError>|
         -> Result<Linear, ModelError> {
            let q = t(name)?;
            let key = name.trim_end_matches(".weight");
            if let Some((a_, b_)) = adapter
                .and_then(|(_, a)| a.pairs.get(key))
                .filter(|_| opts.lora_runtime)
            {
                let scale = adapter.map_or(1.0, |(_, a)| a.scale());
                let base = if requantizes(q.dtype()) {
                    requantized += 1;
                    Linear::q8_0_from(&q.dequantize(&dev)?, level)?
                } else {
                    Linear::new(q, level)?
                };
                return Ok(base.with_low_rank(a_, b_, scale)?);
            }
            let delta = match adapter {
                Some((_, a)) => a.delta(key)?,
                None => None,
            };
            if let Some(d) = delta {
                let w = (q.dequantize(&dev)?.to_dtype(DType::F32)? + d)?;
                if q.dtype() == GgmlDType::F32 {
                    return Ok(Linear::new(QTensor::quantize(&w, GgmlDType::F32)?, level)?);
                }
                return Ok(Linear::q8_0_from(&w, level)?);
            }
            if requantizes(q.dtype()) {
                requantized += 1;
                return Ok(Linear::q8_0_from(&q.dequantize(&dev)?, level)?);
            }
            Ok(Linear::new(q, level)?)
        };
        let norm = RmsNorm::from_qtensor(tensor("output_norm.weight")?, eps)?;
        let mut layers = Vec::with_capacity(layers_n);
        for i in 0..layers_n {
            let p = format!("blk.{i}");
            let mut n = |s: &str| -> Result<RmsNorm, ModelError> {
                Ok(RmsNorm::from_qtensor(
                    tensor(&format!("{p}.{s}.weight"))?,
                    eps,
                )?)
            };
            let q_norm = n("attn_q_norm")?;
            let k_norm = n("attn_k_norm")?;
            let attn_norm = n("attn_norm")?;
            let post_attn_norm = n("post_attention_norm")?;
            let ffn_norm = n("ffn_norm")?;
            let post_ffn_norm = n("post_ffw_norm")?;
            let mut m = |s: &str| matmul(&format!("{p}.{s}.weight"), &mut tensor);
            layers.push(Layer {
                wq: m("attn_q")?,
                wk: m("attn_k")?,
                wv: m("attn_v")?,
                wo: m("attn_output")?,
                gate: m("ffn_gate")?,
                up: m("ffn_up")?,
                down: m("ffn_down")?,
                q_norm,
                k_norm,
                attn_norm,
                post_attn_norm,
                ffn_norm,
                post_ffn_norm,
                sliding: (i + 1) % pattern.max(1) != 0,
            });
        }
        let rope_local = rope_tables(head_dim, base_local, None, context, &dev)?;
        let rope_global = rope_tables(head_dim, base_global, None, context, &dev)?;
        Ok(Gemma3 {
            embed,
            hidden,
            layers,
            norm,
            n_head,
            n_kv,
            head_dim,
            window,
            rope_local,
            rope_global,
            context,
            device: dev,
            requantized,
        })
    }

    pub fn new_cache(&self) -> KvCache {
        KvCache::new(self.layers.len())
    }

    pub fn vocab(&self) -> usize {
        self.embed.vocab()
    }
}

/// Index of the largest value.
pub fn argmax(logits: &Tensor) -> candle_core::Result<u32> {
    logits.argmax(D::Minus1)?.to_scalar::<u32>()
}

impl Decoder for Gemma3 {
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
        let mut x = self.embed.embed(tokens, &self.device)?.unsqueeze(0)?;
        x = (x * (self.hidden as f64).sqrt())?;
        for (layer, kv) in self.layers.iter().zip(cache.layers.iter_mut()) {
            let h = layer.attn_norm.forward(&x)?;
            let (cos, sin) = if layer.sliding {
                &self.rope_local
            } else {
                &self.rope_global
            };
            let cos = cos.narrow(0, past, l)?;
            let sin = sin.narrow(0, past, l)?;
            let heads = |t: Tensor, n: usize| -> candle_core::Result<Tensor> {
                t.reshape((1, l, n, self.head_dim))?
                    .transpose(1, 2)?
                    .contiguous()
            };
            let q = heads(layer.wq.forward(&h)?, self.n_head)?;
            let k = heads(layer.wk.forward(&h)?, self.n_kv)?;
            let v = heads(layer.wv.forward(&h)?, self.n_kv)?;
            let q =
                candle_nn::rotary_emb::rope(&layer.q_norm.forward(&q)?.contiguous()?, &cos, &sin)?;
            let k =
                candle_nn::rotary_emb::rope(&layer.k_norm.forward(&k)?.contiguous()?, &cos, &sin)?;
            let window = layer.sliding.then_some(self.window);
            let o = attend(&q, &k, &v, kv, past, self.context, window)?;
            let o = layer.post_attn_norm.forward(&layer.wo.forward(&o)?)?;
            let h = (o + &x)?;
            let f = layer.ffn_norm.forward(&h)?;
            let gu = gelu_mul(&layer.gate.forward(&f)?, &layer.up.forward(&f)?)?;
            let f = layer.post_ffn_norm.forward(&layer.down.forward(&gu)?)?;
            x = (f + h)?;
        }
        cache.advance(l);
        let last = x.i((0, l - n.., ..))?;
        Ok(self.norm.forward(&last)?)
    }
    fn head(&self) -> &EmbedOutput {
        &self.embed
    }
}
