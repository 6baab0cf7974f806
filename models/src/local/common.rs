//! What the local decoders share: the error type, the KV cache that can be cut back to a prefix,
//! RoPE tables bounded by the configured context, the causal mask and GGUF metadata access.

use candle_core::quantized::gguf_file;
use candle_core::{DType, Device, Tensor};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{file}: {message}")]
    File { file: String, message: String },
    #[error("model: {0}")]
    Candle(#[from] candle_core::Error),
}

/// Keys and values per layer, `(1, n_kv_head, positions, head_dim)`.
#[derive(Clone, Default)]
pub struct KvCache {
    pub(crate) layers: Vec<Option<(Tensor, Tensor)>>,
    len: usize,
}

impl KvCache {
    pub fn new(layers: usize) -> Self {
        Self {
            layers: vec![None; layers],
            len: 0,
        }
    }
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Keeps the first `n` positions (a shared prompt prefix).
    pub fn truncate(&mut self, n: usize) -> candle_core::Result<()> {
        if n >= self.len {
            return Ok(());
        }
        for (k, v) in self.layers.iter_mut().flatten() {
            *k = k.narrow(2, 0, n)?;
            *v = v.narrow(2, 0, n)?;
        }
        self.len = n;
        Ok(())
    }

    /// Before a forward pass of `l` tokens: at least one token, within `context`, and a cache
    /// shaped for `layers` layers (a foreign one is replaced by an empty one).
    pub(crate) fn check(
        &mut self,
        l: usize,
        context: usize,
        layers: usize,
    ) -> Result<(), ModelError> {
        let msg = |m: String| ModelError::Candle(candle_core::Error::Msg(m));
        if l == 0 {
            return Err(msg("forward with no tokens".into()));
        }
        if self.len + l > context {
            return Err(msg(format!(
                "{} positions exceed the configured context of {context}",
                self.len + l
            )));
        }
        if self.layers.len() != layers {
            *self = KvCache::new(layers);
        }
        Ok(())
    }

    pub(crate) fn advance(&mut self, l: usize) {
        self.len += l;
    }
}

/// RoPE `(cos, sin)` tables, `(context, head_dim / 2)`: angle `pos · base^(-2i/d) / factor_i`
/// (`factors`: Llama 3.1's per-frequency divisors, 1 without).
pub fn rope_tables(
    head_dim: usize,
    base: f32,
    factors: Option<&[f32]>,
    context: usize,
    dev: &Device,
) -> candle_core::Result<(Tensor, Tensor)> {
    let inv: Vec<f32> = (0..head_dim)
        .step_by(2)
        .enumerate()
        .map(|(k, i)| {
            let div = factors.and_then(|f| f.get(k)).copied().unwrap_or(1.0);
            1.0 / base.powf(i as f32 / head_dim as f32) / div
        })
        .collect();
    let inv = Tensor::new(inv.as_slice(), dev)?.reshape((1, head_dim / 2))?;
    let pos = Tensor::arange(0u32, context as u32, dev)?
        .to_dtype(DType::F32)?
        .reshape((context, 1))?;
    let angles = pos.matmul(&inv)?;
    Ok((angles.cos()?, angles.sin()?))
}

/// Additive mask `(1, 1, L, T)` for `L` new positions after `past` cached ones: `-inf` on keys in
/// the future and, with a `window`, on keys more than `window` positions back.
pub fn causal_mask(
    l: usize,
    past: usize,
    window: Option<usize>,
    dev: &Device,
) -> candle_core::Result<Tensor> {
    let t = past + l;
    let mut m = vec![0f32; l * t];
    for i in 0..l {
        let qi = past + i;
        for j in 0..t {
            let hidden = j > qi || window.is_some_and(|w| qi - j > w);
            if hidden {
                m[i * t + j] = f32::NEG_INFINITY;
            }
        }
    }
    Tensor::from_vec(m, (1, 1, l, t), dev)
}

/// A `u32` metadata value as `usize`, with an error naming the key and the file.
pub fn gguf_usize(ct: &gguf_file::Content, key: &str, path: &Path) -> Result<usize, ModelError> {
    let err = |m: String| ModelError::File {
        file: path.display().to_string(),
        message: m,
    };
    let v = ct
        .metadata
        .get(key)
        .ok_or_else(|| err(format!("no `{key}` in the metadata")))?;
    Ok(v.to_u32().map_err(|e| err(format!("`{key}`: {e}")))? as usize)
}

/// `general.architecture` of a GGUF.
pub fn gguf_arch(ct: &gguf_file::Content) -> String {
    ct.metadata
        .get("general.architecture")
        .and_then(|v| v.to_string().ok().cloned())
        .unwrap_or_default()
}

/// Grouped-query attention of one layer for `l` new positions: appends `k`, `v`
/// (`(1, n_kv, l, head_dim)`) to the layer's cache `kv`, then `softmax(q kᵀ / sqrt(head_dim) + mask) v`
/// with every key/value head shared by `n_head / n_kv` query heads. Returns `(1, l, n_head·head_dim)`.
pub fn attend(
    q: &Tensor,
    k: Tensor,
    v: Tensor,
    kv: &mut Option<(Tensor, Tensor)>,
    mask: Option<&Tensor>,
) -> candle_core::Result<Tensor> {
    let (_, n_head, l, head_dim) = q.dims4()?;
    let n_kv = k.dims()[1];
    let (k, v) = match kv.take() {
        Some((pk, pv)) => (Tensor::cat(&[&pk, &k], 2)?, Tensor::cat(&[&pv, &v], 2)?),
        None => (k, v),
    };
    *kv = Some((k.clone(), v.clone()));
    let rep = n_head / n_kv;
    let k = candle_transformers::utils::repeat_kv(k, rep)?.contiguous()?;
    let v = candle_transformers::utils::repeat_kv(v, rep)?.contiguous()?;
    let mut att = (q.matmul(&k.t()?)? / (head_dim as f64).sqrt())?;
    if let Some(m) = mask {
        att = att.broadcast_add(m)?;
    }
    let att = candle_nn::ops::softmax_last_dim(&att)?;
    att.matmul(&v)?
        .transpose(1, 2)?
        .reshape((1, l, n_head * head_dim))
}
