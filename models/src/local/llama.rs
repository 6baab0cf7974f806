//! Llama 3 / 3.1 (and the same decoder in Llama 2, Mistral and TinyLlama GGUFs) from a GGUF file,
//! on candle: our forward pass, like [`super::gemma3`], so the context is bounded by the configured
//! length and the KV cache can be cut back to a shared prefix (candle's `quantized_llama` keeps its
//! cache private and sizes RoPE for 4 096 positions).
//!
//! Per layer: `h = x + wo(attn(attn_norm(x)))`, `y = h + down(silu(gate(f)) * up(f))` with
//! `f = ffn_norm(h)`. Attention: grouped-query, rotary embeddings on q and k with base
//! `rope.freq_base` in GGUF's interleaved layout (pairs `2i, 2i + 1`, as llama.cpp's converter stores
//! q and k), Llama 3.1's per-frequency divisors from `rope_freqs.weight` when present, scale
//! `1/sqrt(head_dim)`, causal mask. The output projection is `output.weight`, or the tied embedding.

use super::common::{causal_mask, gguf_usize, rope_tables, KvCache, ModelError};
use candle_core::quantized::{gguf_file, QMatMul};
use candle_core::{DType, Device, IndexOp, Module, Tensor};
use candle_transformers::quantized_nn::RmsNorm;
use std::path::Path;

struct Layer {
    wq: QMatMul,
    wk: QMatMul,
    wv: QMatMul,
    wo: QMatMul,
    attn_norm: RmsNorm,
    ffn_norm: RmsNorm,
    gate: QMatMul,
    up: QMatMul,
    down: QMatMul,
}

pub struct Llama {
    embed: Tensor,
    layers: Vec<Layer>,
    norm: RmsNorm,
    output: QMatMul,
    n_head: usize,
    n_kv: usize,
    head_dim: usize,
    /// `(cos, sin)`, `(context, head_dim / 2)`.
    rope: (Tensor, Tensor),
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
        context: usize,
    ) -> Result<Self, ModelError> {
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
        let embed_q = tensor("token_embd.weight")?;
        let embed = embed_q.dequantize(&dev)?;
        let output = QMatMul::from_qtensor(match tensor("output.weight") {
            Ok(t) => t,
            Err(_) => embed_q,
        })?;
        let norm = RmsNorm::from_qtensor(tensor("output_norm.weight")?, eps)?;
        let mut layers = Vec::with_capacity(layers_n);
        for i in 0..layers_n {
            let p = format!("blk.{i}");
            let mut m = |s: &str| -> Result<QMatMul, ModelError> {
                Ok(QMatMul::from_qtensor(tensor(&format!("{p}.{s}.weight"))?)?)
            };
            let (wq, wk, wv, wo) = (m("attn_q")?, m("attn_k")?, m("attn_v")?, m("attn_output")?);
            let (gate, up, down) = (m("ffn_gate")?, m("ffn_up")?, m("ffn_down")?);
            let mut n = |s: &str| -> Result<RmsNorm, ModelError> {
                Ok(RmsNorm::from_qtensor(
                    tensor(&format!("{p}.{s}.weight"))?,
                    eps,
                )?)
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
            output,
            n_head,
            n_kv,
            head_dim,
            rope,
            context,
            device: dev,
        })
    }

    pub fn new_cache(&self) -> KvCache {
        KvCache::new(self.layers.len())
    }

    pub fn vocab(&self) -> usize {
        self.embed.dims()[0]
    }

    /// Runs `tokens` after what `cache` holds; returns the logits `(vocab,)` of the last one.
    pub fn forward(&self, tokens: &[u32], cache: &mut KvCache) -> Result<Tensor, ModelError> {
        let l = tokens.len();
        let past = cache.len();
        cache.check(l, self.context, self.layers.len())?;
        let ids = Tensor::new(tokens, &self.device)?;
        let mut x = self.embed.index_select(&ids, 0)?.unsqueeze(0)?;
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
            let q = candle_nn::rotary_emb::rope_i(&q, &cos, &sin)?;
            let k = candle_nn::rotary_emb::rope_i(&k, &cos, &sin)?;
            let (k, v) = match kv.take() {
                Some((pk, pv)) => (Tensor::cat(&[&pk, &k], 2)?, Tensor::cat(&[&pv, &v], 2)?),
                None => (k, v),
            };
            *kv = Some((k.clone(), v.clone()));
            let rep = self.n_head / self.n_kv;
            let k = candle_transformers::utils::repeat_kv(k, rep)?.contiguous()?;
            let v = candle_transformers::utils::repeat_kv(v, rep)?.contiguous()?;
            let mut att = (q.matmul(&k.t()?)? / (self.head_dim as f64).sqrt())?;
            if let Some(m) = &mask {
                att = att.broadcast_add(m)?;
            }
            let att = candle_nn::ops::softmax_last_dim(&att)?;
            let o =
                att.matmul(&v)?
                    .transpose(1, 2)?
                    .reshape((1, l, self.n_head * self.head_dim))?;
            let h = (layer.wo.forward(&o)? + &x)?;
            let f = layer.ffn_norm.forward(&h)?;
            let g = candle_nn::ops::silu(&layer.gate.forward(&f)?)?;
            let u = layer.up.forward(&f)?;
            x = (layer.down.forward(&(g * u)?)? + h)?;
        }
        cache.advance(l);
        let last = x.i((.., l - 1, ..))?;
        let logits = self.output.forward(&self.norm.forward(&last)?)?;
        Ok(logits.squeeze(0)?.to_dtype(DType::F32)?)
    }
}
